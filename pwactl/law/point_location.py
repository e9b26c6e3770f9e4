"""Point location in an ordered list of polytopes: which region holds x (first hit wins).

Regions are searched in their stored order, which for a
:class:`~pwactl.law.table.PiecewiseAffineLaw` is ascending layer, so the
first region containing ``x`` is one of the lowest layer — the
minimum-time choice.  ``x`` is in region ``r`` when
``A_r x <= b_r + CONTAIN_TOL`` (rows have unit norm).

Two implementations with identical answers:

:func:`locate_sequential`
    The reference: regions in order, each tested against the points not yet
    located.  Simple and obviously right; O(N R).
:class:`PointLocator`
    For batches.  A kd-tree of Morton-code cells (see the class docstring)
    maps every leaf cell to its answer or to the ascending list of regions
    that may contain its points.  Round ``k`` tests each still-unlocated
    point against the ``k``-th candidate of its leaf with one vectorised
    half-space test on padded row arrays; a point leaves at its first hit.
    Since candidate lists are ascending, the first hit is the lowest-index
    region containing the point — the same answer as the sequential search.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import bounding_box
from pwactl.geometry.polytope import PolytopeStack
from pwactl.geometry.tolerances import CONTAIN_TOL, LOCATE_BOX_MARGIN

__all__ = ["locate_sequential", "PointLocator", "region_boxes"]

_CHUNK = 32768  # points per vectorised block (keeps gathered row arrays ~ tens of MB)
_LEVELS_PER_DIM = 7  # default tree depth per coordinate: deeper trees grow ~2^(depth (n-1)/n)


def locate_sequential(regions: PolytopeStack, X, tol: float = CONTAIN_TOL) -> np.ndarray:
    """Reference point location: the first region (in order) containing each point.

    Parameters
    ----------
    regions : PolytopeStack
    X : array_like, shape (N, n)
    tol : float
        Containment slack (``CONTAIN_TOL``).

    Returns
    -------
    numpy.ndarray of int64, shape (N,)
        Region index, -1 where no region contains the point.
    """
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    out = np.full(X.shape[0], -1, dtype=np.int64)
    todo = np.arange(X.shape[0])
    for r in range(len(regions)):
        if todo.size == 0:
            break
        s, e = regions.offsets[r], regions.offsets[r + 1]
        inside = np.all(X[todo] @ regions.rows[s:e].T <= regions.b[s:e] + tol, axis=1)
        out[todo[inside]] = r
        todo = todo[~inside]
    return out


def region_boxes(regions: PolytopeStack):
    """Bounding boxes ``(lo, hi)``, each (R, n), of all regions (2n LPs per region)."""
    R, n = len(regions), regions.dim
    lo, hi = np.empty((R, n)), np.empty((R, n))
    for r, P in enumerate(regions):
        lo[r], hi[r] = bounding_box(P)
    return lo, hi


def _spread_table(n):
    """``T[v]``: the 8 bits of ``v`` moved to bit positions ``0, n, 2n, ...`` (int64)."""
    v = np.arange(256, dtype=np.int64)
    out = np.zeros(256, dtype=np.int64)
    for k in range(8):
        out |= ((v >> k) & 1) << (k * n)
    return out


class PointLocator:
    """Vectorised first-hit point location over an ordered list of regions.

    A kd-tree over the bounding box of all regions, splitting cells in half
    along the coordinates in turn (in coordinates scaled to the unit cube),
    so that every tree cell is a range of Morton (bit-interleaved) codes.
    Building is level-synchronous and LP-free: each (cell, region) pair is
    classified with the exact box tests ``max/min a'x = a'c ± |a|'w`` — the
    region misses the cell (one half-space excludes the box), or contains it
    (every half-space holds on the box).  Missing regions are dropped, a
    cell's list is cut after its first containing region, and a cell becomes
    a leaf when its first region contains it (answer known without a test),
    when no region is left, when at most ``leaf_size`` remain, or at
    ``max_depth``.  Locating a batch is one Morton code per point, one
    ``searchsorted`` over the leaves, and a few rounds of padded half-space
    tests for points in leaves that are not resolved.

    Parameters
    ----------
    regions : PolytopeStack
        The regions, in priority order (first hit wins).
    lo, hi : array_like, shape (R, n), optional
        Bounding boxes of the regions (computed by LPs when omitted);
        ``±inf`` entries are allowed for unbounded regions.
    leaf_size : int
        Split cells with more candidate regions than this.
    max_depth : int, optional
        Maximum number of halvings (default ``7 n``: at most 128 cells per
        coordinate; never more than the 62-bit Morton code allows).
    max_pairs : int
        Cap on the (cell, region) pairs of one tree level; when exceeded the
        level's cells become leaves (still correct, only slower to query).
    tol : float
        Containment slack (``CONTAIN_TOL``).
    """

    def __init__(self, regions: PolytopeStack, lo=None, hi=None, leaf_size: int = 8,
                 max_depth: int | None = None, max_pairs: int = 1 << 22,
                 tol: float = CONTAIN_TOL):
        self.regions = regions
        self.tol = tol
        R, n = len(regions), regions.dim
        self.n = n
        if lo is None or hi is None:
            lo, hi = region_boxes(regions)
        lo = np.asarray(lo, dtype=np.float64).reshape(R, n) - LOCATE_BOX_MARGIN
        hi = np.asarray(hi, dtype=np.float64).reshape(R, n) + LOCATE_BOX_MARGIN
        live = ~np.any(lo > hi, axis=1)  # empty regions never hold a point
        bounded = live & np.all(np.isfinite(lo) & np.isfinite(hi), axis=1)
        self._unbounded = np.flatnonzero(live & ~bounded)
        # padded half-spaces: (R, M, n) and (R, M); padding rows 0 x <= +inf
        counts = np.diff(regions.offsets)
        M = int(counts.max(initial=1))
        self._A = np.zeros((R, M, n))
        self._b = np.full((R, M), np.inf)
        row_region = np.repeat(np.arange(R), counts)
        row_slot = np.arange(regions.rows.shape[0]) - np.repeat(regions.offsets[:-1], counts)
        self._A[row_region, row_slot] = regions.rows
        self._b[row_region, row_slot] = regions.b + tol
        # the unit cube of the tree: the union of the bounded boxes
        if np.any(bounded):
            self._lo = lo[bounded].min(axis=0)
            ext = hi[bounded].max(axis=0) - self._lo
        else:
            self._lo, ext = np.zeros(n), np.ones(n)
        self._ext = np.where(ext > 0, ext, 1.0)
        self._bits = max(1, min(15, 62 // n)) if n <= 62 else 1
        self._table = _spread_table(n)
        depth_cap = n * self._bits
        default = n * _LEVELS_PER_DIM
        self.max_depth = min(default if max_depth is None else int(max_depth), depth_cap)
        self._build(np.flatnonzero(live), leaf_size, max_pairs)

    # -- build ------------------------------------------------------------------------------
    def _classify(self, reg, node_idx, depth):
        """(misses, contains) of region ``reg`` against its cell, for all pairs (chunked)."""
        n = self.n
        splits = np.array([(depth - d + n - 1) // n for d in range(n)], dtype=np.int64)
        width = self._ext / (2.0 ** splits)
        misses = np.empty(reg.size, dtype=bool)
        contains = np.empty(reg.size, dtype=bool)
        step = max(1, (1 << 21) // max(1, self._A.shape[1] * n))
        for s in range(0, reg.size, step):
            r = reg[s:s + step]
            centre = self._lo + (node_idx[s:s + step] + 0.5) * width
            A, b = self._A[r], self._b[r]
            mid = np.einsum("pmj,pj->pm", A, centre)
            rad = np.abs(A) @ (0.5 * width)
            misses[s:s + step] = np.any(mid - rad > b, axis=1)
            contains[s:s + step] = np.all(mid + rad <= b, axis=1)
        return misses, contains

    def _build(self, live, leaf_size, max_pairs):
        n, B = self.n, self.n * self._bits
        # current level: nodes (per-dimension cell index, Morton prefix) and sorted pairs
        node_idx = np.zeros((1, n), dtype=np.int64)
        prefix = np.zeros(1, dtype=np.int64)
        pair_node = np.zeros(live.size, dtype=np.int64)
        pair_reg = live.astype(np.int64)
        leaf_start, leaf_res, leaf_lists = [], [], []  # per leaf: code start, answer, candidates
        depth = 0
        while prefix.size:
            misses, contains = self._classify(pair_reg, node_idx[pair_node], depth)
            keep = ~misses
            pair_node, pair_reg, contains = pair_node[keep], pair_reg[keep], contains[keep]
            # cut every node's list after its first containing region
            seen = np.cumsum(contains)
            first = np.flatnonzero(np.r_[True, pair_node[1:] != pair_node[:-1]]) \
                if pair_node.size else np.zeros(0, dtype=np.int64)
            base = np.repeat(seen[first] - contains[first], np.diff(np.r_[first, pair_node.size]))
            keep = (seen - contains - base) == 0
            pair_node, pair_reg, contains = pair_node[keep], pair_reg[keep], contains[keep]
            count = np.bincount(pair_node, minlength=prefix.size)
            head = np.concatenate([[0], np.cumsum(count)])[:-1]
            head_contains = np.zeros(prefix.size, dtype=bool)
            has = count > 0
            head_contains[has] = contains[head[has]]
            last_level = depth >= self.max_depth or 2 * pair_node.size > max_pairs
            split = has & ~head_contains & (count > leaf_size) & (not last_level)
            leaf = ~split
            # record leaves: -1 empty, region index if resolved, -2 test the list
            res = np.where(~has, -1, np.where(head_contains, pair_reg[np.minimum(head, max(
                pair_reg.size - 1, 0))] if pair_reg.size else -1, -2))
            shift = B - depth
            leaf_start.append(prefix[leaf] << shift)
            leaf_res.append(res[leaf])
            in_leaf = leaf[pair_node] & (res[pair_node] == -2)
            leaf_lists.append((pair_node[in_leaf], pair_reg[in_leaf], np.flatnonzero(leaf)))
            if not np.any(split):
                break
            # children of split nodes: halve along dimension depth mod n
            d = depth % n
            parents = np.flatnonzero(split)
            new_id = np.full(prefix.size, -1, dtype=np.int64)
            new_id[parents] = np.arange(parents.size)
            child_idx = np.repeat(node_idx[parents], 2, axis=0)
            child_idx[:, d] = child_idx[:, d] * 2 + np.tile([0, 1], parents.size)
            child_prefix = np.repeat(prefix[parents] * 2, 2) + np.tile([0, 1], parents.size)
            sel = split[pair_node]
            pn, pr = new_id[pair_node[sel]], pair_reg[sel]
            pair_node = np.concatenate([2 * pn, 2 * pn + 1])
            pair_reg = np.concatenate([pr, pr])
            order = np.lexsort((pair_reg, pair_node))
            pair_node, pair_reg = pair_node[order], pair_reg[order]
            node_idx, prefix = child_idx, child_prefix
            depth += 1
        self._assemble(leaf_start, leaf_res, leaf_lists)
        self.depth = depth

    def _assemble(self, leaf_start, leaf_res, leaf_lists):
        starts = np.concatenate(leaf_start)
        res = np.concatenate(leaf_res)
        # global leaf id of each per-level leaf, then the candidate lists in leaf-code order
        level_base = np.cumsum([0] + [s.size for s in leaf_start])
        owners, cands = [], []
        for lvl, (pn, pr, leaf_nodes) in enumerate(leaf_lists):
            local = np.full(leaf_nodes.max(initial=-1) + 1, -1, dtype=np.int64)
            local[leaf_nodes] = np.arange(leaf_nodes.size)
            owners.append(level_base[lvl] + local[pn])
            cands.append(pr)
        owners = np.concatenate(owners) if owners else np.zeros(0, dtype=np.int64)
        cands = np.concatenate(cands) if cands else np.zeros(0, dtype=np.int64)
        order = np.argsort(starts, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        owners = rank[owners]
        o = np.lexsort((cands, owners))
        self._starts = starts[order]
        self._resolved = res[order]
        self._cand = cands[o]
        self._leaf_off = np.concatenate([[0], np.cumsum(np.bincount(owners, minlength=order.size))])
        self.leaves = int(order.size)
        self.entries = int(cands.size)

    # -- codes ------------------------------------------------------------------------------
    def _codes(self, U):
        """Morton codes of points given in unit-cube coordinates (clipped into the cube)."""
        n, b = self.n, self._bits
        q = np.clip(np.floor(U * float(1 << b)), 0, (1 << b) - 1).astype(np.int64)
        code = np.zeros(U.shape[0], dtype=np.int64)
        T = self._table
        for d in range(n):
            spread = np.zeros(U.shape[0], dtype=np.int64)
            for byte in range((b + 7) // 8):
                spread |= T[(q[:, d] >> (8 * byte)) & 255] << (8 * byte * n)
            code |= spread << (n - 1 - d)
        return code

    # -- location ---------------------------------------------------------------------------
    def locate(self, X) -> np.ndarray:
        """Index of the first region containing each point (-1 where none).

        Parameters
        ----------
        X : array_like, shape (N, n) or (n,)

        Returns
        -------
        numpy.ndarray of int64, shape (N,)
        """
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        if X.shape[1] != self.n:
            raise ValueError(f"points have {X.shape[1]} coordinates, regions {self.n}")
        out = np.full(X.shape[0], -1, dtype=np.int64)
        for s in range(0, X.shape[0], _CHUNK):
            out[s:s + _CHUNK] = self._locate_block(X[s:s + _CHUNK])
        return out

    def _locate_block(self, X):
        out = np.full(X.shape[0], -1, dtype=np.int64)
        U = (X - self._lo) / self._ext
        finite = np.all(np.isfinite(U), axis=1)
        in_cube = finite & np.all((U >= 0.0) & (U <= 1.0), axis=1)
        leaf = np.searchsorted(self._starts, self._codes(np.where(in_cube[:, None], U, 0.0)),
                               side="right") - 1
        res = np.where(in_cube, self._resolved[leaf], -1)
        direct = res >= 0
        out[direct] = res[direct]
        start = self._leaf_off[leaf]
        count = self._leaf_off[leaf + 1] - start
        active = np.flatnonzero(res == -2)
        k = 0
        while active.size:
            r = self._cand[start[active] + k]
            inside = np.all(np.einsum("pmj,pj->pm", self._A[r], X[active]) <= self._b[r], axis=1)
            out[active[inside]] = r[inside]
            k += 1
            active = active[~inside & (count[active] > k)]
        outside = np.flatnonzero(finite & ~in_cube)
        if outside.size and self._unbounded.size:  # only unbounded regions reach beyond the cube
            sub = PolytopeStack.from_list([self.regions[int(r)] for r in self._unbounded],
                                          dim=self.n)
            hit = locate_sequential(sub, X[outside], self.tol)
            ok = hit >= 0
            out[outside[ok]] = self._unbounded[hit[ok]]
        return out
