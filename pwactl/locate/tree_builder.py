"""Construction of the region trees of a :class:`~pwactl.locate.search_tree.SearchTree`.

Algorithm (after Tøndel, Johansen & Bemporad 2003, "Evaluation of piecewise
affine control via binary search tree", Automatica 39(5)), adapted to
overlapping, layer-ordered regions and built from vertices instead of LPs
(:mod:`pwactl.locate.group_tree` builds the level above with the same machinery):

1. Pool the region rows into unique hyperplanes (:mod:`.hyperplanes`).  Every
   region is used *expanded*, ``R_i^tol = {A_i x <= b_i + tol}`` — exactly the
   set the point test accepts — and each is replaced, for the construction,
   by the vertex set ``V_i`` of a slightly larger polytope (``R_i^tol`` padded
   by ``TREE_PAD`` in scaled coordinates, so that qhull meets no thin set;
   :mod:`pwactl.locate.tree_vertices`).  An expanded region that is empty is
   never returned by the point test and is left out.
2. Root box: the bounding box of all ``V_i``.  A state outside is outside.
3. At a node with candidate list ``I`` (ascending, i.e. in layer order), a
   sample of at most ``max_candidates`` facet hyperplanes ``a x = beta`` of the
   regions in ``I`` that cut the node's cell is scored at once: region ``i``
   goes left when ``min a V_i - beta < -band`` and right when
   ``max a V_i - beta > band`` (``band``: the plane's ``node_band`` plus
   ``TREE_SIDE_SLACK``); a region inside the band goes to both sides.  The
   split with the smallest ``max`` of the rows left on either side is taken when
   it is balanced enough; otherwise a shortlist (with the open rows of the first
   candidate) is scored by the trimmed cost of both children.
4. The node's cell ``C`` (root box and the half-spaces of its path) is kept as
   a vertex set, clipped from the parent's (:func:`.tree_vertices.clip_cell`).
   With at most ``trim_size`` candidates (or when no split helps), a candidate
   with a row violated beyond ``tol`` at every vertex of ``C`` is dropped (its
   expanded set misses ``C``), rows that hold on all of ``C`` are masked off,
   and a candidate with no row left covers ``C``: the list ends with it (every
   later region is shadowed — first hit wins).
5. A node becomes a leaf when its leaf would test at most ``leaf_rows`` rows,
   when no split lowers the worst child's rows to ``split_gain`` times the node's
   (1.0 for region laws: any decrease), or at ``max_depth``.

Guarantee: for every state ``x`` in the root box that stays outside the band
of every plane on its path, every region whose expanded set contains ``x`` is
in the list of the leaf that ``x`` descends to, in region order, and the
masked-off rows hold at ``x``: the vertices bound a superset of each expanded
region, so a region is left off a side only when no point of it lies beyond
the band there (``TREE_SIDE_SLACK`` absorbs the round-off of the vertices and
of ``a x - beta``).  A state inside a band is handed to the sequential search.
So the tree returns exactly what a sequential first-hit search returns —
lowest layer wins, -1 outside — up to the round-off of the region test
itself.  No LP is solved in the splitting; one Chebyshev LP per region gives
qhull its interior point.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.tolerances import TREE_BAND, TREE_PAD, TREE_SIDE_SLACK

from .hyperplanes import pool_hyperplanes
from .tree_vertices import box_cell, clip_cell, region_vertex_sets, vertex_scaling

__all__ = []  # the public entry point is pwactl.locate.build.build_search_tree


#: Sample states weighing the cells (see ``_Builder._sample_states``).
SAMPLE_BOX = 20000
SAMPLE_PER_REGION = 8


class _Builder:
    def __init__(self, stack, tol, max_candidates, max_depth, leaf_rows, trim_size, seed, boxes,
                 split_gain=1.0, max_must=None):
        self.pool = pool_hyperplanes(stack)
        self.tol = float(tol)
        self.n = stack.rows.shape[1] if stack.rows.ndim == 2 else 0
        self.max_candidates = int(max_candidates)
        self.max_depth = int(max_depth)
        self.leaf_rows = int(leaf_rows)
        self.trim_size = int(trim_size)
        self.split_gain = float(split_gain)
        self.rng = np.random.default_rng(seed)
        R = self.pool.offsets.size - 1
        self.rows = [self.pool.region_rows(r) for r in range(R)]
        self.centre, self.scale = vertex_scaling(self.rows, self.tol, self.n, boxes)
        self.V = region_vertex_sets(self.rows, self.tol, self.centre, self.scale)
        self.alive = np.array([v is not None for v in self.V], dtype=bool)
        if self.alive.any():
            allv = np.vstack([v for v in self.V if v is not None])
            self.box = (allv.min(axis=0) - TREE_SIDE_SLACK, allv.max(axis=0) + TREE_SIDE_SLACK)
        else:
            self.box = (np.full(self.n, np.inf), np.full(self.n, -np.inf))
        # a plane's band (state units of a x - beta): TREE_BAND times what a neighbour
        # across it reaches in (the point tolerance plus the vertex padding)
        self.band = TREE_BAND * (self.tol + TREE_PAD * np.linalg.norm(self.pool.a * self.scale,
                                                                      axis=1))
        self.nrows = np.diff(self.pool.offsets)
        self.weight = self.nrows       # cost of testing an object (here: a region's rows)
        self.planes = [np.unique(self.pool.refs[self.pool.offsets[r]:self.pool.offsets[r + 1]] // 2)
                       for r in range(R)]
        # vertices of all regions stacked (an empty set stands in for a dropped region:
        # it never becomes a candidate), and the cache of region extents per plane
        Vl = [v if v is not None else np.full((1, self.n), np.nan) for v in self.V]
        self.Vall = np.vstack(Vl) if Vl else np.zeros((0, self.n))
        self.Vstarts = np.concatenate([[0], np.cumsum([v.shape[0] for v in Vl])[:-1]]).astype(
            np.int64) if Vl else np.zeros(0, np.int64)
        H = self.pool.count
        self._mn = np.empty((R, H))
        self._mx = np.empty((R, H))
        self._have = np.zeros(H, dtype=bool)
        refs = self.pool.refs
        sgn = np.where(refs % 2 == 1, -1.0, 1.0)
        self.GA = sgn[:, None] * self.pool.a[refs // 2] if refs.size else np.zeros((0, self.n))
        self.Gb = sgn * self.pool.b[refs // 2] if refs.size else np.zeros(0)
        self.S = self._sample_states(seed)
        self.weigh_by_samples = False  # region trees: a split must lower the worst child cost
        self.min_gain = 0.95          # (group tree: or cut the sampled expected cost by 5 %)
        self.good_split = 0.75        # a count split this balanced is taken without cover scoring
        self.cover_candidates = 6     # planes scored by the trimmed cost otherwise
        # at most this many forced planes per node (None: all the first candidate's open rows)
        self.max_must = None if max_must is None else int(max_must)
        self.node_plane, self.node_child, self.leaves = [], [], []
        self._leaf_ids = {}
        self.leaf_refs = 0
        self.trims = 0

    def _sample_states(self, seed):
        """States that weigh the cells: uniform in the root box, and inside every region
        (random convex combinations of its vertices), so both the look-ups of a batch
        over the state box and those of a running controller count."""
        rng = np.random.default_rng([seed, 1])
        lo, hi = self.box
        parts = [rng.uniform(lo, hi, (SAMPLE_BOX, self.n))] if np.all(lo <= hi) else []
        self.S_inner = SAMPLE_BOX if parts else 0      # where the states inside regions start
        for V in self.V:
            if V is not None:
                w = rng.dirichlet(np.ones(V.shape[0]), SAMPLE_PER_REGION)
                parts.append(w @ V)
        return np.vstack(parts) if parts else np.zeros((0, self.n))

    # -- geometry of one node ------------------------------------------------------
    def _child_cell(self, cell, h, side):
        """Vertices and incidence (scaled) of ``cell`` cut by side ``side`` of plane ``h``."""
        W, inc = cell
        if W.shape[0] == 0:
            return cell
        a = self.pool.a[h] * self.scale
        beta = self.pool.b[h] - self.pool.a[h] @ self.centre
        nrm = np.linalg.norm(a)
        s = 1.0 if side == 0 else -1.0
        return clip_cell(W, inc, s * a / nrm, s * beta / nrm)

    def _row_checks(self, regs, cell):
        """The rows of regions ``regs`` on the cell's vertices: ``(open, misses, open_rows,
        starts)`` — per row whether it may fail somewhere in the cell, per region whether
        one row fails on all of it and how many rows stay open, and each region's first
        row in the stacked arrays."""
        W = self.centre + self.scale * cell[0]    # physical units
        lens = self.nrows[regs]
        starts = np.cumsum(lens) - lens
        idx = np.repeat(self.pool.offsets[regs] - starts, lens) + np.arange(int(lens.sum()))
        M = W @ self.GA[idx].T - self.Gb[idx] - self.tol   # (vertices, rows): <= 0 holds
        test = M.max(axis=0) > -TREE_SIDE_SLACK
        misses = np.maximum.reduceat(M.min(axis=0), starts) > TREE_SIDE_SLACK
        return test, misses, np.add.reduceat(test, starts), starts

    def _trim(self, cand, cell):
        """Drop candidates that miss the cell, mask rows implied by it, cut after a cover.

        Returns ``(candidates, masks, cost)``: one boolean row mask per candidate, and
        the rows the leaf would test (the sum of the masks)."""
        if cell[0].shape[0] == 0 or cand.size == 0:
            return cand[:0], [], 0                # no state reaches this cell
        self.trims += 1
        test, misses, open_rows, starts = self._row_checks(cand, cell)
        keep = ~misses
        covers = keep & (open_rows == 0)
        if covers.any():                          # later regions are shadowed
            keep[int(np.argmax(covers)) + 1:] = False
        masks = [test[starts[k]:starts[k] + self.nrows[cand[k]]] for k in np.flatnonzero(keep)]
        return cand[keep], masks, int(open_rows[keep].sum())

    def _extent(self, planes):
        """``min / max (a V_i - beta)`` of every region for these planes: (R, k) each.

        Computed once per plane over all regions' vertices and cached (planes recur at
        many nodes)."""
        new = planes[~self._have[planes]]
        if new.size:
            P = self.Vall @ self.pool.a[new].T - self.pool.b[new]          # (vertices, new)
            self._mn[:, new] = np.minimum.reduceat(P, self.Vstarts, axis=0)
            self._mx[:, new] = np.maximum.reduceat(P, self.Vstarts, axis=0)
            self._have[new] = True
        return self._mn[:, planes], self._mx[:, planes]

    def _score_planes(self, cand, cell, must):
        """Sampled facet planes of ``cand`` that cut the cell, with each candidate's side;
        the planes ``must`` are always among them (when they cut the cell)."""
        planes = np.unique(np.concatenate([self.planes[i] for i in cand]))
        if cell[0].shape[0]:
            W = self.centre + self.scale * cell[0]
            S = W @ self.pool.a[planes].T - self.pool.b[planes]
            band = self.band[planes]
            planes = planes[(S.min(axis=0) < -band) & (S.max(axis=0) > band)]
        if planes.size == 0:
            return planes, None, None
        if planes.size > self.max_candidates:
            keep = np.intersect1d(planes, must)
            if self.max_must is not None and keep.size > self.max_must:  # a seeded sample
                keep = np.sort(self.rng.choice(keep, self.max_must, replace=False))
            rest = np.setdiff1d(planes, keep)
            take = max(self.max_candidates - keep.size, 0)
            planes = np.union1d(keep, self.rng.choice(rest, min(take, rest.size), replace=False))
        mn, mx = self._extent(planes)
        mn, mx = mn[cand], mx[cand]                                       # (cand, planes)
        band = self.band[planes] + TREE_SIDE_SLACK
        left = mn < -band
        right = mx > band
        within = ~(left | right)            # lies inside the band: listed on both sides
        return planes, left | within, right | within

    def _must_planes(self, cand, masks):
        """The first candidate's open rows: cutting on them frees a cell it covers."""
        r0 = cand[0]
        refs = self.pool.refs[self.pool.offsets[r0]:self.pool.offsets[r0 + 1]]
        return np.unique(refs[masks[0]] // 2)

    def _best_split(self, cand, cell, cost, masks, pts):
        """``(plane, left candidates, right candidates, child cells or None)`` or None
        when nothing helps.  ``masks``: the trimmed row masks (None if not trimmed);
        ``pts``: indices of the sample states in the cell."""
        trimmed = masks is not None
        must = self._must_planes(cand, masks) if trimmed and cand.size else np.zeros(0, np.int64)
        planes, left, right = self._score_planes(cand, cell, must)
        if planes.size == 0:
            return None
        w = self.weight[cand].astype(np.float64)
        wl, wr = w @ left, w @ right
        total = w.sum()
        score = np.maximum(wl, wr) * (2 * total + 1) + wl + wr
        k = int(np.argmin(score))
        best = None
        if max(wl[k], wr[k]) < total:
            best = (int(planes[k]), cand[left[:, k]], cand[right[:, k]], None)
            if max(wl[k], wr[k]) <= self.good_split * total:
                return best
        if not trimmed:
            return best
        # overlapping layers: the counts cannot see that a cell cut free of a low
        # layer's facets is covered by it; score a shortlist by the trimmed cost
        # and weigh each child's cost by the sample states in it (a split that only
        # cuts away empty space pays off when states fall there)
        short = np.argsort(score, kind="stable")[:self.cover_candidates]
        short_must = np.flatnonzero(np.isin(planes, must))
        # of the first candidate's open rows, the best-scoring few (a region with hundreds
        # of open rows would otherwise cost two trims per row at every node)
        if self.max_must is not None:
            short_must = short_must[np.argsort(score[short_must], kind="stable")[:self.max_must]]
        short = np.union1d(short, short_must)
        P = self.S[pts]
        best_cost = None
        for k in short:
            h = int(planes[k])
            cells, costs = [], []
            for side, mask in ((0, left[:, k]), (1, right[:, k])):
                sub = self._child_cell(cell, h, side)
                cells.append(sub)
                costs.append(self._trim(cand[mask], sub)[2])
            nl = int(np.count_nonzero(P @ self.pool.a[h] - self.pool.b[h] <= 0))
            expected = nl * costs[0] + (P.shape[0] - nl) * costs[1]
            gain = max(costs) < self.split_gain * cost or (self.weigh_by_samples
                                         and expected < P.shape[0] * cost * self.min_gain)
            c = (expected, max(costs), sum(costs))
            if gain and (best_cost is None or c < best_cost):
                best_cost = c
                best = (h, cand[left[:, k]], cand[right[:, k]], cells)
        return best

    # -- the tree ------------------------------------------------------------------
    def _leaf(self, cand, masks):
        if masks is None:
            masks = [np.ones(self.nrows[i], dtype=bool) for i in cand]
        key = tuple((int(i), np.packbits(m).tobytes()) for i, m in zip(cand, masks))
        code = self._leaf_ids.get(key)
        if code is None:                          # identical leaves are stored once
            self.leaves.append(list(zip(cand.tolist(), masks)))
            code = -len(self.leaves)
            self._leaf_ids[key] = code
        self.leaf_refs += 1
        return code

    def build(self, root_cand, lo, hi):
        """Grow the (sub)tree of ``root_cand`` over the box ``[lo, hi]``; its root code."""
        if root_cand.size == 0:
            return self._leaf(root_cand, [])
        # explicit stack: (candidates, cell, depth, parent node, side); children fill node_child
        root_code = None
        inside = np.all((self.S >= lo) & (self.S <= hi), axis=1)
        stack = [(root_cand, box_cell(lo, hi, self.centre, self.scale), 0, -1, 0,
                  np.flatnonzero(inside))]
        while stack:
            cand, cell, depth, parent, side, pts = stack.pop()
            masks = None
            trimmed = cand.size <= self.trim_size
            if trimmed:
                cand, masks, cost = self._trim(cand, cell)
            else:
                cost = int(self.weight[cand].sum())
            split = None
            if cost > self.leaf_rows and depth < self.max_depth:
                split = self._best_split(cand, cell, cost, masks, pts)
                if split is None and not trimmed:      # no count progress: trim, then retry
                    cand, masks, cost = self._trim(cand, cell)
                    if cost > self.leaf_rows:
                        split = self._best_split(cand, cell, cost, masks, pts)
            if split is None:
                code = self._leaf(cand, masks)
            else:
                h, left, right, cells = split
                if cells is None:
                    cells = [self._child_cell(cell, h, 0), self._child_cell(cell, h, 1)]
                code = len(self.node_plane)
                self.node_plane.append(h)
                self.node_child.append([0, 0])
                go_left = self.S[pts] @ self.pool.a[h] - self.pool.b[h] <= 0
                # right pushed first so that the left subtree is numbered first
                stack.append((right, cells[1], depth + 1, code, 1, pts[~go_left]))
                stack.append((left, cells[0], depth + 1, code, 0, pts[go_left]))
            if parent < 0:
                root_code = code
            else:
                self.node_child[parent][side] = code
        return root_code
