"""One validator per kind of spec value: tables, numbers, vectors, matrices, weights.

Every function takes the :class:`~pwactl.spec.source.SpecSource` (for the
file name and line numbers), the key path of the value and the value
itself, and raises :class:`~pwactl.errors.SpecError` stating expected vs.
actual.  Numbers may be TOML numbers or expression strings over the
parameters (:func:`pwactl.spec.expressions.evaluate`).
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.tolerances import REL_TOL

from .expressions import ExpressionError, affine_form, evaluate

__all__ = ["table", "check_keys", "number", "integer", "boolean", "string", "vector",
           "matrix", "weight_matrix", "describe", "name_list"]


def describe(value):
    """Short description of a TOML value for error messages."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return f"{type(value).__name__} {value!r}"


def table(src, key, value, optional=False):
    """``value`` must be a TOML table (``{}`` when optional and missing)."""
    if value is None and optional:
        return {}
    if not isinstance(value, dict):
        raise src.error(key, f"expected a table, got {describe(value) if value is not None else 'nothing'}")
    return value


def check_keys(src, key, tbl, allowed, required=()):
    """Refuse unknown keys (listing the known ones) and missing required keys."""
    for k in tbl:
        if k not in allowed:
            raise src.error(f"{key}.{k}" if key else k,
                            f"unknown key {k!r}; allowed keys are {', '.join(allowed)}")
    for k in required:
        if k not in tbl:
            raise src.error(key, f"missing required key {k!r}")


def number(src, key, value, params, finite=True):
    """A number or expression string -> float.

    With ``finite=False`` the TOML floats ``inf``/``-inf`` are allowed too.
    """
    if not finite and isinstance(value, float) and np.isinf(value):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise src.error(key, f"expected a number or an expression string, got {describe(value)}")
    try:
        return evaluate(value, params)
    except ExpressionError as exc:
        raise src.error(key, str(exc), value if isinstance(value, str) else None) from None


def integer(src, key, value, minimum=0, maximum=None):
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum \
            or (maximum is not None and value > maximum):
        want = f">= {minimum}" if maximum is None else f">= {minimum} and <= {maximum}"
        raise src.error(key, f"expected an integer {want}, got {describe(value)}")
    return int(value)


def boolean(src, key, value):
    if not isinstance(value, bool):
        raise src.error(key, f"expected true or false, got {describe(value)}")
    return value


def string(src, key, value):
    if not isinstance(value, str):
        raise src.error(key, f"expected a string, got {describe(value)}")
    return value


def name_list(src, key, value, known, what):
    """A list of names each of which must be in ``known``."""
    if not isinstance(value, list) or not value:
        raise src.error(key, f"expected a non-empty list of {what} names, got {describe(value)}")
    out = []
    for k, v in enumerate(value):
        if not isinstance(v, str) or v not in known:
            raise src.error(f"{key}[{k}]", f"unknown {what} {v!r}; {what}s are "
                            f"{', '.join(known)}", v if isinstance(v, str) else None)
        if v in out:
            raise src.error(f"{key}[{k}]", f"{what} {v!r} listed twice")
        out.append(v)
    return tuple(out)


def vector(src, key, value, length, params):
    """A list of ``length`` numbers/expressions -> float array."""
    if not isinstance(value, list):
        raise src.error(key, f"expected a list of {length} numbers, got {describe(value)}")
    if len(value) != length:
        raise src.error(key, f"expected {length} entries, got {len(value)}")
    return np.array([number(src, f"{key}[{k}]", v, params) for k, v in enumerate(value)])


def matrix(src, key, value, shape, params):
    """A list of rows -> float array of ``shape``.

    A single-column matrix may also be written as a flat list of its
    entries, and a single-row matrix as a flat list when ``shape[0] == 1``.
    """
    rows, cols = shape
    if not isinstance(value, list):
        raise src.error(key, f"expected a {rows}x{cols} matrix (a list of rows), "
                        f"got {describe(value)}")
    flat = all(not isinstance(v, list) for v in value)
    if flat and value and cols == 1 and len(value) == rows:
        return vector(src, key, value, rows, params).reshape(rows, 1)
    if flat and value and rows == 1 and len(value) == cols:
        return vector(src, key, value, cols, params).reshape(1, cols)
    if len(value) != rows or not all(isinstance(v, list) for v in value):
        got = f"{len(value)} rows" if all(isinstance(v, list) for v in value) else describe(value)
        raise src.error(key, f"expected a {rows}x{cols} matrix ({rows} rows of {cols}), got {got}")
    out = np.zeros(shape)
    for r, row in enumerate(value):
        if len(row) != cols:
            raise src.error(f"{key}[{r}]", f"expected {cols} columns (a {rows}x{cols} matrix), "
                            f"got {len(row)}")
        for c, v in enumerate(row):
            out[r, c] = number(src, f"{key}[{r}][{c}]", v, params)
    return out


def weight_matrix(src, key, value, names, params, definite=False):
    """A symmetric weight matrix over ``names`` (states or inputs).

    Accepted forms: a scalar (times identity), a list of ``len(names)``
    entries (the diagonal), a full matrix (list of rows), or a table mapping
    linear expressions over ``names`` to weights, ``{"omega_m/i - omega_l" = 4,
    theta_d = 1e4}``, meaning ``sum_k w_k c_k c_k'`` for each expression
    ``c_k . v``.  The result must be symmetric positive semidefinite
    (definite when ``definite``).
    """
    n = len(names)
    if isinstance(value, dict):
        W = np.zeros((n, n))
        for expr, w in value.items():
            kk = f"{key}.{expr}"
            wv = number(src, kk, w, params)
            if wv < 0:
                raise src.error(kk, f"expected a weight >= 0, got {wv:g}")
            try:
                c, d = affine_form(expr, names, params)
            except ExpressionError as exc:
                raise src.error(kk, str(exc)) from None
            if d != 0.0 or not np.any(c):
                raise src.error(kk, f"expected a linear expression over {', '.join(names)} "
                                "(no constant term)")
            W += wv * np.outer(c, c)
    elif isinstance(value, list) and value and all(isinstance(v, list) for v in value):
        W = matrix(src, key, value, (n, n), params)
    elif isinstance(value, list):
        W = np.diag(vector(src, key, value, n, params))
    elif isinstance(value, (int, float, str)) and not isinstance(value, bool):
        W = number(src, key, value, params) * np.eye(n)
    else:
        raise src.error(key, f"expected a weight: a number, a list of {n} (diagonal), a "
                        f"{n}x{n} matrix or a table of expression = weight; got {describe(value)}")
    scale = max(1.0, float(np.abs(W).max(initial=0.0)))
    if not np.allclose(W, W.T, rtol=0.0, atol=REL_TOL * scale):
        raise src.error(key, "expected a symmetric matrix")
    W = 0.5 * (W + W.T)
    ev = np.linalg.eigvalsh(W)
    if definite and ev.min() <= REL_TOL * scale:
        raise src.error(key, f"expected a positive definite matrix; smallest eigenvalue "
                        f"{ev.min():.3g}")
    if ev.min() < -REL_TOL * scale:
        raise src.error(key, f"expected a positive semidefinite matrix; smallest eigenvalue "
                        f"{ev.min():.3g}")
    return W
