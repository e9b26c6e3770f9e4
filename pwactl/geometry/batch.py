"""Vectorised operations over a :class:`PolytopeStack` (many polytopes at once).

Tolerance: a point is in polytope ``k`` when every row satisfies
``a x <= b + tol`` (default ``CONTAIN_TOL``).  A polytope with no rows
contains every point.
"""

from __future__ import annotations

import numpy as np

from .polytope import PolytopeStack
from .tolerances import CONTAIN_TOL

__all__ = ["stack_contains_points", "first_containing"]


def stack_contains_points(stack: PolytopeStack, X, tol: float | None = None) -> np.ndarray:
    """Boolean ``(N, len(stack))`` matrix: ``out[i, k]`` is ``X[i] ∈ stack[k]``.

    One matrix product over all stacked rows, then a per-polytope minimum
    (``np.minimum.reduceat`` over the offsets) — no Python loop over polytopes.
    """
    tol = CONTAIN_TOL if tol is None else tol
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    count = len(stack)
    out = np.ones((X.shape[0], count), dtype=bool)
    if count == 0 or stack.rows.shape[0] == 0:
        return out
    slack = stack.b[None, :] + tol - X @ stack.rows.T  # N x total_rows
    starts = stack.offsets[:-1]
    nonempty = np.diff(stack.offsets) > 0
    mins = np.minimum.reduceat(slack, starts[nonempty], axis=1)
    out[:, nonempty] = mins >= 0.0
    return out


def first_containing(stack: PolytopeStack, X, tol: float | None = None) -> np.ndarray:
    """For each point the index of the first polytope containing it, or -1 (``(N,)`` int64)."""
    inside = stack_contains_points(stack, X, tol)
    idx = np.argmax(inside, axis=1).astype(np.int64)
    idx[~np.any(inside, axis=1)] = -1
    return idx
