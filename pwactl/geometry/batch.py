"""Vectorised operations over a :class:`PolytopeStack` (many polytopes at once).

Tolerance: a point is in polytope ``k`` when every row satisfies
``a x <= b + tol`` (default ``CONTAIN_TOL``).  A polytope with no rows
contains every point.
"""

from __future__ import annotations

import numpy as np

from .polytope import PolytopeStack
from .tolerances import CONTAIN_TOL

__all__ = ["stack_margins", "stack_contains_points", "first_containing"]


def stack_margins(stack: PolytopeStack, X) -> np.ndarray:
    """``(N, len(stack))`` matrix of largest row violations ``max_k (a_k x - b_k)``: point
    ``X[i]`` is in polytope ``k`` exactly when ``out[i, k] <= tol``; ``-inf`` for a polytope
    with no rows.  One matrix product over all stacked rows, then a per-polytope maximum
    (``np.maximum.reduceat`` over the offsets) — no Python loop over polytopes."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    out = np.full((X.shape[0], len(stack)), -np.inf)
    if len(stack) == 0 or stack.rows.shape[0] == 0:
        return out
    viol = X @ stack.rows.T - stack.b[None, :]  # N x total_rows
    nonempty = np.diff(stack.offsets) > 0
    out[:, nonempty] = np.maximum.reduceat(viol, stack.offsets[:-1][nonempty], axis=1)
    return out


def stack_contains_points(stack: PolytopeStack, X, tol: float | None = None) -> np.ndarray:
    """Boolean ``(N, len(stack))`` matrix: ``out[i, k]`` is ``X[i] ∈ stack[k]``
    (:func:`stack_margins` within ``tol``)."""
    tol = CONTAIN_TOL if tol is None else tol
    return stack_margins(stack, X) <= tol


def first_containing(stack: PolytopeStack, X, tol: float | None = None) -> np.ndarray:
    """For each point the index of the first polytope containing it, or -1 (``(N,)`` int64)."""
    inside = stack_contains_points(stack, X, tol)
    idx = np.argmax(inside, axis=1).astype(np.int64)
    idx[~np.any(inside, axis=1)] = -1
    return idx
