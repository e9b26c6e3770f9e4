"""Critical regions of one mp-QP: the affine law of an active set and its minimal region.

The problem is ``min_z ½ z'Hz + (f + Fθ)'z  s.t.  A z <= b + Bθ,  θ ∈ Θ``.
For an active set ``𝒜`` whose rows ``A_𝒜`` are linearly independent (LICQ),
the KKT conditions give (with ``S = A_𝒜 H⁻¹ A_𝒜'``)

    λ(θ) = L θ + l,     L = -S⁻¹ (B_𝒜 + A_𝒜 H⁻¹ F),   l = -S⁻¹ (b_𝒜 + A_𝒜 H⁻¹ f)
    z(θ) = K θ + k,     K = -H⁻¹ (F + A_𝒜' L),        k = -H⁻¹ (f + A_𝒜' l)

and the critical region is ``{θ ∈ Θ : λ(θ) >= 0, A_i z(θ) <= b_i + B_i θ (i ∉ 𝒜)}``.
Every row of a region remembers where it came from (its *kind*: a multiplier,
a primal constraint, a row of Θ, or a cut made when removing an overlap), so
the explorer in :mod:`pwactl.law.mpqp` knows which active set lies across a
facet.  All small LPs go through :func:`pwactl.geometry.lp.solve_lp_ineq`
(DAQP with a HiGHS fallback, counted); in two parameters the minimal form of a
region comes from a half-plane intersection sweep instead (verified on its
vertices, LPs when the check fails) and the LPs over a facet (a segment) are
closed-form.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pwactl.geometry.lp import OPTIMAL, solve_lp_ineq
from pwactl.geometry.tolerances import BIG, LICQ_TOL, MIN_RADIUS, REDUNDANT_TOL, REL_TOL

__all__ = ["MPQPData", "Region", "active_set_law", "build_region", "reduce_rows", "region_box",
           "KIND_LAMBDA", "KIND_PRIMAL", "KIND_THETA", "KIND_CUT"]

KIND_LAMBDA = 0  #: row says λ_j(θ) >= 0 for constraint j of the active set
KIND_PRIMAL = 1  #: row says constraint i (not active) holds at z(θ)
KIND_THETA = 2   #: row of the parameter set Θ
KIND_CUT = 3     #: row added when an overlapping region was cut away


class MPQPData:
    """The problem's matrices with the products every active set reuses.

    Parameters
    ----------
    H, f, F, A, b, B : numpy.ndarray
        As in :func:`pwactl.law.mpqp.solve_mpqp` (already validated).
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
        self.kinds: dict = {}   # |act| -> kind column of build_region's rows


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
        return bool(np.all(self.rows @ theta <= self.rhs + tol))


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
    U = d.A_unit[list(act)]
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


def _box_max(rows, box):
    """``max rows θ`` over the box ``(lo, hi)`` (one value per row)."""
    lo, hi = box
    return np.maximum(rows * hi, rows * lo).sum(axis=1)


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
    m = rows.shape[0]
    M = rows @ rows.T
    par = M >= 1.0 - REL_TOL
    same_b = np.abs(rhs[:, None] - rhs[None, :]) <= REL_TOL * (1.0 + np.abs(rhs[:, None]))
    coinc = (par & same_b).sum(axis=1)
    keep = np.ones(m, dtype=bool)
    npar = par.sum(axis=1)
    if m and np.any(npar > 1):  # some parallel pairs: drop the ones a tighter row implies
        order = np.argsort(rhs, kind="stable")
        for j in order[npar[order] > 1]:       # rows without a parallel partner stay
            grp = np.flatnonzero(par[j] & keep)
            grp = grp[(grp != j) & (rhs[grp] <= rhs[j])]
            if grp.size == 0:
                continue
            worst = rhs[grp] + _box_max(rows[j][None, :] - rows[grp], box)
            if np.any(worst <= rhs[j] + REDUNDANT_TOL):
                keep[j] = False
    return coinc, keep


def chebyshev(rows, rhs):
    """Centre and radius of the largest ball in ``rows θ <= rhs`` (unit rows); one LP."""
    m, n = rows.shape
    Ab = np.empty((m + 1, n + 1))
    Ab[:m, :n] = rows
    Ab[:m, n] = 1.0
    Ab[m, :n] = 0.0
    Ab[m, n] = 1.0
    bb = np.empty(m + 1)
    bb[:m] = rhs
    bb[m] = BIG
    c = np.zeros(n + 1)
    c[n] = -1.0
    res = solve_lp_ineq(c, Ab, bb)
    if res.status != OPTIMAL:
        return None, -np.inf
    return res.x[:n], float(res.x[n])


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
    s = rhs - rows @ centre                    # distances of the centre to each hyperplane
    M = rows @ rows.T
    margin = s[None, :] - s[:, None] * M       # slack of row j at the hit point of ray i
    np.fill_diagonal(margin, np.inf)
    facet = margin.min(axis=1) > MIN_RADIUS
    keep = np.ones(m, dtype=bool)
    undecided = np.flatnonzero(~facet)
    if undecided.size > 3 * n:                 # a bounding box (2n LPs) settles most of them
        lo, hi = _box(rows, rhs, counters)
        if lo is not None:
            u = rows[undecided]
            boxmax = np.maximum(u * hi, u * lo).sum(axis=1)
            red = boxmax < rhs[undecided] - REDUNDANT_TOL   # strictly inside: cannot be a facet
            keep[undecided[red]] = False
            undecided = undecided[~red]
    for i in undecided:
        keep[i] = True
        sel = np.flatnonzero(keep)
        Ai = rows[sel]
        bi = rhs[sel].copy()
        bi[np.searchsorted(sel, i)] += 1.0
        res = solve_lp_ineq(-rows[i], Ai, bi)
        counters["lps"] += 1
        if res.status == OPTIMAL and -res.fun <= rhs[i] + REDUNDANT_TOL:
            keep[i] = False
    return (np.ascontiguousarray(rows[keep]), rhs[keep].copy(), kind[keep], index[keep], coinc[keep],
            centre, radius)


def _polygon_facets(rows, rhs):
    """Minimal rows of a bounded polygon ``rows θ <= rhs`` (unit rows, 2-D) by the
    half-plane intersection sweep over the normals' angles, or ``None`` when the
    result cannot be trusted (then the LPs decide).

    A row goes when the vertex of its two angular neighbours satisfies it to within
    ``REDUNDANT_TOL`` (that vertex is where the row's maximum over the other rows
    is attained, so this is the LP rule of :func:`reduce_rows`).  The result is
    accepted only if every input row holds at every vertex of the result (within
    ``REDUNDANT_TOL``: the dropped rows are implied) and every kept edge is longer
    than ``MIN_RADIUS`` (no weakly redundant row is kept).
    """
    m = rows.shape[0]
    if m < 3:
        return None
    ang = np.arctan2(rows[:, 1], rows[:, 0])
    order = np.argsort(ang, kind="stable").tolist()
    ax, ay, bb = rows[:, 0].tolist(), rows[:, 1].tolist(), rhs.tolist()

    def vertex(i, j):
        det = ax[i] * ay[j] - ay[i] * ax[j]
        if det == 0.0:
            return None
        return ((bb[i] * ay[j] - ay[i] * bb[j]) / det, (ax[i] * bb[j] - bb[i] * ax[j]) / det)

    dq = []
    for k in order:
        if dq and ax[dq[-1]] * ax[k] + ay[dq[-1]] * ay[k] >= 1.0 - REL_TOL:   # same direction
            if bb[k] >= bb[dq[-1]]:
                continue
            dq.pop()
        while len(dq) >= 2 and not _inside(vertex(dq[-2], dq[-1]), k, ax, ay, bb):
            dq.pop()
        while len(dq) >= 2 and not _inside(vertex(dq[0], dq[1]), k, ax, ay, bb):
            dq.pop(0)
        dq.append(k)
    while len(dq) >= 3 and not _inside(vertex(dq[-2], dq[-1]), dq[0], ax, ay, bb):
        dq.pop()
    while len(dq) >= 3 and not _inside(vertex(dq[0], dq[1]), dq[-1], ax, ay, bb):
        dq.pop(0)
    if len(dq) < 3:
        return None
    V = []
    for t in range(len(dq)):
        v = vertex(dq[t], dq[(t + 1) % len(dq)])
        if v is None:
            return None
        V.append(v)
    V = np.array(V)                                   # V[t] = edge dq[t] ∩ edge dq[t+1]
    if not np.all(np.isfinite(V)) or np.max(V @ rows.T - rhs) > REDUNDANT_TOL:
        return None
    edge = np.linalg.norm(V - np.roll(V, 1, axis=0), axis=1)   # edge dq[t] runs V[t-1] -> V[t]
    if not np.all(edge > MIN_RADIUS):
        return None
    keep = np.zeros(m, dtype=bool)
    keep[dq] = True
    return keep


def _inside(v, k, ax, ay, bb):
    """The vertex ``v`` lies strictly inside row ``k`` (by more than ``REDUNDANT_TOL``), so
    the rows meeting at ``v`` stay; ``None`` (parallel rows) counts as inside."""
    return v is None or ax[k] * v[0] + ay[k] * v[1] < bb[k] - REDUNDANT_TOL


def _box(rows, rhs, counters):
    """Bounding box of ``rows θ <= rhs`` (bounded, non-empty): 2n LPs."""
    n = rows.shape[1]
    lo, hi = np.empty(n), np.empty(n)
    A = np.ascontiguousarray(rows)
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        r1 = solve_lp_ineq(e, A, rhs)
        r2 = solve_lp_ineq(-e, A, rhs)
        counters["lps"] += 2
        if r1.status != OPTIMAL or r2.status != OPTIMAL:
            return None, None
        lo[j], hi[j] = r1.fun, -r2.fun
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
    a = list(act)
    ns, nT = len(a), d.theta_b.size
    inactive = np.ones(d.m, dtype=bool)
    inactive[a] = False
    idx_i = np.flatnonzero(inactive)
    index = np.concatenate([np.asarray(a, dtype=np.int64), idx_i, np.arange(nT, dtype=np.int64)])
    kind = d.kinds.get(ns)
    if kind is None:
        kind = d.kinds[ns] = np.concatenate([np.full(ns, KIND_LAMBDA), np.full(d.m - ns, KIND_PRIMAL),
                                             np.full(nT, KIND_THETA)]).astype(np.int64)
    rows = np.empty((ns + d.m - ns + nT, d.nth))
    rows[:ns] = -L
    rows[ns:d.m] = P[idx_i]
    rows[d.m:] = d.theta_A
    rhs = np.concatenate([l, p[idx_i], d.theta_b])
    # scales against which a row counts as numerically zero (identically active / zero multiplier)
    ext = index.copy()
    ext[d.m:] += d.m                          # Θ's rows in the extended scale vectors
    scale = d.scale_row[ext]
    rscale = d.rscale_row[ext]
    if ns:
        absL = np.abs(L).sum(axis=1)
        Ga = d.absG[np.ix_(idx_i, a)]
        scale[:ns] += absL
        scale[ns:d.m] += Ga @ absL
        absl = np.abs(l)
        rscale[:ns] += absl
        rscale[ns:d.m] += Ga @ absl
    box = region_box(d)
    norms = np.sqrt(np.einsum("ij,ij->i", rows, rows))
    zero = norms <= REL_TOL * (1.0 + scale)
    degenerate = False
    if np.any(zero):
        # numerically constant rows (their variation over Θ's box is round-off)
        zb, zs = rhs[zero], REL_TOL * (1.0 + rscale[zero])
        if np.any(zb < -zs):
            counters["empty"] += 1
            return None        # a constant constraint that is violated: empty region
        # a constraint active everywhere, or a multiplier zero everywhere, on the region
        degenerate = bool(np.any(zb <= zs))
        nz = ~zero
        rows, rhs, kind, index, norms = rows[nz], rhs[nz], kind[nz], index[nz], norms[nz]
    rows = rows / norms[:, None]
    rhs = rhs / norms
    if d.theta_box is not None:               # rows no point of Θ's box reaches: redundant
        boxmax = _box_max(rows, box)
        far = (boxmax < rhs - REDUNDANT_TOL) & (kind != KIND_THETA)
        if np.any(far):
            rows, rhs, kind, index = rows[~far], rhs[~far], kind[~far], index[~far]
    red = reduce_rows(rows, rhs, kind, index, counters, box)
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
    s = rhs - rows @ region.centre
    p = region.centre + s[r] * a
    slack = rhs - rows @ p
    slack[r] = np.inf
    if slack.min() > 10.0 * step:
        return p, float(slack.min()), 0
    keep = np.ones(rows.shape[0], dtype=bool)
    keep[r] = False
    c, rad = frame_chebyshev(FacetFrame(rows[keep], rhs[keep], a, rhs[r]))
    return c, rad, 1


class FacetFrame:
    """``{θ : rows θ <= rhs, a θ = beta}`` in coordinates ``y`` of the hyperplane:
    ``θ = p0 + V y`` (``V`` orthonormal, n x (n-1)), constraints ``Ry y <= by``."""

    def __init__(self, rows, rhs, a, beta):
        n = a.size
        self.a, self.beta = a, beta
        self.p0 = beta * a
        if n == 1:
            self.V = np.zeros((1, 0))
        else:                     # Householder reflection taking e_0 to ±a: its other columns span a^⊥
            u = a.copy()
            u[0] += 1.0 if a[0] >= 0.0 else -1.0
            Hh = np.eye(n) - (2.0 / (u @ u)) * np.outer(u, u)
            self.V = np.ascontiguousarray(Hh[:, 1:])
        Ry = rows @ self.V
        by = rhs - rows @ self.p0
        nrm = np.linalg.norm(Ry, axis=1)
        par = nrm <= REL_TOL
        self.empty = bool(np.any(by[par] < -REL_TOL * (1.0 + np.abs(rhs[par]))))
        self.Ry = np.ascontiguousarray(Ry[~par])
        self.by = by[~par]
        self.nrm = nrm[~par]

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
        res = solve_lp_ineq(-cy, self.Ry, self.by)
        counters["lps"] += 1
        if res.status != OPTIMAL:
            return None
        return float(c @ self.p0 - res.fun)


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
    y, rad = chebyshev(fr.Ry / fr.nrm[:, None], fr.by / fr.nrm)
    if y is None:
        return None, -np.inf
    return fr.p0 + fr.V @ y, rad
