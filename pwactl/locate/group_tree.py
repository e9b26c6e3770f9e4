"""The upper level of the two-level search tree: which groups of regions a state may be in.

A minimum-time law is a stack of *pieces* (one per synthesized pre-set, ordered
by layer) and each piece is partitioned by its mp-QP into disjoint regions.
Pieces of successive layers overlap (first hit wins); the regions inside one
piece do not.  One tree over all regions would have to resolve both at once —
the product of the overlap and the partition, which on the powertrain's
contact phase grows to 10^5 nodes.  So the tree has two levels:

- the **group tree** (this module) over the groups — maximal runs of regions
  with the same (layer, piece), contiguous in region order — whose leaves list
  the groups that may hold a state of their cell, in order;
- one **region tree** per group (:class:`~pwactl.locate.tree_builder._Builder`)
  over the group's own regions.

A group is sent to a side of a plane like a region is, on the union of its
regions' vertex sets; it is dropped from a cell when every one of its regions
misses the cell, and a group one of whose regions covers the cell ends the
list.  Candidate planes are the group's boundary facets (rows that occur in
only one orientation among its regions).  The first-hit answer is unchanged:
the first group (in order) holding a region that contains ``x``, then the
first such region within it — the regions are ordered by group.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.tolerances import TREE_SIDE_SLACK

from .tree_builder import _Builder

__all__ = ["region_groups", "GroupBuilder"]

#: Smallest mean group size (regions) for which the law is split into groups.
MIN_GROUP_SIZE = 4
#: At most this many hull rows per group (the most selective on the sample states).
HULL_MAX_ROWS = 6
#: States uniform in a group's (a region's) box that choose its hull rows (the rows its
#: test tries first), and their generator's seed.
REJECT_SAMPLES = 4000
HULL_SEED = 24
#: A boundary row is a hull row when the group's regions reach past it by at most this many
#: times the plane's band (true boundary rows: about half a band).
HULL_REACH = 10.0
#: Cost charged for entering a group's region tree (box test, a few planes, a leaf):
#: the unit of the group tree's leaf criterion.
GROUP_COST = 8


def region_groups(law, alive) -> np.ndarray:
    """Start offsets (G + 1,) of the maximal runs of regions sharing (layer, piece).

    Two levels only pay when groups hold several regions: without layer/piece
    information (a bare stack), or when the runs average fewer than
    ``MIN_GROUP_SIZE`` regions, all regions form one group (the group tree is then
    a single leaf and the region tree does all the work).  Regions whose expanded
    set is empty (``~alive``) stay inside their run (their region tree drops them).

    A clipped law (``law.bounds``) has one region per piece, of up to hundreds of rows:
    every region is a group of its own, so that the group's box and hull rows reject a
    state outside it in a few tests (in one flat region tree, a state outside a piece
    tested on average half of its open rows before the first that fails: powertrain
    contact, 56 pieces of up to 725 rows, 3.7 us per state inside K_N)."""
    R = alive.size
    if getattr(law, "bounds", None) is not None:
        return np.arange(R + 1, dtype=np.int64)
    layer = getattr(law, "layer", None)
    piece = getattr(law, "piece", None)
    if R == 0:
        return np.zeros(1, dtype=np.int64)
    if layer is None or piece is None:
        return np.array([0, R], dtype=np.int64)
    key = np.stack([np.asarray(layer), np.asarray(piece)], axis=1)
    change = np.flatnonzero(np.any(np.diff(key, axis=0) != 0, axis=1)) + 1
    if (change.size + 1) * MIN_GROUP_SIZE > R:
        return np.array([0, R], dtype=np.int64)
    return np.concatenate([[0], change, [R]]).astype(np.int64)


def _greedy_cover(rejects, most):
    """Up to ``most`` columns of the (states, rows) bool matrix ``rejects``, each the one that
    rejects the most states the columns before it let through (stops when none does)."""
    order = []
    left = rejects
    while len(order) < most and left.shape[0]:
        counts = np.count_nonzero(left, axis=0)
        best = int(np.argmax(counts))
        if counts[best] == 0:
            break
        order.append(best)
        left = left[~left[:, best]]
    return np.array(order, dtype=np.int64)


class GroupBuilder(_Builder):
    """Group-tree construction sharing the pool, vertices, cells and node arrays of a
    region-level :class:`_Builder` ``base``."""

    def __init__(self, base: _Builder, starts: np.ndarray):
        for name in ("pool", "tol", "n", "max_candidates", "max_depth", "rng",
                     "centre", "scale", "box", "band", "good_split",
                     "GA", "Gb", "nrows", "node_plane", "node_child", "S", "min_gain",
                     "max_must", "split_gain"):
            setattr(self, name, getattr(base, name))
        self.base = base
        self.starts = starts
        G = starts.size - 1
        self.members = [np.arange(starts[g], starts[g + 1]) for g in range(G)]
        self.alive = np.array([base.alive[m].any() for m in self.members], dtype=bool)
        # each group's live regions and their stacked vertices (its box, its hull reaches)
        self.live = [m[base.alive[m]] for m in self.members]
        self.V = [np.vstack([base.V[r] for r in m]) if m.size else None for m in self.live]
        self.weight = np.full(G, GROUP_COST, dtype=np.int64)
        self.leaf_rows = GROUP_COST              # split until one group is left ...
        self.trim_size = G                       # ... trimming every cell (groups are few)
        self.cover_candidates = 16
        self.weigh_by_samples = True             # nested groups: the worst child rarely improves
        self.planes = [self._boundary_planes(m) for m in self.members]
        self.leaves, self._leaf_ids, self.leaf_refs, self.trims = [], {}, 0, 0

    def _boundary_refs(self, members):
        """Oriented rows (pool references) of the group's regions met in one orientation
        only: the facets of the group's union (and internal facets that pooled apart)."""
        p = self.pool
        refs = np.unique(np.concatenate([p.refs[p.offsets[r]:p.offsets[r + 1]]
                                         for r in members]))
        h = refs // 2
        both = np.intersect1d(h[refs % 2 == 0], h[refs % 2 == 1])
        return refs[~np.isin(h, both)]

    def _boundary_planes(self, members):
        """Candidate splitting planes of a group: its boundary planes (all its planes when
        it has none)."""
        out = np.unique(self._boundary_refs(members) // 2)
        if out.size:
            return out
        p = self.pool
        return np.unique(np.concatenate([p.refs[p.offsets[r]:p.offsets[r + 1]] // 2
                                         for r in members]))

    def group_box(self, g):
        """The bounding box of group ``g``'s vertex sets (empty box for a group without a
        live region): ``(lo, hi)``."""
        if self.V[g] is None:
            return np.full(self.n, np.inf), np.full(self.n, -np.inf)
        return (self.V[g].min(axis=0) - TREE_SIDE_SLACK, self.V[g].max(axis=0) + TREE_SIDE_SLACK)

    def hull_rows(self, g):
        """``(refs, ext)``: the oriented boundary rows of group ``g`` and how far its
        regions' vertex sets reach past each — ``s (a x - b) > ext`` proves that no
        region of the group contains ``x`` (the region tree need not be entered)."""
        members = self.live[g]
        if members.size == 0 or len(self.members) == 1:   # one group: the root box suffices
            return np.zeros(0, np.int64), np.zeros(0)
        refs = self._boundary_refs(members)
        V = self.V[g]
        sgn = np.where(refs % 2 == 1, -1.0, 1.0)
        a, b = self.pool.a[refs // 2] * sgn[:, None], self.pool.b[refs // 2] * sgn
        ext = (V @ a.T - b).max(axis=0) + TREE_SIDE_SLACK
        # rows the group reaches far beyond are internal facets that pooled apart: useless
        useful = ext <= HULL_REACH * self.band[refs // 2]
        refs, a, b, ext = refs[useful], a[useful], b[useful], ext[useful]
        # chosen greedily on states uniform in the group's box (where the states that reach
        # the test lie: in a running controller, those of nested later layers): each pick
        # rejects the most states the picks before it let through, at most HULL_MAX_ROWS
        lo, hi = V.min(axis=0), V.max(axis=0)
        S = np.random.default_rng([HULL_SEED, g]).uniform(lo, hi, (REJECT_SAMPLES, self.n))
        order = _greedy_cover(S @ a.T - b > ext, HULL_MAX_ROWS)
        return refs[order].astype(np.int64), ext[order]

    def rejecting_rows(self, r, most=None, hull=None):
        """Positions (in the pool's row order of region ``r``) of up to ``most``
        (HULL_MAX_ROWS) rows chosen greedily to reject states uniform in ``r``'s box (the
        states of nested later layers that reach ``r``'s test lie there) that its group's
        ``hull`` rows ``(refs, ext)`` let through: testing them first ends most failing
        tests of ``r`` at once."""
        most = HULL_MAX_ROWS if most is None else most
        V = self.base.V[r]
        if V is None or not self.base.alive[r]:
            return np.zeros(0, dtype=np.int64)
        lo, hi = V.min(axis=0), V.max(axis=0)
        S = np.random.default_rng([HULL_SEED, r]).uniform(lo, hi, (REJECT_SAMPLES, self.n))
        if hull is not None and hull[0].size:  # only the states the hull test lets through
            hs = np.where(hull[0] % 2 == 1, -1.0, 1.0)
            ha, hb = self.pool.a[hull[0] // 2] * hs[:, None], self.pool.b[hull[0] // 2] * hs
            S = S[np.all(S @ ha.T - hb <= hull[1], axis=1)]
        p = self.pool
        refs = p.refs[p.offsets[r]:p.offsets[r + 1]]
        sgn = np.where(refs % 2 == 1, -1.0, 1.0)
        a, b = p.a[refs // 2] * sgn[:, None], p.b[refs // 2] * sgn
        return _greedy_cover(S @ a.T - b > self.tol, most)

    def _extent(self, planes):
        mn, mx = self.base._extent(planes)
        # regions without vertices (empty expanded sets) hold NaN: ignored by fmin/fmax
        return (np.fmin.reduceat(mn, self.starts[:-1], axis=0),
                np.fmax.reduceat(mx, self.starts[:-1], axis=0))

    def _trim(self, cand, cell):
        """Groups of ``cand`` that reach into the cell, cut after the first that covers it
        with one of its regions; ``(groups, masks (None each), cost)``."""
        if cell[0].shape[0] == 0 or cand.size == 0:
            return cand[:0], [], 0
        self.trims += 1
        regs = np.concatenate([self.members[g] for g in cand])
        regs = regs[self.base.alive[regs]]
        _, misses, open_rows, _ = self.base._row_checks(regs, cell)
        covers = ~misses & (open_rows == 0)
        group_of = np.searchsorted(self.starts, regs, side="right") - 1
        reach = np.zeros(self.starts.size - 1, dtype=bool)
        cover = np.zeros_like(reach)
        reach[group_of[~misses]] = True
        cover[group_of[covers]] = True
        keep = reach[cand]
        cov = cover[cand] & keep
        if cov.any():
            keep[int(np.argmax(cov)) + 1:] = False
        kept = cand[keep]
        return kept, [None] * kept.size, int(self.weight[kept].sum())

    def _must_planes(self, cand, masks):
        return self.planes[cand[0]]

    def _leaf(self, cand, masks):
        key = tuple(int(g) for g in cand)
        code = self._leaf_ids.get(key)
        if code is None:
            self.leaves.append(list(key))
            code = -len(self.leaves)
            self._leaf_ids[key] = code
        self.leaf_refs += 1
        return code
