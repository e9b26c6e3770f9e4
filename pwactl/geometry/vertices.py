"""Vertex enumeration for low-dimensional bounded polytopes (qhull through scipy).

Tolerance semantics: a polytope with Chebyshev radius ``> MIN_RADIUS`` is
treated as full-dimensional and handed to qhull's halfspace intersection
from its Chebyshev centre.  A thinner non-empty one is reduced to its affine
hull first: a row is an implicit equality when ``min a x`` over ``P`` is
``>= b - CONTAIN_TOL``; the polytope is then re-expressed in coordinates of
the null space of those rows and enumerated there.  Vertices closer than
``CONTAIN_TOL`` (max norm) are merged.
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError
from .lp import OPTIMAL, solve_lp_ineq
from .operations import bounding_box, chebyshev_ball, minimal
from .polytope import Polytope
from .tolerances import CONTAIN_TOL, EMPTY_TOL, MIN_RADIUS

__all__ = ["vertices"]


def _dedupe(V):
    if len(V) <= 1:
        return V
    key = np.round(V / CONTAIN_TOL).astype(np.int64)
    _, idx = np.unique(key, axis=0, return_index=True)
    return V[np.sort(idx)]


def _interval(A, b):
    """Vertices of a bounded 1-D polytope."""
    lo = solve_lp_ineq(np.ones(1), np.array(A), np.array(b))
    hi = solve_lp_ineq(-np.ones(1), np.array(A), np.array(b))
    if lo.status != OPTIMAL or hi.status != OPTIMAL:
        raise GeometryError("vertices: 1-D polytope is unbounded or empty")
    return _dedupe(np.array([[lo.fun], [-hi.fun]]))


def vertices(P: Polytope) -> np.ndarray:
    """Vertices of a bounded polytope as a ``(k, n)`` array (``k = 0`` when empty).

    Meant for low dimension (qhull cost grows quickly with ``n``) and for
    tests/plots.  Raises :class:`GeometryError` for an unbounded ``P``.
    Empty means Chebyshev radius below ``-EMPTY_TOL``; see the module
    docstring for lower-dimensional sets.
    """
    from scipy.spatial import HalfspaceIntersection

    n = P.dim
    x0, r = chebyshev_ball(P)
    if r < -EMPTY_TOL:
        return np.zeros((0, n))
    lo, hi = bounding_box(P)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise GeometryError("vertices: the polytope is unbounded")
    if r > MIN_RADIUS:
        if n == 1:
            return _interval(P.A, P.b)
        Q = minimal(P)
        hs = HalfspaceIntersection(np.hstack([Q.A, -Q.b[:, None]]), x0)
        return _dedupe(np.asarray(hs.intersections))
    # lower-dimensional: find the implicit equalities and work in their null space
    A, b = np.array(P.A), np.array(P.b)
    eq = np.zeros(P.n_rows, dtype=bool)
    for i in range(P.n_rows):
        res = solve_lp_ineq(A[i].copy(), A, b)
        eq[i] = res.status == OPTIMAL and res.fun >= b[i] - CONTAIN_TOL
    if not np.any(eq):  # round-off: radius tiny but no equality found — treat as full
        eq[np.argmin(b - A @ x0)] = True
    _, S, Vt = np.linalg.svd(A[eq])
    rank = int(np.count_nonzero(S > 1e-9 * max(S.max(initial=0.0), 1.0)))
    N = Vt[rank:].T  # n x d null space basis
    d = N.shape[1]
    if d == 0:
        return x0[None, :].copy()
    Z = Polytope(A[~eq] @ N, b[~eq] - A[~eq] @ x0) if np.any(~eq) else None
    if Z is None or Z.n_rows == 0:
        raise GeometryError("vertices: the polytope is unbounded in its affine hull")
    Vz = vertices(Z)
    return _dedupe(x0[None, :] + Vz @ N.T)
