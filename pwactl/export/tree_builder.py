"""Construction of the point-location :class:`~pwactl.export.search_tree.SearchTree`.

Algorithm (after Tøndel, Johansen & Bemporad 2003, "Evaluation of piecewise
affine control via binary search tree", Automatica 39(5)), adapted to
overlapping, layer-ordered regions and to the point tolerance:

1. Pool the region rows into unique hyperplanes (:mod:`.hyperplanes`); every
   region is used *expanded*, ``R_i^tol = {A_i x <= b_i + tol}``, which is
   exactly the set the point test accepts.
2. Root cell: the bounding box of all ``R_i^tol`` (LPs).
3. At a node with cell ``C`` and index set ``I`` (ascending) of the regions
   that reach into ``C``: candidate splits are the facet hyperplanes of the
   regions in ``I`` (a random sample of at most ``max_candidates``), scored
   by how they split ``I`` (``max(|I-|, |I+|)``, then the sum) on cheap inner
   approximations of ``R_i^tol ∩ C`` (vertices, LP optima, segment crossings).
   The best is then classified exactly: region ``i`` goes to a side when
   ``R_i^tol ∩ C`` reaches more than ``2 MIN_RADIUS`` into it — proved by a
   known point, disproved by the vertices of ``R_i^tol`` or decided by one LP.
   A region reaching less is a sliver along the plane (typically the
   neighbour across a shared facet, expanded by ``tol``); keeping such
   slivers would put every neighbour of a cell into its leaf.  Regions that
   are lower-dimensional from the start (Chebyshev radius ``<= MIN_RADIUS``)
   are kept wherever they meet a side at all.
4. A node becomes a leaf when at most ``leaf_size`` full-dimensional
   candidates are left, when no candidate splits them, or when the first one
   covers ``C``.
   In a leaf, rows of a candidate that hold on ``C ∩ (its other rows)`` are
   dropped; a candidate with no row left covers ``C`` and ends the list.

Guarantee: for a state ``x`` farther than ``2 MIN_RADIUS`` from every
splitting hyperplane on its path, every region whose expanded set contains
``x`` is in the leaf's list, in region (= layer) order, and the dropped rows
hold at ``x``: the tree returns exactly the sequential first-hit answer
(lowest layer wins; -1 outside).  Closer to a splitting hyperplane the answer
is still a region containing ``x`` (the leaf test is the full test), but may
not be the first one, or -1 when ``x``'s regions reach less than
``2 MIN_RADIUS`` across that hyperplane.  LP optima are trusted to
``FEAS_TOL`` in the inclusive direction.
"""

from __future__ import annotations

import time

import numpy as np

from pwactl.geometry.errors import GeometryError
from pwactl.geometry.lp import INFEASIBLE, OPTIMAL, UNBOUNDED, lp_counts, solve_lp_ineq
from pwactl.geometry.tolerances import CONTAIN_TOL, FEAS_TOL, MIN_RADIUS

from .hyperplanes import pool_hyperplanes
from .search_tree import SearchTree

__all__ = ["build_search_tree"]

_MAX_POINTS = 40       # scoring points kept per region and node (heuristic only)
_CROSS_PAIRS = 6       # points per side paired into segment crossings


def _lp(c, A, b):
    return solve_lp_ineq(np.ascontiguousarray(c, dtype=np.float64), np.ascontiguousarray(A),
                         np.ascontiguousarray(b, dtype=np.float64))


def _vertices(A, b, n):
    """Vertices of ``{A x <= b}`` (heuristic scoring points; empty on failure) and the
    Chebyshev radius."""
    from scipy.spatial import HalfspaceIntersection

    from pwactl.geometry.operations import chebyshev_ball
    from pwactl.geometry.polytope import Polytope

    try:
        centre, radius = chebyshev_ball(Polytope(A, b, normalise=False))
    except GeometryError:
        return np.zeros((0, n)), -np.inf
    if not np.isfinite(radius) or radius <= MIN_RADIUS:
        return np.zeros((0, n)), radius
    try:
        hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), centre)
    except Exception:  # qhull trouble on a degenerate region: scoring falls back to LP points
        return np.zeros((0, n)), radius
    V = hs.intersections
    return V[np.all(np.isfinite(V), axis=1)], radius


class _Builder:
    def __init__(self, stack, tol, max_candidates, max_depth, cover_check_size, seed,
                 leaf_size, exact_tries=3):
        self.exact_tries = exact_tries
        self.leaf_size = leaf_size
        self.pool = pool_hyperplanes(stack)
        self.n = stack.dim
        self.tol = tol
        self.max_candidates = max_candidates
        self.max_depth = max_depth
        self.cover_check_size = cover_check_size
        self.rng = np.random.default_rng(seed)
        R = len(stack)
        self.rows = [self.pool.region_rows(r) for r in range(R)]
        self.refs = [self.pool.refs[self.pool.offsets[r]:self.pool.offsets[r + 1]] for r in range(R)]
        self.hull = [np.zeros((0, self.n))] * R  # vertices of R_i^tol (qhull; may be empty)
        self.node_plane, self.node_child = [], []
        self.leaves = []  # list of [(region, residual refs)]

    # -- setup ----------------------------------------------------------------------
    def root(self):
        n, tol = self.n, self.tol
        lo, hi = np.full(n, np.inf), np.full(n, -np.inf)
        alive, points, sticky = [], [], []
        eye = np.eye(n)
        for r, (A, b) in enumerate(self.rows):
            if A.shape[0] == 0:
                raise GeometryError(f"region {r} has no rows (unbounded); point location needs "
                                    "bounded regions")
            pts, dead = [], False
            for j in range(n):
                for sgn in (1.0, -1.0):
                    res = _lp(-sgn * eye[j], A, b + tol)
                    if res.status == INFEASIBLE:
                        dead = True
                        break
                    if res.status == UNBOUNDED:
                        raise GeometryError(f"region {r} is unbounded in x[{j}]; point location "
                                            "needs bounded regions")
                    pts.append(res.x)
                    if sgn > 0:
                        hi[j] = max(hi[j], res.x[j])
                    else:
                        lo[j] = min(lo[j], res.x[j])
                if dead:
                    break
            if dead:
                continue  # even the expanded region is empty: it never contains a state
            alive.append(r)
            V, radius = _vertices(A, b + tol, n)
            self.hull[r] = V
            points.append(np.vstack([V] + [np.array(pts)]))
            sticky.append(radius <= MIN_RADIUS)
        if not alive:
            lo, hi = np.zeros(n), np.zeros(n)
        self.box = (lo, hi)
        cellA = np.vstack([eye, -eye])
        cellb = np.concatenate([hi, -lo])
        return cellA, cellb, alive, points, sticky

    # -- geometry on a cell ---------------------------------------------------------
    def _region_cell(self, i, cellA, cellb):
        A, b = self.rows[i]
        return np.vstack([A, cellA]), np.concatenate([b + self.tol, cellb])

    def _covers(self, i, cellA, cellb, witnesses):
        """Cell ⊆ {A_i x <= b_i + tol}?  Witness points first, then one LP per row."""
        A, b = self.rows[i]
        margin = self.tol
        if witnesses.shape[0] and np.any(np.max(witnesses @ A.T - b, axis=1) > margin + FEAS_TOL):
            return False
        for k in range(A.shape[0]):
            res = _lp(-A[k], cellA, cellb)
            if res.status != OPTIMAL or -res.fun > b[k] + margin + FEAS_TOL:
                return False
        return True

    def _residual_rows(self, i, cellA, cellb, path, witnesses):
        """Mask (bool per row) of the rows of region ``i`` still to test on the cell."""
        A, b = self.rows[i]
        refs = self.refs[i]
        implied = {2 * h + side for h, side in path}
        keep = np.ones(A.shape[0], dtype=bool)
        margin = self.tol
        for k in range(A.shape[0]):
            if int(refs[k]) in implied:
                keep[k] = False
                continue
            others = keep.copy()
            others[k] = False
            Ao, bo = A[others], b[others] + self.tol
            if witnesses.shape[0]:
                w = witnesses[witnesses @ A[k] - b[k] > margin + FEAS_TOL]
                if w.shape[0] and (Ao.shape[0] == 0 or np.any(np.all(w @ Ao.T <= bo, axis=1))):
                    continue  # a state of the cell violates row k only: it must stay
            res = _lp(-A[k], np.vstack([Ao, cellA]), np.concatenate([bo, cellb]))
            if res.status == INFEASIBLE or (res.status == OPTIMAL
                                            and -res.fun <= b[k] + margin + FEAS_TOL):
                keep[k] = False
        return keep

    # -- splitting ------------------------------------------------------------------
    def _score(self, points, cands):
        counts = np.array([p.shape[0] for p in points])
        P = np.vstack(points)
        offs = np.concatenate([[0], np.cumsum(counts)[:-1]])
        a, b = self.pool.a[cands], self.pool.b[cands]
        eps = 2.0 * MIN_RADIUS  # same depth as the sliver rule of _classify
        out = np.empty((cands.size, 2))
        for s in range(0, cands.size, 64):
            V = P @ a[s:s + 64].T - b[s:s + 64]
            left = np.logical_or.reduceat(V < -eps, offs, axis=0)
            right = np.logical_or.reduceat(V > eps, offs, axis=0)
            both = ~(left | right)
            nl = (left | both).sum(axis=0)
            nr = (right | both).sum(axis=0)
            useless = np.minimum(nl, nr) == 0  # the plane misses the regions' points
            out[s:s + 64, 0] = np.where(useless, len(points), np.maximum(nl, nr))
            out[s:s + 64, 1] = np.where(useless, 2 * len(points), nl + nr)
        return out

    def _classify(self, h, I, points, sticky, cellA, cellb):
        """Split ``I`` by plane ``h``; returns per side (regions, points, sticky flags).

        A region goes to a side when its expanded set reaches more than
        ``2 MIN_RADIUS`` into it (proved by a known point or by one LP).  A
        region reaching less is a sliver along the plane (e.g. a neighbour
        across a shared facet, expanded by ``tol``) and is left out of that
        side; *sticky* regions (lower-dimensional from the start) go wherever
        they meet the side at all.
        """
        a, b = self.pool.a[h], self.pool.b[h]
        thick = 2.0 * MIN_RADIUS
        out = ([], [], []), ([], [], [])
        for i, P, st in zip(I, points, sticky):
            s = P @ a - b
            need_depth = -FEAS_TOL if st else thick
            depth = [float(-s.min(initial=np.inf)), float(s.max(initial=-np.inf))]
            extra = [None, None]
            decided = [d > need_depth for d in depth]
            V = self.hull[i]
            if V.shape[0]:
                # the whole expanded region (its vertices) stays within need_depth of the plane
                # on a side: excluded from that side without an LP
                sv = V @ a - b
                slack = FEAS_TOL * (1.0 + np.abs(V).max())
                for side, reach in ((0, -sv.min()), (1, sv.max())):
                    if not decided[side] and reach <= need_depth - slack:
                        decided[side] = True
            if not (decided[0] and decided[1]):
                A, bb = self._region_cell(i, cellA, cellb)
                for side, sgn in ((0, 1.0), (1, -1.0)):
                    if decided[side]:
                        continue
                    res = _lp(sgn * a, A, bb)
                    if res.status == OPTIMAL:
                        depth[side] = b - res.fun if sgn > 0 else -res.fun - b
                        extra[side] = res.x
                    else:
                        depth[side] = -np.inf
            inside = [depth[0] > need_depth, depth[1] > need_depth]
            sides = (P[s <= 0], P[s >= 0])
            sides = [np.vstack([Ps, x]) if x is not None else Ps for Ps, x in zip(sides, extra)]
            if inside[0] and inside[1] and sides[0].shape[0] and sides[1].shape[0]:
                cross = self._crossings(sides[0], sides[1], a, b)
                sides = [np.vstack([Ps, cross]) for Ps in sides]
            for side in (0, 1):
                if inside[side]:
                    out[side][0].append(i)
                    out[side][1].append(self._cap(sides[side]))
                    out[side][2].append(st)
        return out

    def _crossings(self, Pl, Pr, a, b):
        p = Pl[:_CROSS_PAIRS]
        q = Pr[:_CROSS_PAIRS]
        sp = p @ a - b
        sq = q @ a - b
        d = sq[None, :] - sp[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(d > 0, -sp[:, None] / d, 0.0)
        X = p[:, None, :] + t[..., None] * (q[None, :, :] - p[:, None, :])
        return X.reshape(-1, self.n)

    def _cap(self, P):
        if P.shape[0] <= _MAX_POINTS:
            return P
        return P[self.rng.choice(P.shape[0], _MAX_POINTS, replace=False)]

    # -- the recursion (explicit stack) ------------------------------------------------
    def build(self):
        cellA, cellb, I, points, sticky = self.root()
        stack = [(cellA, cellb, I, points, sticky, [], 0, None, 0)]
        root_code = None
        while stack:
            cellA, cellb, I, points, sticky, path, depth, parent, side = stack.pop()
            code, kids = self._node(cellA, cellb, I, points, sticky, path, depth)
            if parent is None:
                root_code = code
            else:
                self.node_child[parent][side] = code
            stack.extend(kids)
        return root_code

    def _make_leaf(self, I, cellA, cellb, path, points):
        W = np.vstack(points) if points else np.zeros((0, self.n))
        entries = []
        for i in I:
            res = self._residual_rows(i, cellA, cellb, path, W)
            entries.append((i, res))
            if not res.any():
                break
        self.leaves.append(entries)
        return -len(self.leaves)

    def _node(self, cellA, cellb, I, points, sticky, path, depth):
        if not I:
            return self._make_leaf([], cellA, cellb, path, points), []
        thick = [k for k, st in enumerate(sticky) if not st]
        if len(thick) <= self.leaf_size or depth >= self.max_depth:
            return self._make_leaf(I, cellA, cellb, path, points), []
        if len(thick) <= self.cover_check_size:
            first = thick[0]
            W = np.vstack([p for k, p in enumerate(points) if k != first])
            if self._covers(I[first], cellA, cellb, W):
                keep = slice(0, first + 1)
                return self._make_leaf(I[keep], cellA, cellb, path, points[keep]), []
        Ik = [I[k] for k in thick]
        used = {h for h, _ in path}
        cands = np.unique(np.concatenate([self.refs[i] // 2 for i in Ik]))
        cands = cands[~np.isin(cands, list(used))] if used else cands
        if cands.size > self.max_candidates:
            cands = self.rng.choice(cands, self.max_candidates, replace=False)
        if cands.size == 0:
            return self._make_leaf(I, cellA, cellb, path, points), []
        sc = self._score([points[k] for k in thick], cands)
        order = np.lexsort((sc[:, 1], sc[:, 0]))
        split = None
        for j in order[:self.exact_tries]:
            if sc[j, 1] >= 2 * len(Ik):
                break
            L, R = self._classify(int(cands[j]), I, points, sticky, cellA, cellb)
            tl, tr = L[2].count(False), R[2].count(False)
            if tl and tr and tl + tr < 2 * len(Ik):
                split = int(cands[j])
                break
        if split is None:
            return self._make_leaf(I, cellA, cellb, path, points), []
        k = len(self.node_plane)
        self.node_plane.append(split)
        self.node_child.append([0, 0])
        a, b = self.pool.a[split], self.pool.b[split]
        lA, lb = np.vstack([cellA, a]), np.append(cellb, b)
        rA, rb = np.vstack([cellA, -a]), np.append(cellb, -b)
        kids = [(rA, rb, R[0], R[1], R[2], path + [(split, 1)], depth + 1, k, 1),
                (lA, lb, L[0], L[1], L[2], path + [(split, 0)], depth + 1, k, 0)]
        return k, kids


def build_search_tree(regions, tol=CONTAIN_TOL, max_candidates=48, max_depth=64,
                      cover_check_size=10, seed=0, leaf_size=6) -> SearchTree:
    """Build the point-location tree for the regions of a law.

    Parameters
    ----------
    regions : PolytopeStack or PiecewiseAffineLaw
        Regions in first-hit order (a law's regions are ordered by layer).
    tol : float
        Point tolerance: ``x`` is in region ``r`` when ``A_r x <= b_r + tol``
        (default ``CONTAIN_TOL``, the tolerance of ``Polytope.contains_points``).
    max_candidates : int
        Splitting hyperplanes scored per node (random sample of the facets).
    max_depth : int
        Safety bound on the depth.
    cover_check_size : int
        Test whether the first region covers the cell when at most this many
        full-dimensional regions remain.
    leaf_size : int
        Stop splitting when at most this many full-dimensional regions reach
        into a cell (1 is Tøndel's rule; overlapping layers make 1 expensive:
        the tree would have to carve every lower-layer region out of the
        higher-layer ones it overlaps).
    seed : int
        Seed of the candidate sampling (the tree is deterministic).

    Returns
    -------
    SearchTree
        ``build_info`` has ``seconds`` and ``lps`` (LPs solved).
    """
    stack = getattr(regions, "regions", regions)
    t0 = time.perf_counter()
    lp0 = sum(lp_counts().values())
    b = _Builder(stack, tol, max_candidates, max_depth, cover_check_size, seed, leaf_size)
    root = b.build()
    entry_region, entry_mask, leaf_offsets = [], [], [0]
    for entries in b.leaves:
        for i, keep in entries:
            entry_region.append(i)
            bits = keep.copy()
            bits[64:] = False
            entry_mask.append(sum(1 << int(k) for k in np.flatnonzero(bits)))
        leaf_offsets.append(len(entry_region))
    i64 = np.int64
    info = {"seconds": time.perf_counter() - t0, "lps": sum(lp_counts().values()) - lp0,
            "max_candidates": max_candidates, "seed": seed, "leaf_size": leaf_size}
    return SearchTree(pool=b.pool, tol=float(tol), box_lo=b.box[0], box_hi=b.box[1],
                      node_plane=np.array(b.node_plane, dtype=i64),
                      node_child=np.array(b.node_child, dtype=i64).reshape(-1, 2),
                      root=int(root), leaf_offsets=np.array(leaf_offsets, dtype=i64),
                      entry_region=np.array(entry_region, dtype=i64),
                      entry_mask=np.array(entry_mask, dtype=np.uint64), build_info=info)
