"""Linear inequalities written as text, e.g. ``"-alpha <= theta_d <= alpha"``.

Each side is an affine expression (see :mod:`pwactl.spec.expressions`) over
the given variables; comparisons may be chained (``a <= b <= c`` is
``a <= b`` and ``b <= c``).  ``<``/``>`` are read as ``<=``/``>=`` (all sets
are closed polytopes).  ``==`` is refused: an equality makes a set without
interior.
"""

from __future__ import annotations

import ast

import numpy as np

from .expressions import ExpressionError, affine_of_node, parse_expression

__all__ = ["parse_inequality", "inequality_rows"]


def parse_inequality(text, variables, params, forbidden=None):
    """Parse one (possibly chained) inequality into rows ``G v <= h``.

    Parameters
    ----------
    text : str
    variables : sequence of str
        Variable names in order; the columns of ``G``.
    params : dict
        name -> float.
    forbidden : dict, optional
        name -> reason for names that may not appear (see
        :func:`~pwactl.spec.expressions.affine_form`).

    Returns
    -------
    G : numpy.ndarray, shape (k, len(variables))
    h : numpy.ndarray, shape (k,)
        One row per comparison in the chain.

    Raises
    ------
    ExpressionError
        When the text is not a comparison, is non-linear, names unknown
        variables, or a comparison involves no variable at all.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"expected an inequality string such as 'x <= 1', "
                              f"got {type(text).__name__} {text!r}")
    node = parse_expression(text)
    stripped = text.strip()
    if not isinstance(node, ast.Compare):
        raise ExpressionError(f"{stripped!r} is not an inequality; expected e.g. "
                              "'theta_d >= alpha' or '-alpha <= theta_d <= alpha'")
    sides = [node.left] + list(node.comparators)
    forms = [affine_of_node(s, stripped, variables, params, forbidden) for s in sides]
    rows, rhs = [], []
    for k, op in enumerate(node.ops):
        (ca, da), (cb, db) = forms[k], forms[k + 1]
        if isinstance(op, (ast.LtE, ast.Lt)):       # a <= b  ->  (ca - cb) v <= db - da
            c, d = ca - cb, db - da
        elif isinstance(op, (ast.GtE, ast.Gt)):     # a >= b  ->  (cb - ca) v <= da - db
            c, d = cb - ca, da - db
        elif isinstance(op, ast.Eq):
            raise ExpressionError(f"'==' in {stripped!r}: equalities are not allowed (a set "
                                  "must have interior); write two inequalities with a margin")
        else:
            raise ExpressionError(f"comparison {type(op).__name__} in {stripped!r} is not "
                                  "allowed; use <=, >=, < or >")
        if not np.any(c):
            raise ExpressionError(f"comparison {k + 1} of {stripped!r} involves none of the "
                                  f"variables {', '.join(variables)}")
        rows.append(c)
        rhs.append(d)
    return np.array(rows, dtype=np.float64), np.array(rhs, dtype=np.float64)


def inequality_rows(texts, variables, params, on_error, forbidden=None):
    """Parse a list of inequalities; ``on_error(index, message)`` must raise.

    Returns
    -------
    G, h : numpy.ndarray
        All rows stacked (``G`` has shape ``(k, len(variables))``).
    """
    G, h = [np.zeros((0, len(variables)))], [np.zeros(0)]
    for k, t in enumerate(texts):
        try:
            g, d = parse_inequality(t, variables, params, forbidden)
        except ExpressionError as exc:
            on_error(k, str(exc))
        G.append(g)
        h.append(d)
    return np.vstack(G), np.concatenate(h)
