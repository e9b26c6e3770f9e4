"""Inner approximation of pieces with too many facets.

Backward reachable sets of a system with a bounded input are Minkowski sums
of the (mapped) target with one segment per step, so their facet count
grows like ``j^(n-1)`` (the powertrain: 8, 19, 36, 68, 112, 170, 246, 350
rows in steps 0..7).  Every LP of the synthesis, the covering tests and the
law's mp-QPs grow with it.  A piece with more than ``max_rows`` rows is
therefore replaced by a polytope *inside* it with fewer rows:

1. keep ``k = max_rows`` rows whose unit normals are spread out (greedy
   farthest-point selection, deterministic): ``O = {A_S x <= b_S} ⊇ P``;
2. tighten the kept rows just enough to put ``O`` inside ``P``, using the
   duals of the support LPs of the dropped rows (:func:`_tighten`, one LP
   per dropped row plus one LP for the tightening);
3. accept when no kept row moved by more than ``MAX_TIGHTEN`` of its
   distance to the Chebyshev centre, otherwise retry with 1.5 times as many
   rows (up to all of them: no approximation).

Soundness: the approximation lies inside the exact pre-set, so every state
of a piece can still be steered into its successor (the law stays
feasible); ``K_j`` may be slightly smaller than the maximal set, so a state
can be assigned a layer above its true minimum time.  Small problems
(pieces under ``max_rows`` rows) are computed exactly.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.lp import OPTIMAL, solve_lp
from pwactl.geometry.operations import chebyshev_ball
from pwactl.geometry.polytope import Polytope

__all__ = ["inner_simplify", "spread_rows", "MAX_TIGHTEN", "default_max_rows"]

#: Largest accepted tightening of a kept row, relative to its distance from the centre.
MAX_TIGHTEN = 0.02


def default_max_rows(n: int) -> int:
    """Row budget of a piece in dimension n (larger budgets: closer to exact, slower)."""
    return 12 * n


def spread_rows(A, k):
    """Indices of ``k`` rows of ``A`` (unit rows) with well-spread normals, sorted."""
    m = A.shape[0]
    if k >= m:
        return np.arange(m)
    chosen = [0]
    best = A @ A[0]  # largest cosine to the chosen set, per row
    for _ in range(k - 1):
        i = int(np.argmin(best))
        chosen.append(i)
        best = np.maximum(best, A @ A[i])
    return np.sort(np.array(chosen))


def _tighten(P, S, centre):
    """Inner polytope ``{A_S x <= b_S - t}`` inside ``P`` with small ``t >= 0``.

    For a dropped row ``i`` let ``y_i >= 0`` be the optimal dual of
    ``max a_i x s.t. A_S x <= b_S`` (so ``A_S' y_i = a_i``).  Then
    ``a_i x <= y_i'(b_S - t) <= b_i`` on the result whenever
    ``y_i' t >= y_i' b_S - b_i`` (the protrusion of ``O`` beyond row ``i``): one
    LP in ``t`` minimising the relative tightening ``sum t_k / (b_k - a_k c)``.
    Returns ``(Q, worst relative tightening)`` or ``(None, inf)``.
    """
    A, b = P.A, P.b
    keep = np.zeros(A.shape[0], dtype=bool)
    keep[S] = True
    AS, bS = A[keep], b[keep]
    depth = bS - AS @ centre
    Y, need = [], []
    for a, bi in zip(A[~keep], b[~keep]):
        res = solve_lp(-a, AS, bS)
        if res.status != OPTIMAL or res.dual is None:
            return None, np.inf
        y = np.asarray(res.dual[:AS.shape[0]])
        if np.abs(AS.T @ y - a).max() > 1e-7:
            return None, np.inf
        gap = float(y @ bS - bi)
        if gap > 0:
            Y.append(y)
            need.append(gap)
    if not Y:
        return Polytope(AS, bS, normalise=False), 0.0
    k = AS.shape[0]
    res = solve_lp(1.0 / depth, -np.array(Y), -np.array(need), lb=np.zeros(k), ub=depth)
    if res.status != OPTIMAL:
        return None, np.inf
    t = np.maximum(res.x, 0.0)
    return Polytope(AS, bS - t, normalise=False), float(np.max(t / depth))


def inner_simplify(P: Polytope, max_rows: int, centre=None):
    """A polytope inside ``P`` with at most about ``max_rows`` rows, or ``P`` itself.

    Tries ``max_rows`` spread rows, then 1.5 times as many, ..., and accepts
    the first whose relative tightening is at most ``MAX_TIGHTEN``.

    Returns
    -------
    Q : Polytope
    tightening : float
        The largest relative tightening of a kept row (0.0: exact).
    """
    m = P.n_rows
    if m <= max_rows:
        return P, 0.0
    if centre is None:
        centre, r = chebyshev_ball(P)
        if not (np.isfinite(r) and r > 0):
            return P, 0.0
    k = max_rows
    while k < m:
        Q, worst = _tighten(P, spread_rows(P.A, k), centre)
        if Q is not None and worst <= MAX_TIGHTEN:
            return Q, worst
        k = int(np.ceil(1.5 * k))
    return P, 0.0
