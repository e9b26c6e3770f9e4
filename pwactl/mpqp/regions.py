"""Critical regions of one mp-QP: the affine law of an active set and its minimal region.

The problem is ``min_z ½ z'Hz + (f + Fθ)'z  s.t.  A z <= b + Bθ,  θ ∈ Θ``.
For an active set ``𝒜`` whose rows ``A_𝒜`` are linearly independent (LICQ),
the KKT conditions give (with ``S = A_𝒜 H⁻¹ A_𝒜'``)

    λ(θ) = L θ + l,     L = -S⁻¹ (B_𝒜 + A_𝒜 H⁻¹ F),   l = -S⁻¹ (b_𝒜 + A_𝒜 H⁻¹ f)
    z(θ) = K θ + k,     K = -H⁻¹ (F + A_𝒜' L),        k = -H⁻¹ (f + A_𝒜' l)

and the critical region is ``{θ ∈ Θ : λ(θ) >= 0, A_i z(θ) <= b_i + B_i θ (i ∉ 𝒜)}``.
Every row of a region remembers where it came from (its *kind*: a multiplier,
a primal constraint, a row of Θ, or a cut made when removing an overlap), so
the explorer in :mod:`pwactl.mpqp.solve` knows which active set lies across a
facet.  The LPs (Chebyshev balls, redundancy, bounding boxes) are solved by the
certified compiled kernel of :mod:`pwactl.mpqp.certified_lps` first;
:func:`pwactl.geometry.lp.solve_lp_ineq` (DAQP with a HiGHS fallback, counted)
decides what it cannot certify or what lies near the threshold (a radius near
``MIN_RADIUS``, a redundancy margin near ``REDUNDANT_TOL``); the law of an active
set is the compiled Cholesky solve of
:func:`~pwactl.mpqp.region_geometry.active_set_law_kernel`; in two parameters the minimal form of a
region comes from a half-plane intersection sweep instead
(:func:`~pwactl.mpqp.region_geometry.polygon_facets`, verified on its vertices, LPs when
the check fails) and the LPs over a facet (a segment) are
closed-form.  The DAQP LPs go through :func:`_solve_lp`, the fast path of
``solve_lp_ineq`` (same call, same acceptance test, compiled) without its
result object; what it does not accept is handed to ``solve_lp_ineq`` itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pwactl.geometry import lp as _lp
from pwactl.geometry.lp import OPTIMAL, solve_lp_ineq
from pwactl.geometry.tolerances import (BIG, LICQ_TOL, MIN_RADIUS, MPQP_KERNEL_RADIUS_MARGIN,
                                        MPQP_KERNEL_REDUNDANT_MARGIN, REDUNDANT_TOL, REL_TOL)

from .compiled import (KERNEL_OPTIMAL, TOLS, active_set_law_kernel, box_sides, chebyshev_ball,
                       chebyshev_lp, coincidence, facet_chebyshev_lp, facet_frame, licq_bracket,
                       point_accepted, polygon_facets, ray_facets, ray_hit, redundancy_pass,
                       region_rows, violates)

__all__ = ["MPQPData", "Region", "active_set_law", "build_region", "reduce_rows", "region_box",
           "KIND_LAMBDA", "KIND_PRIMAL", "KIND_THETA", "KIND_CUT"]

KIND_LAMBDA = 0  #: row says λ_j(θ) >= 0 for constraint j of the active set
KIND_PRIMAL = 1  #: row says constraint i (not active) holds at z(θ)
KIND_THETA = 2   #: row of the parameter set Θ
KIND_CUT = 3     #: row added when an overlapping region was cut away


_ZERO_H: dict = {}
_LOWER: dict = {}


def _solve_lp(c, A, b):
    """``(status, x, fun)`` of ``min c'x  s.t.  A x <= b`` (``A`` float64, m >= 1 rows): the
    DAQP solve of :func:`~pwactl.geometry.lp.solve_lp_ineq` with its acceptance test, without
    building its result object (a few µs per LP, thousands of LPs per solve); whatever that
    fast path does not accept goes through :func:`solve_lp_ineq` itself (certificates of
    infeasibility, HiGHS)."""
    m, n = A.shape
    if m == 0:
        res = solve_lp_ineq(c, A, b)
        return res.status, res.x, res.fun
    H = _ZERO_H.get(n)
    if H is None:
        H = _ZERO_H[n] = np.zeros((n, n))
    bs = _LOWER.get(m)
    if bs is None:
        bs = _LOWER[m] = (np.full(m, -1e30), np.zeros(m, dtype=np.int32))
    x, _, flag, _info = _lp._daqp_call(H, c, A, b, bs[0], bs[1])
    _lp._COUNTS["daqp"] += 1
    # the acceptance thresholds of solve_lp_ineq (both 1e3 FEAS_TOL there)
    if (flag == 1 or flag == 2) and point_accepted(A, x, b, _lp._FAST_FEAS, _lp._FAST_FEAS):
        return OPTIMAL, x, float(c.dot(x))
    res = solve_lp_ineq(c, A, b)
    return res.status, res.x, res.fun


class MPQPData:
    """The problem's matrices with the products every active set reuses.

    Parameters
    ----------
    H, f, F, A, b, B : numpy.ndarray
        As in :func:`pwactl.mpqp.solve.solve_mpqp` (already validated).
    theta_A, theta_b : numpy.ndarray
        Θ in H-form with unit-norm rows.

    Raises
    ------
    numpy.linalg.LinAlgError
        When ``H`` is not positive definite.
    """

    def __init__(self, H, f, F, A, b, B, theta_A, theta_b):
        self.H, self.f, self.F, self.A, self.b, self.B = H, f, F, A, b, B
        self.nz, self.nth, self.m = H.shape[0], F.shape[1], A.shape[0]
        Linv = np.linalg.inv(np.linalg.cholesky(H))     # H⁻¹ = L⁻ᵀ L⁻¹
        Hinv = Linv.T @ Linv
        self.Hinv = 0.5 * (Hinv + Hinv.T)
        self.AHinv = A @ self.Hinv                     # m x nz
        self.G = self.AHinv @ A.T                      # m x m
        self.AHF = self.AHinv @ F                      # m x nth
        self.AHf = self.AHinv @ f                      # m
        self.z0K = -self.Hinv @ F
        self.z0k = -self.Hinv @ f
        norms = np.linalg.norm(A, axis=1)
        self.A_unit = A / np.where(norms > 0, norms, 1.0)[:, None]
        self.A_norm = norms
        self.B_norm = np.linalg.norm(B, axis=1)
        self.theta_A = np.ascontiguousarray(theta_A)
        self.theta_b = np.ascontiguousarray(theta_b)
        self.theta_box = None   # (lo, hi) of Θ when known: rows strictly outside it are dropped
        self.laws: dict = {}    # active set -> active_set_law(...) (the explorer asks again and again)
        self.licq: dict = {}    # active set -> licq_holds(...)
        # per-row scales of build_region's zero-row test (rows of Θ: 1), extended by Θ's rows
        nT = self.theta_b.size
        one = np.ones(nT)
        self.absG = np.abs(self.G)
        self.scale_row = np.concatenate([np.abs(self.AHF).sum(axis=1) + np.abs(B).sum(axis=1), one])
        self.rscale_row = np.concatenate([np.abs(b) + np.abs(self.AHf), one])


@dataclass(eq=False)
class Region:
    """A full-dimensional critical region (or a piece of one) during exploration.

    ``rows θ <= rhs`` is minimal with unit-norm rows; ``kind[r]``/``index[r]``
    say where row ``r`` comes from and ``coincident[r]`` how many rows of the
    unreduced description lie on the same hyperplane (1 = a simple facet).
    ``degenerate`` is set when some inactive constraint is active on the
    whole region or some multiplier vanishes on it (only such regions can
    overlap another).  ``piece`` marks the part of a region left after
    cutting away overlaps.  ``done[r]`` tells whether facet ``r`` has been
    explored.
    """

    rows: np.ndarray
    rhs: np.ndarray
    kind: np.ndarray
    index: np.ndarray
    coincident: np.ndarray
    K: np.ndarray
    k: np.ndarray
    active: tuple
    degenerate: bool
    piece: bool
    centre: np.ndarray
    radius: float
    done: np.ndarray = field(default=None)

    def __post_init__(self):
        if self.done is None:
            self.done = np.zeros(self.rows.shape[0], dtype=bool)

    def contains(self, theta, tol) -> bool:
        return not violates(self.rows, self.rhs, theta, tol)


def licq_holds(d: MPQPData, act) -> bool:
    """LICQ of the rows ``A[act]``: Gram matrix of the unit rows well conditioned."""
    hit = d.licq.get(act)
    if hit is None:
        hit = d.licq[act] = _licq(d, act)
    return hit


def _licq(d: MPQPData, act) -> bool:
    s = len(act)
    if s == 0:
        return True
    if s > d.nz:
        return False
    if s == 1:
        return bool(d.A_norm[act[0]] > 0)
    a = np.asarray(act, dtype=np.int64)
    verdict = licq_bracket(d.A_unit, a, LICQ_TOL)   # Cholesky of the Gram matrix shifted by 2τ, τ/2
    if verdict >= 0:
        return bool(verdict)
    U = d.A_unit[a]
    return bool(np.linalg.eigvalsh(U @ U.T)[0] > LICQ_TOL)


def active_set_law(d: MPQPData, act):
    """Affine optimiser and multipliers of the active set ``act`` (LICQ assumed).

    Returns
    -------
    K, k : optimiser ``z = Kθ + k``
    L, l : multipliers of ``act``, ``λ = Lθ + l``
    P, p : all primal rows, ``A z(θ) - b - Bθ = Pθ - p`` (``<= 0`` means feasible)

    Results are cached per active set in ``d.laws`` (callers must not modify them).
    """
    hit = d.laws.get(act)
    if hit is None:
        hit = d.laws[act] = _active_set_law(d, act)
    return hit


def _active_set_law(d: MPQPData, act):
    if len(act) == 0:
        K, k = d.z0K, d.z0k
        L = np.zeros((0, d.nth))
        l = np.zeros(0)
        P = -d.AHF - d.B
        p = d.b + d.AHf
        return K, k, L, l, P, p
    ok, K, k, L, l, P, p = active_set_law_kernel(d.G, d.B, d.AHF, d.b, d.AHf, d.AHinv, d.z0K,
                                                 d.z0k, np.asarray(act, dtype=np.int64))
    if ok:
        return K, k, L, l, P, p
    a = list(act)
    S = d.G[np.ix_(a, a)]
    rhs = np.hstack([d.B[a] + d.AHF[a], (d.b[a] + d.AHf[a])[:, None]])
    X = np.linalg.solve(S, rhs)
    L = -X[:, :-1]
    l = -X[:, -1]
    HA = d.AHinv[a].T                         # H⁻¹ A_𝒜'  (nz x s)
    K = d.z0K - HA @ L
    k = d.z0k - HA @ l
    Ga = d.G[:, a]
    P = -d.AHF - Ga @ L - d.B                 # A K - B
    p = d.b + d.AHf + Ga @ l                  # b - A k
    return K, k, L, l, P, p


def region_box(d: MPQPData):
    """A box ``(lo, hi)`` containing Θ (and so every region): ``d.theta_box``, or ±BIG."""
    if d.theta_box is not None:
        return d.theta_box
    return np.full(d.nth, -BIG), np.full(d.nth, BIG)


def _coincidence(rows, rhs, box):
    """For each row the number of rows on (numerically) the same hyperplane (itself
    included), and a mask that drops a row only when another kept row implies it
    on the whole box ``(lo, hi)`` containing the polytope.

    Nearly parallel rows are common (the rows of a critical region all carry the
    same small input gain), and keeping only the tightest of a group whose normals
    differ by ~1e-5 loses a constraint that cuts elsewhere in the box; so a row
    ``j`` goes only when ``b_i + max_box (a_j - a_i) θ <= b_j + REDUNDANT_TOL``
    for a kept row ``i`` (then ``a_i θ <= b_i`` implies ``a_j θ <= b_j`` on the box).
    """
    order = np.argsort(rhs, kind="stable")
    return coincidence(np.ascontiguousarray(rows), np.ascontiguousarray(rhs), order, box[0], box[1],
                       REL_TOL, REDUNDANT_TOL)


def chebyshev(rows, rhs, kernel=True):
    """Centre and radius of the largest ball in ``rows θ <= rhs`` (unit rows); one LP, by the
    certified compiled :func:`~pwactl.mpqp.certified_lps.chebyshev_ball` (``kernel``; a radius
    within ``MPQP_KERNEL_RADIUS_MARGIN`` of ``MIN_RADIUS`` is re-solved), else by the
    status-checked :func:`solve_lp_ineq` (DAQP, HiGHS fallback).  Where the optimal centre is
    not unique the two may return different centres."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    rhs = np.ascontiguousarray(rhs, dtype=np.float64)
    if kernel:
        st, centre, radius = chebyshev_ball(rows, rhs, BIG, TOLS)
        return _chebyshev_checked(rows, rhs, st, centre, radius)
    return _chebyshev_daqp(rows, rhs)


def _chebyshev_checked(rows, rhs, st, centre, radius):
    """The kernel's ball ``(st, centre, radius)`` when certified and its radius is away from
    ``MIN_RADIUS``, else the status-checked LP's."""
    if st == KERNEL_OPTIMAL and abs(radius - MIN_RADIUS) > MPQP_KERNEL_RADIUS_MARGIN:
        return centre, float(radius)
    return _chebyshev_daqp(rows, rhs)


def _chebyshev_daqp(rows, rhs):
    n = rows.shape[1]
    c, Ab, bb = chebyshev_lp(rows, rhs, BIG)
    st, x, _ = _solve_lp(c, Ab, bb)
    if st != OPTIMAL:
        return None, -np.inf
    return x[:n], float(x[n])


def reduce_rows(rows, rhs, kind, index, counters, box):
    """Minimal form of a polytope given by unit rows, keeping the rows' origins.

    ``box = (lo, hi)`` must contain the polytope (Θ's bounding box); it only
    serves to decide safely which of several nearly parallel rows may go.

    Returns ``(rows, rhs, kind, index, coincident, centre, radius)`` or ``None``
    when the set is not full-dimensional (Chebyshev radius <= ``MIN_RADIUS``).

    Rows that are certainly facets are found without LPs by shooting a ray from
    the Chebyshev centre along each normal (a hit point that lies on that row's
    hyperplane alone proves the row is a facet); only the rest get an LP.
    """
    coinc, keep = _coincidence(rows, rhs, box)
    rows, rhs, kind, index, coinc = rows[keep], rhs[keep], kind[keep], index[keep], coinc[keep]
    centre, radius = chebyshev(rows, rhs)
    return _reduce_filtered(rows, rhs, kind, index, coinc, centre, radius, counters)


def _reduce_filtered(rows, rhs, kind, index, coinc, centre, radius, counters):
    """:func:`reduce_rows` after the parallel-row filter and the Chebyshev ball."""
    counters["lps"] += 1
    if not radius > MIN_RADIUS:
        return None
    m, n = rows.shape
    if n == 2:                                 # a polygon: half-plane intersection, no more LPs
        keep2 = _polygon_facets(rows, rhs)
        if keep2 is not None:
            counters["polygon_reductions"] += 1
            return (np.ascontiguousarray(rows[keep2]), rhs[keep2].copy(), kind[keep2], index[keep2],
                    coinc[keep2], centre, radius)
    facet = ray_facets(rows, rhs, centre, MIN_RADIUS)
    keep = np.ones(m, dtype=bool)
    undecided = np.flatnonzero(~facet)
    if undecided.size > 3 * n:                 # a bounding box (2n LPs) settles most of them
        ok_lo, ok_hi, lo, hi = box_sides(rows, rhs, centre, TOLS)   # compiled, certified LPs
        counters["lps"] += 2 * n
        counters["kernel_lps"] += 2 * n
        margin = MPQP_KERNEL_REDUNDANT_MARGIN         # rows nearer the threshold: the LP rule
        if not (ok_lo.all() and ok_hi.all()):         # only the uncertified sides by DAQP
            # (the margin stays: a row the box no longer drops is decided by the LP rule)
            lo, hi = _box_sides(rows, rhs, ok_lo, ok_hi, lo, hi, counters)
        if lo is not None:
            u = rows[undecided]
            boxmax = np.maximum(u * hi, u * lo).sum(axis=1)
            thr = rhs[undecided] - REDUNDANT_TOL
            red = boxmax < thr - margin * (1.0 + np.abs(thr))   # strictly inside: cannot be a facet
            keep[undecided[red]] = False
            undecided = undecided[~red]
    _redundancy_lps(rows, rhs, keep, undecided, centre, counters)
    return (np.ascontiguousarray(rows[keep]), rhs[keep].copy(), kind[keep], index[keep], coinc[keep],
            centre, radius)


def _redundancy_lps(rows, rhs, keep, undecided, centre, counters):
    """The LP rule of :func:`reduce_rows` for the rows ``undecided`` in turn (``keep`` updated):
    row ``i`` goes when ``max rows[i] θ`` over the kept rows (row ``i`` relaxed by 1) is
    ``<= rhs[i] + REDUNDANT_TOL``.  The compiled kernel decides what it can certify away from
    the threshold; the other rows are decided by the status-checked :func:`solve_lp_ineq`."""
    order = np.asarray(undecided, dtype=np.int64)
    pos = 0
    while pos < order.size:
        stop, nlp = redundancy_pass(rows, rhs, keep, order, pos, centre, 1.0, REDUNDANT_TOL, TOLS)
        counters["lps"] += nlp
        counters["kernel_lps"] += nlp
        if stop >= order.size:
            break
        i = order[stop]
        keep[i] = True
        sel = np.flatnonzero(keep)
        bi = rhs[sel].copy()
        bi[np.searchsorted(sel, i)] += 1.0
        st, _, fun = _solve_lp(-rows[i], rows[sel], bi)
        counters["lps"] += 1
        counters["kernel_fallbacks"] += 1
        if st == OPTIMAL and -fun <= rhs[i] + REDUNDANT_TOL:
            keep[i] = False
        pos = stop + 1


def _polygon_facets(rows, rhs):
    """Minimal rows of a bounded polygon ``rows θ <= rhs`` (unit rows, 2-D) by the
    half-plane intersection sweep over the normals' angles, or ``None`` when the
    result cannot be trusted (then the LPs decide).

    A row goes when the vertex of its two angular neighbours satisfies it to within
    ``REDUNDANT_TOL`` (that vertex is where the row's maximum over the other rows
    is attained, so this is the LP rule of :func:`reduce_rows`).  The result is
    accepted only if every input row holds at every vertex of the result (within
    ``REDUNDANT_TOL``: the dropped rows are implied) and every kept edge is longer
    than ``MIN_RADIUS`` (no weakly redundant row is kept).  The sweep itself is the
    compiled :func:`~pwactl.mpqp.region_geometry.polygon_facets`.
    """
    order = np.argsort(np.arctan2(rows[:, 1], rows[:, 0]), kind="stable")
    ok, keep = polygon_facets(np.ascontiguousarray(rows, dtype=np.float64),
                              np.ascontiguousarray(rhs, dtype=np.float64), order, REL_TOL,
                              REDUNDANT_TOL, MIN_RADIUS)
    return keep if ok else None


def _box_sides(rows, rhs, ok_lo, ok_hi, lo, hi, counters):
    """The sides of a bounding box of ``rows θ <= rhs`` (bounded, non-empty) the kernel could
    not certify (``ok_lo``/``ok_hi`` False), by the status-checked LP (one each); returns
    ``(lo, hi)``, or ``(None, None)`` when one of those LPs is not optimal."""
    n = rows.shape[1]
    lo, hi = lo.copy(), hi.copy()
    A = np.ascontiguousarray(rows)
    for j in range(n):
        for sign, ok in ((1.0, ok_lo[j]), (-1.0, ok_hi[j])):
            if ok:
                continue
            e = np.zeros(n)
            e[j] = sign
            st, _, fun = _solve_lp(e, A, rhs)
            counters["lps"] += 1
            counters["kernel_fallbacks"] += 1
            if st != OPTIMAL:
                return None, None
            if sign > 0:
                lo[j] = fun
            else:
                hi[j] = -fun
    return lo, hi


def build_region(d: MPQPData, act, counters):
    """The critical region of active set ``act`` (a sorted tuple), or ``None``.

    ``None`` when LICQ fails, the region is empty or lower-dimensional.
    """
    counters["active_sets_tried"] += 1
    if not licq_holds(d, act):
        counters["licq_rejected"] += 1
        return None
    K, k, L, l, P, p = active_set_law(d, act)
    lo, hi = region_box(d)
    empty, degenerate, rows, rhs, kind, index, coinc = region_rows(
        np.asarray(act, dtype=np.int64), L, l, P, p, d.theta_A, d.theta_b, d.scale_row,
        d.rscale_row, d.absG, REL_TOL, lo, hi, d.theta_box is not None, REDUNDANT_TOL)
    if empty:
        counters["empty"] += 1
        return None            # a constant constraint that is violated: empty region
    centre, radius = chebyshev(rows, rhs)
    red = _reduce_filtered(rows, rhs, kind, index, coinc, centre, radius, counters)
    if red is None:
        counters["lower_dim"] += 1
        return None
    rows, rhs, kind, index, coinc, centre, radius = red
    return Region(rows, rhs, kind, index, coinc, K, k, tuple(int(i) for i in act), degenerate,
                  False, centre, radius)


def facet_point(region: Region, r, step):
    """A point in the relative interior of facet ``r``, away from its boundary.

    First the hit point of the ray from the Chebyshev centre along the normal;
    when that lies too close to another row (within ``10 * step``), the
    Chebyshev centre of the facet (an LP in its hyperplane).  Returns
    ``(point, radius_in_facet, lps_used)``; radius ``<= MIN_RADIUS`` means the
    facet is (numerically) lower-dimensional.
    """
    rows, rhs = region.rows, region.rhs
    a = rows[r]
    p, low = ray_hit(rows, rhs, region.centre, r)
    if low > 10.0 * step:
        return p, float(low), 0
    ok, p0, V, c, A, b = facet_chebyshev_lp(rows, rhs, r, REL_TOL, BIG)   # one compiled call
    if ok:
        st, x, _ = _solve_lp(c, A, b)
        if st != OPTIMAL:
            return None, -np.inf, 1
        n1 = V.shape[1]
        return p0 + V @ x[:n1], float(x[n1]), 1
    keep = np.ones(rows.shape[0], dtype=bool)
    keep[r] = False
    c, rad = frame_chebyshev(FacetFrame(rows[keep], rhs[keep], a, rhs[r]))
    return c, rad, 1


class FacetFrame:
    """``{θ : rows θ <= rhs, a θ = beta}`` in coordinates ``y`` of the hyperplane:
    ``θ = p0 + V y`` (``V`` orthonormal, n x (n-1)), constraints ``Ry y <= by``."""

    def __init__(self, rows, rhs, a, beta):
        self.a, self.beta = a, beta
        self.empty, self.p0, self.V, self.Ry, self.by, self.nrm = facet_frame(
            np.ascontiguousarray(rows), np.ascontiguousarray(rhs), np.ascontiguousarray(a),
            float(beta), REL_TOL)

    def interval(self):
        """``(lo, hi)`` of ``y`` when the facet is a segment (n = 2), else ``None``."""
        if self.V.shape[1] != 1:
            return None
        r = self.Ry[:, 0]
        up, dn = r > 0, r < 0
        hi = float(np.min(self.by[up] / r[up])) if np.any(up) else np.inf
        lo = float(np.max(self.by[dn] / r[dn])) if np.any(dn) else -np.inf
        return lo, hi

    def max_of(self, c, counters):
        """``max c'θ`` over the facet (``None`` if the LP is not optimal: empty or unbounded).

        A segment (n = 2) is solved in closed form, without an LP."""
        cy = self.V.T @ c
        if self.V.shape[1] == 0 or self.Ry.shape[0] == 0:
            return float(c @ self.p0) if self.V.shape[1] == 0 else None
        iv = self.interval()
        if iv is not None:
            lo, hi = iv
            if self.empty or lo > hi:
                return None
            top = max(cy[0] * lo, cy[0] * hi) if cy[0] != 0.0 else 0.0
            if not np.isfinite(top):
                return None
            return float(c @ self.p0 + top)
        st, _, fun = _solve_lp(-cy, self.Ry, self.by)
        counters["lps"] += 1
        if st != OPTIMAL:
            return None
        return float(c @ self.p0 - fun)


def frame_chebyshev(fr: FacetFrame):
    """Chebyshev centre (as a point θ) and radius of a facet, measured in its hyperplane."""
    if fr.empty:
        return None, -np.inf
    if fr.V.shape[1] == 0:
        return fr.p0.copy(), np.inf
    if fr.Ry.shape[0] == 0:
        return None, np.inf
    iv = fr.interval()
    if iv is not None and np.isfinite(iv[0]) and np.isfinite(iv[1]):   # a segment: closed form
        lo, hi = iv
        return fr.p0 + fr.V[:, 0] * (0.5 * (lo + hi)), 0.5 * (hi - lo)
    # DAQP's centre (the facet point decides the order in which regions are found)
    y, rad = chebyshev(fr.Ry / fr.nrm[:, None], fr.by / fr.nrm, kernel=False)
    if y is None:
        return None, -np.inf
    return fr.p0 + fr.V @ y, rad
