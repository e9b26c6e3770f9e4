"""Pontryagin difference and Minkowski sum of polytopes.

Tolerance semantics: support values come from LPs solved to the LP core's
accuracy; results are passed through :func:`minimal` (``REDUNDANT_TOL``).
Empty means Chebyshev radius below ``-EMPTY_TOL``.
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError
from .lp import OPTIMAL, UNBOUNDED, solve_lp_ineq
from .operations import bounding_box, chebyshev_ball, empty_polytope, is_empty, minimal
from .polytope import Polytope
from .projection import project
from .tolerances import EMPTY_TOL, MIN_RADIUS

__all__ = ["pontryagin_difference", "minkowski_sum", "support"]


def support(Q: Polytope, a) -> float:
    """``max a x`` over ``Q`` (``inf`` when unbounded, ``-inf`` when ``Q`` is empty)."""
    if Q.n_rows == 0:
        return np.inf if np.any(np.asarray(a) != 0) else 0.0
    res = solve_lp_ineq(-np.asarray(a, dtype=np.float64), np.array(Q.A), np.array(Q.b))
    if res.status == OPTIMAL:
        return -res.fun
    return np.inf if res.status == UNBOUNDED else -np.inf


def pontryagin_difference(P: Polytope, Q: Polytope) -> Polytope:
    """``P ⊖ Q = {x : x + Q ⊆ P} = {x : A x <= b - h_Q(A)}`` (minimal form).

    An empty ``Q`` gives all of R^n; a ``Q`` unbounded in some row direction
    of ``P`` gives the empty set.
    """
    if P.dim != Q.dim:
        raise GeometryError(f"pontryagin_difference: dimensions {P.dim} and {Q.dim} differ")
    if is_empty(Q):
        return Polytope.universe(P.dim)
    h = np.array([support(Q, a) for a in P.A])
    if np.any(~np.isfinite(h)):
        return empty_polytope(P.dim)
    return minimal(Polytope(P.A, P.b - h, normalise=False))


def minkowski_sum(P: Polytope, Q: Polytope) -> Polytope:
    """``P ⊕ Q = {p + q}`` (minimal form).

    Bounded full-dimensional operands in dimension <= 4: hull of the pairwise
    vertex sums (qhull).  Otherwise lift and project:
    ``{(x, z) : A_P (x - z) <= b_P, A_Q z <= b_Q}`` projected onto ``x``.
    """
    if P.dim != Q.dim:
        raise GeometryError(f"minkowski_sum: dimensions {P.dim} and {Q.dim} differ")
    n = P.dim
    if is_empty(P) or is_empty(Q):
        return empty_polytope(n)
    if 2 <= n <= 4 and chebyshev_ball(P)[1] > MIN_RADIUS and chebyshev_ball(Q)[1] > MIN_RADIUS:
        bp, bq = bounding_box(P), bounding_box(Q)
        if all(np.all(np.isfinite(v)) for v in (*bp, *bq)):
            from scipy.spatial import ConvexHull

            from .vertices import vertices

            S = (vertices(P)[:, None, :] + vertices(Q)[None, :, :]).reshape(-1, n)
            h = ConvexHull(S)
            return minimal(Polytope(h.equations[:, :-1], -h.equations[:, -1]))
    A = np.vstack([np.hstack([P.A, -P.A]), np.hstack([np.zeros((Q.n_rows, n)), Q.A])])
    b = np.concatenate([P.b, Q.b])
    R = project(Polytope(A, b), list(range(n)))
    if chebyshev_ball(R)[1] < -EMPTY_TOL:
        return empty_polytope(n)
    return R
