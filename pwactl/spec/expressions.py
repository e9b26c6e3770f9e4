"""The safe expression language of specs: an ``ast`` whitelist, never ``eval``.

An expression is a string such as ``"k*alpha/(J_m*i)"`` or ``"-b_l/J_l"``.
Allowed: int/float literals, names, ``+ - * / **``, unary ``+``/``-``,
parentheses and calls of ``sqrt exp log sin cos tan`` with one argument;
``pi`` is a constant.  Everything else (attribute access, subscripts,
calls of other names, lambdas, comprehensions, strings, booleans, ...) is
refused with :class:`ExpressionError`.

Expressions are evaluated in one of two algebras:

- :func:`evaluate` gives a float (names are parameters);
- :func:`affine_form` gives an affine form ``c . v + d`` over a list of
  variable names (states, inputs); a product or quotient of two variable
  terms is refused as non-linear.

Both share one walker, so the refusals are identical.
"""

from __future__ import annotations

import ast
import functools
import math

import numpy as np

__all__ = ["ExpressionError", "evaluate", "affine_form", "Affine", "FUNCTIONS", "CONSTANTS",
           "MAX_EXPONENT", "MAX_MAGNITUDE", "MAX_LENGTH"]

#: Functions an expression may call (one argument each).
FUNCTIONS = {"sqrt": math.sqrt, "exp": math.exp, "log": math.log,
             "sin": math.sin, "cos": math.cos, "tan": math.tan}
#: Named constants.
CONSTANTS = {"pi": math.pi}
#: Largest allowed |exponent| in ``a ** b`` (a resource bound, not a tolerance).
MAX_EXPONENT = 64.0
#: Largest allowed magnitude of any intermediate or final value.
MAX_MAGNITUDE = 1e100
#: Longest expression text accepted (characters).
MAX_LENGTH = 2000

_NODE_NAMES = {
    ast.Attribute: "attribute access", ast.Subscript: "subscripts", ast.Lambda: "lambdas",
    ast.ListComp: "comprehensions", ast.GeneratorExp: "comprehensions",
    ast.DictComp: "comprehensions", ast.SetComp: "comprehensions", ast.List: "lists",
    ast.Tuple: "tuples", ast.Dict: "dicts", ast.Set: "sets", ast.BoolOp: "and/or",
    ast.Compare: "comparisons", ast.IfExp: "conditional expressions",
    ast.Starred: "starred arguments", ast.NamedExpr: "assignments", ast.Await: "await",
    ast.JoinedStr: "f-strings", ast.Slice: "slices",
}


class ExpressionError(ValueError):
    """An expression is malformed, refused by the whitelist, or not computable.

    The message says what was found and what is allowed; callers wrap it in a
    :class:`~pwactl.errors.SpecError` that adds the file and key path.
    """


def parse_expression(text):
    """Parse ``text`` into an ``ast`` expression node (no evaluation).

    Raises
    ------
    ExpressionError
        On syntax errors, overly long text or excessive nesting.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"expected an expression string, got {type(text).__name__}")
    return _parse(text)


@functools.lru_cache(maxsize=4096)
def _parse(text):
    """Parse once per text: the uncertain model re-evaluates every mode entry many times
    (the trees are only read, never changed)."""
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_LENGTH} characters")
    if not text.strip():
        raise ExpressionError("empty expression")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"syntax error in {text!r}: {exc.msg}") from None
    except (ValueError, RecursionError, MemoryError) as exc:
        raise ExpressionError(f"cannot parse {text!r}: {type(exc).__name__}") from None
    return tree.body


class Affine:
    """An affine form ``coef . v + const`` over ``nvar`` variables (immutable use)."""

    __slots__ = ("coef", "const")

    def __init__(self, coef, const):
        self.coef = coef
        self.const = float(const)

    @property
    def is_constant(self):
        return not np.any(self.coef)


def _check_mag(value, what):
    if not math.isfinite(value):
        raise ExpressionError(f"{what} gives {value!r}: expected a finite number")
    if abs(value) > MAX_MAGNITUDE:
        raise ExpressionError(f"{what} gives {value!r}, beyond the allowed magnitude "
                              f"{MAX_MAGNITUDE:g}")
    return value


class _Walker:
    """Evaluate a whitelisted tree; ``variables`` (name -> index) makes it affine."""

    def __init__(self, text, params, variables, forbidden=None):
        self.text = text
        self.params = params
        self.variables = variables or {}
        self.nvar = len(self.variables)
        self.forbidden = forbidden or {}

    def const(self, value):
        return Affine(np.zeros(self.nvar), _check_mag(float(value), repr(self.text)))

    def seg(self, node):
        return ast.get_source_segment(self.text, node) or ast.dump(node)

    def visit(self, node):
        try:
            return self._visit(node)
        except RecursionError:
            raise ExpressionError(f"expression {self.text!r} is nested too deeply") from None

    def _visit(self, node):
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ExpressionError(f"literal {v!r} is not a number; only numbers, names, "
                                      "+ - * / ** and sqrt/exp/log/sin/cos/tan/pi are allowed")
            try:
                return self.const(float(v))
            except OverflowError:
                raise ExpressionError(f"number in {self.text!r} is too large") from None
        if isinstance(node, ast.Name):
            return self._name(node.id)
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                a = self._visit(node.operand)
                return Affine(-a.coef, -a.const)
            if isinstance(node.op, ast.UAdd):
                return self._visit(node.operand)
            raise ExpressionError(f"operator {type(node.op).__name__} in {self.text!r} is not "
                                  "allowed; only unary + and -")
        if isinstance(node, ast.BinOp):
            return self._binop(node)
        if isinstance(node, ast.Call):
            return self._call(node)
        kind = _NODE_NAMES.get(type(node), type(node).__name__)
        raise ExpressionError(f"{kind} ({self.seg(node)!r}) not allowed in {self.text!r}; only "
                              "numbers, names, + - * / **, parentheses and "
                              "sqrt/exp/log/sin/cos/tan/pi")

    def _name(self, name):
        if name in self.variables:
            coef = np.zeros(self.nvar)
            coef[self.variables[name]] = 1.0
            return Affine(coef, 0.0)
        if name in self.params:
            return self.const(self.params[name])
        if name in CONSTANTS:
            return self.const(CONSTANTS[name])
        if name in self.forbidden:
            raise ExpressionError(f"{name!r} is {self.forbidden[name]} in {self.text!r}")
        parts = []
        if self.variables:
            parts.append("variables here are " + ", ".join(self.variables))
        parts.append("parameters are " + (", ".join(self.params) or "(none)"))
        raise ExpressionError(f"unknown name {name!r} in {self.text!r}; " + "; ".join(parts))

    def _binop(self, node):
        a, b = self._visit(node.left), self._visit(node.right)
        op = node.op
        where = repr(self.seg(node))
        if isinstance(op, ast.Add):
            return Affine(a.coef + b.coef, _check_mag(a.const + b.const, where))
        if isinstance(op, ast.Sub):
            return Affine(a.coef - b.coef, _check_mag(a.const - b.const, where))
        if isinstance(op, ast.Mult):
            if not a.is_constant and not b.is_constant:
                raise ExpressionError(f"non-linear term {where}: a product of "
                                      f"{self._vars(a)} and {self._vars(b)}; only products of a "
                                      "constant (parameter expression) and a variable are linear")
            if a.is_constant:
                a, b = b, a
            k = b.const
            return Affine(a.coef * k, _check_mag(a.const * k, where))
        if isinstance(op, ast.Div):
            if not b.is_constant:
                raise ExpressionError(f"non-linear term {where}: division by "
                                      f"{self._vars(b)}; a divisor must be constant")
            if b.const == 0.0:
                raise ExpressionError(f"division by zero in {where}")
            return Affine(a.coef / b.const, _check_mag(a.const / b.const, where))
        if isinstance(op, ast.Pow):
            if not b.is_constant:
                raise ExpressionError(f"non-linear term {where}: exponent depends on "
                                      f"{self._vars(b)}")
            if abs(b.const) > MAX_EXPONENT:
                raise ExpressionError(f"exponent {b.const:g} in {where} exceeds the allowed "
                                      f"|exponent| <= {MAX_EXPONENT:g}")
            if not a.is_constant:
                if b.const == 1.0:
                    return a
                raise ExpressionError(f"non-linear term {where}: power of {self._vars(a)}")
            try:
                v = a.const ** b.const
            except (OverflowError, ZeroDivisionError) as exc:
                raise ExpressionError(f"{where} cannot be computed: {exc}") from None
            if isinstance(v, complex):
                raise ExpressionError(f"{where} is not a real number")
            return self.const(v)
        raise ExpressionError(f"operator {type(op).__name__} ({where}) not allowed; only "
                              "+ - * / **")

    def _call(self, node):
        fn = node.func
        if not isinstance(fn, ast.Name):
            kind = "attribute access" if isinstance(fn, ast.Attribute) else "this call"
            raise ExpressionError(f"{kind} ({self.seg(fn)!r}) not allowed in {self.text!r}; "
                                  f"callable functions are {', '.join(FUNCTIONS)}")
        if fn.id not in FUNCTIONS:
            raise ExpressionError(f"call of {fn.id!r} not allowed in {self.text!r}; callable "
                                  f"functions are {', '.join(FUNCTIONS)}")
        if node.keywords or len(node.args) != 1:
            raise ExpressionError(f"{fn.id}() takes exactly one positional argument in "
                                  f"{self.text!r}")
        arg = self._visit(node.args[0])
        if not arg.is_constant:
            raise ExpressionError(f"non-linear term {self.seg(node)!r}: {fn.id} of "
                                  f"{self._vars(arg)}")
        try:
            v = FUNCTIONS[fn.id](arg.const)
        except (ValueError, OverflowError) as exc:
            raise ExpressionError(f"{self.seg(node)!r} cannot be computed: {exc}") from None
        return self.const(v)

    def _vars(self, a):
        names = [n for n, i in self.variables.items() if a.coef[i] != 0.0]
        return "+".join(names) if names else "a constant"


def evaluate(text, params):
    """Evaluate a numeric expression over parameters.

    Parameters
    ----------
    text : str or int or float
        The expression (numbers pass through unchanged, as float).
    params : dict
        name -> float.

    Returns
    -------
    float

    Raises
    ------
    ExpressionError
        For anything outside the whitelist, unknown names, non-finite or huge
        results.
    """
    if isinstance(text, bool):
        raise ExpressionError(f"expected a number or an expression string, got {text!r}")
    if isinstance(text, (int, float)):
        try:
            return _check_mag(float(text), repr(text))
        except OverflowError:
            raise ExpressionError(f"number {text} is too large") from None
    node = parse_expression(text)
    return _Walker(text.strip(), params, None).visit(node).const


def affine_form(text, variables, params, forbidden=None):
    """Parse ``text`` as an affine expression over ``variables``.

    Parameters
    ----------
    text : str
    variables : sequence of str
        Variable names in order (e.g. states then inputs).
    params : dict
        name -> float; parameters are constants.
    forbidden : dict, optional
        name -> reason, for names that exist but may not appear here
        (e.g. ``{"u": "an input; only states are allowed"}``).

    Returns
    -------
    coef : numpy.ndarray, shape (len(variables),)
    const : float
        ``text == coef . v + const``.
    """
    node = parse_expression(text)
    index = {v: k for k, v in enumerate(variables)}
    a = _Walker(text.strip(), params, index, forbidden).visit(node)
    return a.coef, a.const


def affine_of_node(node, text, variables, params, forbidden=None):
    """Like :func:`affine_form` for an already parsed node of ``text`` (stripped)."""
    index = {v: k for k, v in enumerate(variables)}
    a = _Walker(text, params, index, forbidden).visit(node)
    return a.coef, a.const
