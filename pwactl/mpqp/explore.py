"""The exploration loop of the mp-QP solver: start region, facet stepping, overlap cuts.

See :mod:`pwactl.mpqp.solve` for the algorithm; this module holds the state of
one solve (:class:`Explorer`).  QPs at single parameter points are solved by
DAQP directly (a few microseconds; the general :func:`~pwactl.geometry.lp.solve_qp`
costs ~50 µs of Python overhead per call) with ``solve_qp`` as the fallback.
"""

from __future__ import annotations

import math
from collections import deque
from itertools import combinations

import numpy as np

from pwactl.geometry.lp import INFEASIBLE, OPTIMAL, solve_qp
from pwactl.geometry.tolerances import (ACTIVE_TOL, BIG, CONTAIN_TOL, FEAS_TOL, LP_ITER_LIMIT,
                                        MIN_RADIUS, MPQP_BOUNDARY_TOL, MPQP_MIN_STEP, MPQP_STEP,
                                        REL_TOL)

from .compiled import (TOLS, facet_cuts, facets_to_skip, first_containing, law_matches, probe_step,
                       qp_point_feasible, touch)
from .regions import (KIND_CUT, KIND_LAMBDA, KIND_PRIMAL, FacetFrame, MPQPData, Region,
                      active_set_law, build_region, chebyshev, facet_point, frame_chebyshev,
                      licq_holds, reduce_rows, region_box)

__all__ = ["Explorer"]

_STEPS = (MPQP_STEP, MPQP_MIN_STEP)
_MAX_PIECES_PER_FACET = 64       # guard against cycling on a pathological facet
_MAX_SUBSETS = 512               # degenerate active-set enumeration cap per point
_MAX_START_TRIES = 64
_FACET_RETRIES = 3               # other facet points tried when no neighbour is found at the first
_INFEASIBLE = -2
_OUTSIDE = -3                    # a facet step left Θ
_NOT_FOUND = -1


def _daqp():
    import daqp
    return daqp.solve


def _simple_neighbour(R, r):
    """For a simple facet ``r`` of multiplier ``j`` or constraint ``j`` of region ``R``:
    ``(active set across it, kind of the matching facet there, j)`` -- ``𝒜 \\ {j}`` and a
    constraint facet, or ``𝒜 ∪ {j}`` and a multiplier facet; None for other facets."""
    if R.piece or R.coincident[r] != 1:
        return None
    kind, j = int(R.kind[r]), int(R.index[r])
    if kind == KIND_LAMBDA:
        return tuple(i for i in R.active if i != j), KIND_PRIMAL, j
    if kind == KIND_PRIMAL:
        return tuple(sorted(R.active + (j,))), KIND_LAMBDA, j
    return None


class Explorer:
    """State of one mp-QP solve: the regions found so far and the work queue."""

    def __init__(self, d: MPQPData, counters, seed: int):
        self.d = d
        self.c = counters
        self._seed = seed
        self._rng = None
        self.regions: list[Region] = []
        self.by_active: dict = {}
        self.failed: set = set()      # active sets whose region is empty/lower-dim/LICQ-violating
        self.degenerate: list[int] = []
        self.queue = deque()
        self._stack_n = -1            # regions in the stacked rows of _known_at
        self._daqp = _daqp()
        m = max(d.m, 1)
        self._A = np.ascontiguousarray(d.A) if d.m else np.zeros((1, d.nz))
        self._H = np.ascontiguousarray(d.H)
        self._bl = np.full(m, -1e30)
        self._sense = np.zeros(m, dtype=np.int32)

    @property
    def rng(self):
        """The generator of the random starting points and facet retries, made when first
        needed: most solves need none, and numpy.random takes ~25 ms to import."""
        if self._rng is None:
            self._rng = np.random.default_rng(self._seed)
        return self._rng

    # -- QP at one point -------------------------------------------------------------
    def qp_at(self, theta):
        """``(status, z, lam)`` of the QP at θ; ``lam`` per row of A (>= 0)."""
        d = self.d
        q = d.f + d.F @ theta
        self.c["qps"] += 1
        if d.m == 0:
            return OPTIMAL, d.Hinv @ -q, np.zeros(0)
        bu = d.b + d.B @ theta
        x, _, flag, info = self._daqp(self._H, q, self._A, bu, self._bl, self._sense,
                                      primal_tol=FEAS_TOL, iter_limit=LP_ITER_LIMIT)
        if flag == 1 or flag == 2:
            x = np.asarray(x)
            if qp_point_feasible(self._A, x, bu, 1e3 * FEAS_TOL):
                return OPTIMAL, x, np.abs(np.asarray(info["lam"]))
        elif flag == -1:
            return INFEASIBLE, None, None
        self.c["qp_fallbacks"] += 1
        res = solve_qp(d.H, q, d.A, bu)
        if res.status != OPTIMAL:
            return res.status, None, None
        lam = np.zeros(d.m) if res.dual is None else np.abs(res.dual)
        return OPTIMAL, res.x, lam

    # -- which region contains a point ----------------------------------------------
    def _candidates(self, theta, z, lam):
        """Active sets to try at θ: DAQP's working set, then LICQ subsets of the primal active set."""
        d = self.d
        if d.m == 0:
            yield ()
            return
        strong = tuple(np.flatnonzero(lam > ACTIVE_TOL * (1.0 + lam.max())).tolist())
        yield strong
        bu = d.b + d.B @ theta
        slack = bu - d.A @ z
        W = set(np.flatnonzero(slack <= ACTIVE_TOL * (1.0 + np.abs(bu)) * (1.0 + np.abs(z).max()))
                .tolist()) | set(strong)
        W = sorted(W, key=lambda i: slack[i])[:16]
        tried = 0
        zscale = 1e-6 * (1.0 + np.abs(z).max())
        for size in range(min(d.nz, len(W)), -1, -1):
            for S in combinations(sorted(W), size):
                if S == strong:
                    continue
                tried += 1
                if tried > _MAX_SUBSETS:
                    return
                if not licq_holds(d, S):
                    continue
                K, k, L, l, P, p = active_set_law(d, S)
                if not law_matches(K, k, L, l, theta, z, zscale):
                    continue
                yield S

    def _known_at(self, theta):
        """Id of the first region found so far whose closure contains θ (within
        ``CONTAIN_TOL``), or -1: a compiled scan of the stacked rows instead of a QP.
        A critical region's law is optimal on its whole closure, so any such region is
        valid at θ."""
        n = len(self.regions)
        if n == 0:
            return -1
        if self._stack_n != n:
            self._restack(n)
        hit = first_containing(self._stack_rows, self._stack_rhs, self._stack_start, n,
                               np.ascontiguousarray(theta, dtype=np.float64), CONTAIN_TOL)
        if hit >= 0:
            self.c["known_region_hits"] += 1
        return int(hit)

    def _restack(self, n):
        """Append the rows of regions ``_stack_n..n-1`` to the stacked arrays (grown by doubling)."""
        new = self.regions[max(self._stack_n, 0):n]
        add = sum(r.rows.shape[0] for r in new)
        if self._stack_n < 0:
            self._stack_rows = np.empty((max(64, 2 * add), self.d.nth))
            self._stack_rhs = np.empty(self._stack_rows.shape[0])
            self._stack_start = np.zeros(max(16, 2 * n) + 1, dtype=np.int64)
            self._stack_n = 0
        used = int(self._stack_start[self._stack_n])
        if used + add > self._stack_rows.shape[0]:
            cap = 2 * (used + add)
            rows = np.empty((cap, self.d.nth))
            rows[:used] = self._stack_rows[:used]
            rhs = np.empty(cap)
            rhs[:used] = self._stack_rhs[:used]
            self._stack_rows, self._stack_rhs = rows, rhs
        if n + 1 > self._stack_start.size:
            start = np.zeros(2 * n + 1, dtype=np.int64)
            start[:self._stack_n + 1] = self._stack_start[:self._stack_n + 1]
            self._stack_start = start
        for i, r in enumerate(new, start=self._stack_n):
            k = r.rows.shape[0]
            self._stack_rows[used:used + k] = r.rows
            self._stack_rhs[used:used + k] = r.rhs
            used += k
            self._stack_start[i + 1] = used
        self._stack_n = n

    def region_at(self, theta):
        """Id of a region containing θ (found or built), ``_INFEASIBLE`` or ``_NOT_FOUND``."""
        known = self._known_at(theta)
        if known >= 0:
            return known
        return self._solved_at(theta)

    def _step(self, p, a, eps):
        """:meth:`region_at` for ``θ = p + eps a`` with the test against Θ in the same compiled
        call as the look-up among the regions found: ``(id, θ)``, id ``_OUTSIDE`` when θ is not
        in Θ."""
        n = len(self.regions)
        if n and self._stack_n != n:
            self._restack(n)
        d = self.d
        if n:
            rows, rhs, start = self._stack_rows, self._stack_rhs, self._stack_start
        else:                                   # nothing found yet: only the test against Θ
            rows, rhs, start = d.theta_A, d.theta_b, np.zeros(1, dtype=np.int64)
        hit, th = probe_step(p, a, eps, d.theta_A, d.theta_b, rows, rhs, start, n, CONTAIN_TOL)
        if hit == -3:
            return _OUTSIDE, th
        if hit >= 0:
            self.c["known_region_hits"] += 1
            return int(hit), th
        return self._solved_at(th), th

    def _solved_at(self, theta):
        """:meth:`region_at` for a θ in no region found so far: the QP there."""
        status, z, lam = self.qp_at(theta)
        if status != OPTIMAL:
            return _INFEASIBLE
        for act in self._candidates(theta, z, lam):
            known = self.by_active.get(act)
            if known is not None:
                for rid in known:
                    if self.regions[rid].contains(theta, CONTAIN_TOL):
                        return rid
                continue
            if act in self.failed:        # build_region is deterministic in act
                self.c["failed_cache_hits"] += 1
                continue
            self.c["regions_explored"] += 1
            R = build_region(self.d, act, self.c)
            if R is None:
                self.failed.add(act)
                continue
            if not R.contains(theta, CONTAIN_TOL):
                self.c["candidate_misses"] += 1
                continue
            rid = self._add(R, theta)
            if rid >= 0:
                return rid
        for rid in self.degenerate:       # θ may lie in a piece cut from a degenerate region
            if self.regions[rid].contains(theta, CONTAIN_TOL):
                return rid
        return _NOT_FOUND

    # -- adding regions, cutting overlaps -------------------------------------------
    def _register(self, R):
        rid = len(self.regions)
        self.regions.append(R)
        self.by_active.setdefault(R.active, []).append(rid)
        if R.degenerate:
            self.degenerate.append(rid)
        self.queue.append(rid)
        return rid

    def _add(self, R, theta):
        if not R.degenerate:
            return self._register(R)
        for rid in self.degenerate:
            if self.regions[rid].contains(theta, CONTAIN_TOL):
                return rid
        over = []
        for rid in self.degenerate:
            E = self.regions[rid]
            _, rad = chebyshev(np.vstack([R.rows, E.rows]), np.concatenate([R.rhs, E.rhs]))
            self.c["lps"] += 1
            if rad > MIN_RADIUS:
                over.append(E)
        if not over:
            return self._register(R)
        self.c["overlaps_cut"] += len(over)
        pieces = [(R.rows, R.rhs, R.kind, R.index)]
        for E in over:
            nxt = []
            for rows, rhs, kind, index in pieces:
                prev_r, prev_b = [], []
                for j in range(E.rows.shape[0]):
                    cr = np.vstack([rows, -E.rows[j:j + 1]] + prev_r)
                    cb = np.concatenate([rhs, [-E.rhs[j]]] + prev_b)
                    ck = np.concatenate([kind, np.full(1 + len(prev_r), KIND_CUT)])
                    ci = np.concatenate([index, np.full(1 + len(prev_r), -1)])
                    nxt.append((cr, cb, ck, ci))
                    prev_r.append(E.rows[j:j + 1])
                    prev_b.append([E.rhs[j]])
            pieces = nxt
        found = _NOT_FOUND
        for rows, rhs, kind, index in pieces:
            red = reduce_rows(rows, rhs, kind, index, self.c, region_box(self.d))
            if red is None:
                continue
            r, b, k, i, co, centre, radius = red
            P = Region(r, b, k, i, co, R.K, R.k, R.active, True, True, centre, radius)
            pid = self._register(P)
            if found < 0 and P.contains(theta, CONTAIN_TOL):
                found = pid
        return found

    # -- start -----------------------------------------------------------------------
    def _start_points(self):
        """Interior point of the feasible set (lifted Chebyshev centre), then random points of Θ."""
        d = self.d
        n = d.nz + d.nth
        M = np.hstack([d.A, -d.B]) if d.m else np.zeros((0, n))
        nm = np.linalg.norm(M, axis=1)
        ok = nm > 0
        rows = [M[ok] / nm[ok, None], np.hstack([np.zeros((d.theta_b.size, d.nz)), d.theta_A])]
        rhs = [d.b[ok] / nm[ok], d.theta_b]
        if np.any(~ok & (d.b < 0)):
            return
        box = np.eye(n)
        rows += [box[:d.nz], -box[:d.nz]]      # keep z bounded (BIG) for the LP
        rhs += [np.full(d.nz, BIG), np.full(d.nz, BIG)]
        # the starting point is the DAQP centre (the kernel's may differ where it is not
        # unique, and the start decides the order in which regions are found)
        centre, rad = chebyshev(np.vstack(rows), np.concatenate(rhs), kernel=False)
        self.c["lps"] += 1
        if centre is None:
            return
        th = centre[d.nz:]
        yield th
        tc, trad = chebyshev(d.theta_A, d.theta_b, kernel=False)
        self.c["lps"] += 1
        scale = max(min(rad, trad), MPQP_STEP) if rad > 0 else trad
        for _ in range(_MAX_START_TRIES):
            u = self.rng.standard_normal(d.nth)
            yield th + scale * self.rng.uniform(0.0, 1.0) * u / np.linalg.norm(u)
            if trad > 0:
                u = self.rng.standard_normal(d.nth)
                yield tc + trad * self.rng.uniform(0.0, 1.0) * u / np.linalg.norm(u)

    # -- exploration -----------------------------------------------------------------
    def run(self):
        for th in self._start_points():
            if np.any(self.d.theta_A @ th > self.d.theta_b):
                continue
            if self.region_at(th) >= 0:
                break
        while self.queue:
            rid = self.queue.popleft()
            R = self.regions[rid]
            skip = self._skipped_facets(R)
            for r in range(R.rows.shape[0]):
                if R.done[r]:
                    continue
                self.c["facets"] += 1
                if not skip[r] and not self._known_neighbour(R, r):
                    self._explore_facet(rid, r)
                R.done[r] = True
        return self.regions

    def _known_neighbour(self, R, r):
        """Facet ``r`` of ``R`` certified shared in full with an already found region,
        without stepping across it: the rule of :meth:`_certified` (a simple facet of
        multiplier ``j`` or constraint ``i``; the neighbour's active set is ``𝒜 \\ {j}``
        or ``𝒜 ∪ {i}``) applied to the one region found so far with that active set,
        whose matching row must be a simple facet on the same hyperplane (its facet there
        is then the same set; it is marked explored too)."""
        across = _simple_neighbour(R, r)
        if across is None:
            return False
        expected, back, j = across
        known = self.by_active.get(expected)
        if known is None or len(known) != 1:
            return False
        N = self.regions[known[0]]
        if N.piece:
            return False
        row = np.flatnonzero((N.kind == back) & (N.index == j))
        if row.size != 1 or N.coincident[row[0]] != 1:
            return False
        q = int(row[0])
        beta = R.rhs[r]
        if not (N.rows[q] @ R.rows[r] <= -1.0 + REL_TOL
                and abs(N.rhs[q] + beta) <= CONTAIN_TOL * (1.0 + abs(beta))):
            return False
        N.done[q] = True
        self.c["certified_facets"] += 1
        self.c["certified_known"] += 1
        return True

    def _skipped_facets(self, R):
        """Which facets of ``R`` need no exploration: those on a facet hyperplane of Θ, and
        those certified on the boundary of the feasible parameter set from the region's own
        data (no QP across them), both by the compiled
        :func:`~pwactl.mpqp.region_geometry.facets_to_skip`.

        A facet row from an inactive constraint ``i`` is ``A_i z(θ) <= b_i + B_i θ`` with
        ``z(θ)`` the law of the active set ``𝒜``.  When ``A_i = Σ_j c_j A_j`` over
        ``j ∈ 𝒜`` with all ``c_j <= 0`` (to ``MPQP_BOUNDARY_TOL``), the rows ``𝒜 ∪ {i}``
        have the Farkas vector ``y = (-c, 1) >= 0`` with ``y' A = 0``; on the region the
        active rows hold with equality, so the facet row is exactly
        ``y'(b + Bθ) >= 0`` and every θ beyond the facet is infeasible for all ``z``:
        the facet steps would find only infeasible QPs."""
        d = self.d
        skip, nb = facets_to_skip(R.rows, R.rhs, R.kind, R.index, R.done, d.theta_A, d.theta_b,
                                  d.A_unit, np.asarray(R.active, dtype=np.int64), REL_TOL,
                                  MPQP_BOUNDARY_TOL, KIND_PRIMAL)
        if nb:
            self.c["feasible_boundary_facets"] += int(nb)
        return skip

    def _explore_facet(self, rid, r):
        R = self.regions[rid]
        a, beta = R.rows[r], R.rhs[r]
        pieces = deque([None])
        handled = 0
        while pieces:
            piece = pieces.popleft()
            handled += 1
            if handled > _MAX_PIECES_PER_FACET:
                self.c["unresolved_facets"] += 1
                self.c["unresolved_cycling"] += 1
                return
            if piece is None:
                p, rad, nlp = facet_point(R, r, MPQP_STEP)
                self.c["lps"] += nlp
            else:
                p, rad = frame_chebyshev(self._frame(R, r, piece))
                self.c["lps"] += 1
            if p is None or not rad > MIN_RADIUS:
                continue
            nid, boundary, gap = self._neighbour(rid, p, a, beta)
            if nid < 0 and not boundary:
                nid, boundary, gap = self._retry(rid, p, rad, a, beta)
            if boundary:
                continue
            if nid < 0:
                self.c["unresolved_facets"] += 1
                continue
            N = self.regions[nid]
            if gap == 0.0 and piece is None and self._certified(R, r, N):
                self.c["certified_facets"] += 1
                continue
            rest = self._uncovered(R, r, piece, N, gap, p)
            if not rest and gap == 0.0 and piece is None:
                self._mirror(R, r, N, p)
            pieces.extend(rest)

    def _mirror(self, R, r, N, p):
        """``N`` covers all of facet ``r`` of ``R``; when also ``N``'s facet on the same
        hyperplane lies in ``R``'s closure (no row of ``R`` cuts it: the compiled LPs of
        :func:`~pwactl.mpqp.certified_lps.facet_cuts`, certified), the two facets are the
        same and ``N``'s needs no exploration: stepping across it would land in ``R``
        and find nothing uncovered."""
        if R.piece or N.piece:
            return
        a, beta = R.rows[r], R.rhs[r]
        opp = np.flatnonzero((N.rows @ a <= -1.0 + REL_TOL)
                             & (np.abs(N.rhs + beta) <= CONTAIN_TOL * (1.0 + abs(beta))) & ~N.done)
        if opp.size != 1:
            return
        verdict = facet_cuts(N.rows, N.rhs, int(opp[0]), N.rows.shape[0], R.rows, R.rhs, 0.0, p,
                             CONTAIN_TOL, REL_TOL, TOLS)
        nlp = int(np.count_nonzero(verdict != 2))
        self.c["lps"] += nlp
        self.c["kernel_lps"] += nlp
        if np.all((verdict == 0) | (verdict == 2)):
            N.done[opp[0]] = True
            self.c["mirrored_facets"] += 1

    def _neighbour(self, rid, p, a, beta):
        """Region across the facet at ``p``: ``(id, on_boundary, gap)``.

        ``gap > 0`` when the region found lies beyond a sliver thinner than
        ``2 MIN_RADIUS`` (a lower-dimensional region, dropped): its facet is then
        ``gap`` beyond ``p``.
        """
        infeasible = 0
        fallback = None
        for eps in _STEPS:
            self.c["facet_steps"] += 1
            nid, th = self._step(p, a, eps)
            if nid == _OUTSIDE or nid == _INFEASIBLE:
                infeasible += 1
                continue
            if nid < 0 or nid == rid:
                continue
            N = self.regions[nid]
            gap, opp, opp_gap = touch(N.rows, N.rhs, p, a, float(beta), CONTAIN_TOL, REL_TOL)
            if gap <= CONTAIN_TOL:
                if opp:
                    return nid, False, 0.0
                continue                      # N touches the facet only in a lower-dim face
            if gap < eps:                     # something thinner than the step lies between
                mid = self.region_at(p + 0.5 * gap * a)
                self.c["facet_steps"] += 1
                if mid >= 0 and mid != rid:
                    M = self.regions[mid]
                    g2, opp2, _ = touch(M.rows, M.rhs, p, a, float(beta), CONTAIN_TOL, REL_TOL)
                    if g2 <= CONTAIN_TOL and opp2:
                        return mid, False, 0.0
                if gap <= 2.0 * MIN_RADIUS and fallback is None and opp_gap:
                    fallback = (nid, gap)
        if fallback is not None:
            self.c["sliver_facets"] += 1
            return fallback[0], False, fallback[1]
        return _NOT_FOUND, infeasible == len(_STEPS), 0.0

    def _retry(self, rid, p, rad, a, beta):
        """The neighbour search from other points of the facet near ``p``.

        ``p`` may sit where several thin regions meet (a corner of a sliver
        dropped as lower-dimensional), so that no region found by stepping
        across shares the facet there; points ``p + s v`` (``v`` in the facet's
        hyperplane, ``s < rad`` so they stay in the facet) usually see the
        neighbour.  The part it covers is cut away by the caller and the rest
        explored again, so nothing is skipped.
        """
        out = (_NOT_FOUND, False, 0.0)
        reach = min(rad, 1e3 * MPQP_STEP) if np.isfinite(rad) else 1e3 * MPQP_STEP
        for _ in range(_FACET_RETRIES):
            v = self.rng.standard_normal(self.d.nth)
            v -= (v @ a) * a
            nv = math.sqrt(v @ v)        # what np.linalg.norm computes for a vector, less overhead
            if not nv > 0:
                continue
            q = p + reach * self.rng.uniform(0.1, 0.9) * v / nv
            self.c["facet_retries"] += 1
            out = self._neighbour(rid, q, a, beta)
            if out[0] >= 0 or out[1]:
                return out
        return out

    def _certified(self, R, r, N):
        """Facet ``r`` of ``R`` provably equals a facet of ``N`` (see module doc of mpqp)."""
        across = None if N.piece else _simple_neighbour(R, r)
        if across is None:
            return False
        expected, back, j = across
        if N.active != expected:
            return False
        row = np.flatnonzero((N.kind == back) & (N.index == j))
        if row.size == 1 and N.coincident[row[0]] == 1:
            N.done[row[0]] = True
        return True

    def _frame(self, R, r, piece):
        keep = np.ones(R.rows.shape[0], dtype=bool)
        keep[r] = False
        rows, rhs = R.rows[keep], R.rhs[keep]
        if piece is not None:
            rows, rhs = np.vstack([rows, piece[0]]), np.concatenate([rhs, piece[1]])
        return FacetFrame(rows, rhs, R.rows[r], R.rhs[r])

    def _uncovered(self, R, r, piece, N, gap, p):
        """Parts of the facet (piece) not covered by ``N``'s closure (grown by ``gap``),
        as extra-row sets ``(rows, rhs)``; ``p`` is a point of the facet (piece).

        Row ``j`` of ``N`` cuts the facet when its maximum over the facet exceeds
        ``N.rhs[j] + gap |n_j a| + CONTAIN_TOL``: decided by the compiled LPs of
        :func:`~pwactl.mpqp.certified_lps.facet_cuts` where certified away from the threshold, else by the
        status-checked LP of :meth:`FacetFrame.max_of`."""
        if piece is None:
            rows, rhs = R.rows, R.rhs
        else:
            rows, rhs = np.vstack([R.rows, piece[0]]), np.concatenate([R.rhs, piece[1]])
        verdict = facet_cuts(rows, rhs, r, R.rows.shape[0], N.rows, N.rhs, gap, p, CONTAIN_TOL,
                             REL_TOL, TOLS)
        nlp = int(np.count_nonzero(verdict != 2))
        self.c["lps"] += nlp
        self.c["kernel_lps"] += nlp
        violated = []
        fr = None
        for j in np.flatnonzero((verdict == 1) | (verdict == -1)).tolist():
            if verdict[j] < 0:
                self.c["kernel_fallbacks"] += 1
                if fr is None:
                    fr = self._frame(R, r, piece)
                thr = N.rhs[j] + gap * abs(N.rows[j] @ R.rows[r]) + CONTAIN_TOL
                top = fr.max_of(N.rows[j], self.c)
                if top is not None and top > thr:
                    violated.append(j)
            else:
                violated.append(j)
        out = []
        extra_r = np.zeros((0, self.d.nth)) if piece is None else piece[0]
        extra_b = np.zeros(0) if piece is None else piece[1]
        for t, j in enumerate(violated):
            prev = violated[:t]
            rows = np.vstack([extra_r, -N.rows[j:j + 1], N.rows[prev]])
            rhs = np.concatenate([extra_b, [-N.rhs[j]], N.rhs[prev]])
            out.append((rows, rhs))
        return out
