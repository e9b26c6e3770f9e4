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
3. accept when at least ``MIN_KEPT`` of ``KEEP_SAMPLES`` seeded sample points
   of ``P`` (half near its boundary, so the estimate is pessimistic) lie in
   the result — or, with a depth bound ``d`` (``[phases.NAME.synthesis]
   approx_depth``), when no kept row is tightened by more than ``d``, so every
   point ``d`` inside ``P`` is kept — otherwise retry with 1.5 times as many
   rows (up to ``row_growth`` times the budget, or all of them: no
   approximation).

A sample fraction lets each piece lose facets that minimum-time trajectories
ride along (they are bang-bang); the depth bound does not
(docs/min-time-layers.md).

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

__all__ = ["inner_simplify", "spread_rows", "protrusion_rows", "MIN_KEPT", "MAX_GROWTH",
           "default_max_rows"]

#: Smallest accepted fraction of sample points of P kept by the approximation.
MIN_KEPT = 0.95
#: Sample points used to estimate that fraction (boundary-biased: pessimistic).
KEEP_SAMPLES = 400
#: Largest row count of an approximation, in units of the budget ``max_rows`` (default of
#: ``[phases.NAME.synthesis] row_growth``).
MAX_GROWTH = 3
#: With a depth bound, the first try keeps this fraction of the rows (measured on the
#: powertrain: a 1e-5 bound keeps 80-100 % of a pre-set's rows).
DEPTH_FIRST_TRY = 0.6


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


def _exact_dual(AS, a, y):
    """Refine a backend's dual ``y`` (accurate to ~1e-6) to ``A_S' y = a`` to round-off, by
    least squares on its active rows; None when that fails (then no approximation)."""
    act = np.flatnonzero(y > 1e-6 * max(float(y.max(initial=0.0)), 1e-300))
    if act.size == 0:
        return None
    z, *_ = np.linalg.lstsq(AS[act].T, a, rcond=None)
    if np.any(z < 0):
        from scipy.optimize import nnls  # rarely needed: not imported by every worker

        z, _ = nnls(AS[act].T, a)
    if np.abs(AS[act].T @ z - a).max() > 1e-12:
        return None
    out = np.zeros_like(y)
    out[act] = z
    return out


def _certificates(P, S):
    """For the rows ``S`` of ``P`` kept: ``(keep mask, Y, need, extra)`` where, for every
    dropped row ``i`` that ``{A_S x <= b_S}`` protrudes beyond, ``Y`` holds the exact dual
    ``y_i`` of ``max a_i x s.t. A_S x <= b_S`` and ``need`` the protrusion
    ``y_i' b_S - b_i``; ``extra`` the dropped rows without an exact dual (kept as they
    are).  None when an LP fails."""
    A, b = P.A, P.b
    keep = np.zeros(A.shape[0], dtype=bool)
    keep[S] = True
    AS, bS = A[keep], b[keep]
    Y, need, extra = [], [], []
    for i in np.flatnonzero(~keep):
        a, bi = A[i], b[i]
        res = solve_lp(-a, AS, bS)
        if res.status != OPTIMAL or res.dual is None:
            return None
        y = _exact_dual(AS, a, np.asarray(res.dual[:AS.shape[0]]))
        if y is None:  # no exact certificate: keep the row itself (still sound)
            extra.append(i)
            continue
        gap = float(y @ bS - bi)
        if gap > 0:
            Y.append(y)
            need.append(gap)
    return keep, np.array(Y).reshape(-1, AS.shape[0]), np.array(need), extra


def _smallest_largest_tightening(Y, need, depth):
    """``min max_k t_k`` over the tightenings ``t`` of :func:`_tighten` (one LP); inf when
    it fails."""
    k = Y.shape[1]
    c = np.zeros(k + 1)
    c[-1] = 1.0
    rows = np.vstack([np.hstack([-Y, np.zeros((Y.shape[0], 1))]),
                      np.hstack([np.eye(k), -np.ones((k, 1))])])
    rhs = np.concatenate([-need, np.zeros(k)])
    res = solve_lp(c, rows, rhs, lb=np.zeros(k + 1), ub=np.append(depth, np.inf))
    return float(res.x[-1]) if res.status == OPTIMAL else np.inf


def _meet_certificates(t, Y, need):
    """``t`` raised until ``Y t >= need`` holds in floating point: the LP meets its rows
    only to its feasibility tolerance, and a piece could then stick out of ``P`` by ~1e-6
    (scaled), more than a small ``margin``.  Each short row raises only its largest
    multiplier's ``t_k`` (the least move); raising never breaks another row (``Y >= 0``)."""
    t = t.copy()
    for i in np.flatnonzero(need - Y @ t > 0.0):
        short = need[i] - Y[i] @ t
        if short > 0.0:
            k = int(np.argmax(Y[i]))
            t[k] += short / Y[i, k] * (1.0 + 1e-9) + 1e-15
    return t


def _tighten(P, S, centre, limit=None, fallback=False):
    """Inner polytope ``{A_S x <= b_S - t}`` inside ``P`` with small ``t >= 0``.

    For a dropped row ``i`` let ``y_i >= 0`` be the optimal dual of
    ``max a_i x s.t. A_S x <= b_S`` (so ``A_S' y_i = a_i``).  Then
    ``a_i x <= y_i'(b_S - t) <= b_i`` on the result whenever
    ``y_i' t >= y_i' b_S - b_i`` (the protrusion of ``O`` beyond row ``i``): one
    LP in ``t`` minimising the relative tightening ``sum t_k / (b_k - a_k c)``.
    ``limit``: also ``t <= limit`` (unit rows: then every point of ``P`` at least
    ``limit`` inside it stays in the result); when that is infeasible, None, or with
    ``fallback`` the smallest limit that is feasible (one more LP).
    Returns ``(Q, largest tightening t)`` or ``(None, inf)``.
    """
    A, b = P.A, P.b
    cert = _certificates(P, S)
    if cert is None:
        return None, np.inf
    keep, Y, need, extra = cert
    AS, bS = A[keep], b[keep]
    depth = bS - AS @ centre
    t = np.zeros(AS.shape[0])
    if Y.shape[0]:
        ub = depth if limit is None else np.minimum(depth, limit)
        res = solve_lp(1.0 / depth, -Y, -need, lb=np.zeros(t.size), ub=ub)
        if res.status != OPTIMAL and limit is not None and fallback:
            least = _smallest_largest_tightening(Y, need, depth)
            if np.isfinite(least):
                ub = np.minimum(depth, least * (1.0 + 1e-6) + 1e-12)
                res = solve_lp(1.0 / depth, -Y, -need, lb=np.zeros(t.size), ub=ub)
        if res.status != OPTIMAL:
            return None, np.inf
        t = _meet_certificates(np.maximum(res.x, 0.0), Y, need)
        if np.any(t > depth):
            return None, np.inf
    Q = Polytope(np.vstack([AS, A[extra]]), np.concatenate([bS - t, b[extra]]), normalise=False)
    return Q, float(np.max(t, initial=0.0))


def protrusion_rows(P: Polytope, k: int, centre):
    """``k`` rows of ``P`` chosen so that ``{A_S x <= b_S}`` protrudes little beyond ``P``.

    Start from ``k // 2`` spread rows; then, a few times, solve for every
    dropped row ``i`` how far the current outer polytope reaches beyond it,
    ``h_S(a_i) - b_i``, relative to P's depth ``b_i - a_i c`` at the centre,
    and add the worst rows (with the spread rule among them).  Deterministic.
    """
    A, b = P.A, P.b
    m = A.shape[0]
    if k >= m:
        return np.arange(m)
    S = list(spread_rows(A, max(P.dim + 1, k // 2)))
    depth = np.maximum(b - A @ centre, 1e-300)
    while len(S) < k:
        keep = np.zeros(m, dtype=bool)
        keep[S] = True
        AS, bS = A[keep], b[keep]
        rest = np.flatnonzero(~keep)
        gap = np.empty(rest.size)
        for q, i in enumerate(rest):
            res = solve_lp(-A[i], AS, bS)
            gap[q] = np.inf if res.status != OPTIMAL else (-res.fun - b[i]) / depth[i]
        if not np.any(gap > 0):
            break  # the kept rows already define P
        add = max(1, (k - len(S) + 1) // 2)
        order = rest[np.argsort(-gap, kind="stable")]
        S.extend(int(i) for i in order[:add] if gap[np.searchsorted(rest, i)] > 0)
    return np.sort(np.array(S[:k]))


def inner_simplify(P: Polytope, max_rows: int, centre=None, depth=None, growth=MAX_GROWTH):
    """A polytope inside ``P`` with at most ``growth * max_rows`` rows, or ``P`` itself.

    Tries ``max_rows`` rows chosen by :func:`protrusion_rows` (with ``depth``:
    ``DEPTH_FIRST_TRY`` of P's rows), then 1.5 times as many, ... up to
    ``growth * max_rows``, and accepts the first that is
    close enough to ``P``: with ``depth`` None, one that keeps at least
    ``MIN_KEPT`` of the sample points; with ``depth`` (scaled units), one that
    tightens no kept row by more than ``depth``, so that it contains every
    point of ``P`` at least ``depth`` inside ``P``.  ``P`` itself when it has
    at most ``max_rows`` rows, when the growth reaches its row count, or when no
    approximation could be built; otherwise, when none is accepted, the
    ``growth * max_rows`` one that keeps most samples (with ``depth``: that
    moves its rows least), so the row count stays bounded — the loss is
    returned and reported in the step diagnostics.

    Returns
    -------
    Q : Polytope
    loss : float
        Estimated fraction of P lost (0.0: exact): seeded sample points of
        P (half near the boundary) outside Q.
    """
    m = P.n_rows
    if m <= max_rows:
        return P, 0.0
    if centre is None:
        centre, r = chebyshev_ball(P)
        if not (np.isfinite(r) and r > 0):
            return P, 0.0
    from .sampling import sample_points

    pts = sample_points(P.A, P.b, centre, count=KEEP_SAMPLES, seed=0)
    cap = int(growth * max_rows)
    k = max_rows
    if depth is not None:  # a depth-bounded piece keeps most rows: skip the small tries
        k = min(cap, max(max_rows, int(np.ceil(DEPTH_FIRST_TRY * m))))
    best = (P, 0.0, -1.0)
    while k < m:
        S = protrusion_rows(P, k, centre)
        # at the cap: the smallest depth that these rows allow (bounded rows, no guarantee)
        Q, _ = _tighten(P, S, centre, limit=depth, fallback=k >= cap)
        if Q is not None:
            kept = float(Q.contains_points(pts, tol=0.0).mean())
            if depth is not None or kept >= MIN_KEPT:
                return Q, 1.0 - kept
            if kept > best[2]:
                best = (Q, 1.0 - kept, kept)
        if k >= cap:
            break
        k = min(int(np.ceil(1.5 * k)), cap)
    if k >= m:
        return P, 0.0  # the growth reached the exact piece: no approximation needed
    if best[2] > 0.0:
        return best[0], best[1]
    return P, 0.0
