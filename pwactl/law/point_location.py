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
    For batches and for the exported C code.  A kd-tree of Morton-code cells
    in a *whitened* frame ``z = M x + t`` (see the class docstring) maps every
    leaf cell either to its answer (one region, or "outside") or to a short
    ascending list of candidate regions, each with only the rows that do not
    already hold on the whole cell.  A point is tested against its leaf's
    candidates in order and leaves at the first hit.  Since candidate lists
    keep every region that may contain a point of the cell, in ascending
    order, and are cut only after a region that contains the whole cell, the
    first hit is the lowest-index region containing the point — the
    sequential answer, also where layers overlap.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import bounding_box
from pwactl.geometry.polytope import PolytopeStack
from pwactl.geometry.tolerances import CONTAIN_TOL, LOCATE_BOX_MARGIN, LOCATE_ROUNDING

__all__ = ["locate_sequential", "PointLocator", "region_boxes"]

_CHUNK = 65536  # points per vectorised block
_PAIR_CHUNK = 1 << 18  # (cell, region) pairs classified per vectorised block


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


def _expand(starts, counts):
    """Flat indices ``starts[i] + (0 .. counts[i]-1)`` for all i, and the owner of each."""
    total = int(counts.sum())
    owner = np.repeat(np.arange(counts.size), counts)
    first = np.cumsum(counts) - counts
    return np.repeat(starts, counts) + (np.arange(total) - first[owner]), owner


def whitening_map(centres, lo, hi):
    """Affine map ``z = M x + t`` that makes the spread of ``centres`` round.

    Coordinates are first scaled to the box ``[lo, hi]``, then rotated onto the
    principal axes of the (scaled) centres, so that thin oblique families of
    regions (a slab ``omega_m ~ i omega_l``) become thin along a tree axis.

    Returns
    -------
    M : numpy.ndarray, shape (n, n)
    t : numpy.ndarray, shape (n,)
        Chosen so that the box maps into ``[0, 1]^n`` (before the tree's own
        bounding box is taken).
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    n = lo.size
    ext = np.where(hi - lo > 0, hi - lo, 1.0)
    S = np.diag(1.0 / ext)
    Q = np.eye(n)
    C = (np.asarray(centres, dtype=np.float64).reshape(-1, n) - lo) / ext
    C = C[np.all(np.isfinite(C), axis=1)]
    if C.shape[0] > n:
        w, V = np.linalg.eigh(np.cov(C.T))
        if np.all(np.isfinite(V)) and w.max() > 0:
            Q = V[:, ::-1]
    M = Q.T @ S
    return M, -M @ lo


class PointLocator:
    """Vectorised first-hit point location over an ordered list of regions.

    **Frame.**  States are mapped to ``z = M x + t`` (box scaling, then the
    principal axes of the region centres: :func:`whitening_map`) and then
    affinely into the unit cube that holds every bounded region.

    **Tree.**  A kd-tree in that cube, halving cells along the coordinates in
    turn, so that every cell is a range of Morton (bit-interleaved) codes.
    Building is level-synchronous and LP-free: each (cell, region) pair is
    classified with the exact box tests ``max/min a'z = a'c ± |a|'w`` on the
    region's rows written in ``z``, with a rounding guard
    (``LOCATE_ROUNDING``): the region misses the cell (one row excludes the
    widened cell), contains it (every row holds on it), or is partial.
    Missing regions are dropped; a cell's ascending list is cut after its
    first containing region; a cell becomes a leaf when its first region
    contains it (answer known without a test), when none is left ("outside"),
    when at most ``leaf_size`` remain, or at ``max_depth``; when a level
    would exceed ``max_pairs`` (cell, region) pairs only the cells with the
    longest lists are split.  A leaf entry keeps only the rows of its region
    that do not hold on the whole cell.

    **Query.**  One Morton code per point, one ``searchsorted`` over the
    leaf starts, then rounds of vectorised row tests (the same test as
    :func:`locate_sequential`) for points in unresolved leaves.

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
        Maximum number of halvings (default and cap: what a 62-bit Morton
        code allows, ``n * (62 // n)`` up to 15 per coordinate).
    max_pairs : int
        Cap on the (cell, region) pairs of one tree level.
    whiten : bool
        Use :func:`whitening_map` (default); ``False``: box scaling only.
    centres : array_like, shape (R, n), optional
        Points inside the regions (e.g. Chebyshev centres) for the whitening;
        default the centres of the bounding boxes.
    tol : float
        Containment slack (``CONTAIN_TOL``).

    Attributes
    ----------
    depth, leaves, entries, entry_rows : int
        Deepest level, number of leaves, candidate entries, rows kept in them.
    M, t : numpy.ndarray
        The map into the unit cube, ``u = M x + t`` (composed with the cube).
    """

    def __init__(self, regions: PolytopeStack, lo=None, hi=None, leaf_size: int = 4,
                 max_depth: int | None = None, max_pairs: int = 1 << 23, whiten: bool = True,
                 centres=None, tol: float = CONTAIN_TOL):
        self.regions = regions
        self.tol = float(tol)
        R, n = len(regions), regions.dim
        self.n = n
        if R and (lo is None or hi is None):
            lo, hi = region_boxes(regions)
        if not R:
            lo, hi = np.zeros((0, n)), np.zeros((0, n))
        lo = np.asarray(lo, dtype=np.float64).reshape(R, n) - LOCATE_BOX_MARGIN
        hi = np.asarray(hi, dtype=np.float64).reshape(R, n) + LOCATE_BOX_MARGIN
        live = ~np.any(lo > hi, axis=1)  # empty regions never hold a point
        bounded = live & np.all(np.isfinite(lo) & np.isfinite(hi), axis=1)
        self._unbounded = np.flatnonzero(live & ~bounded)
        if np.any(bounded):
            blo, bhi = lo[bounded].min(axis=0), hi[bounded].max(axis=0)
        else:
            blo, bhi = np.zeros(n), np.ones(n)
        if whiten:
            c = 0.5 * (lo[bounded] + hi[bounded]) if centres is None else \
                np.asarray(centres, dtype=np.float64).reshape(R, n)[bounded]
            M, t = whitening_map(c, blo, bhi)
        else:
            M, t = whitening_map(np.zeros((0, n)), blo, bhi)
        # the cube: the image of the overall box, then scaled to [0, 1]^n
        mid = M @ (0.5 * (blo + bhi)) + t
        half = np.abs(M) @ (0.5 * (bhi - blo))
        zlo, zext = mid - half, np.where(half > 0, 2.0 * half, 1.0)
        self.M = M / zext[:, None]
        self.t = (t - zlo) / zext
        self._xlo, self._xhi = blo, bhi
        # region rows in cube coordinates: a'x = a'Minv u - a'Minv t
        Minv = np.linalg.inv(self.M) if n else np.zeros((0, 0))
        self._Au = regions.rows @ Minv
        self._bu = regions.b + self.tol + self._Au @ self.t
        xmax = np.maximum(np.abs(blo), np.abs(bhi))
        self._slack = LOCATE_ROUNDING * (1.0 + np.abs(regions.b) + np.abs(regions.rows) @ xmax
                                         + np.abs(self._Au).sum(axis=1))
        self._bits = max(1, min(15, 62 // n)) if 0 < n <= 62 else 1
        self._table = _spread_table(n)
        cap = n * self._bits
        self.max_depth = min(cap if max_depth is None else int(max_depth), cap)
        self._build(np.flatnonzero(live), leaf_size, max_pairs)

    # -- build ------------------------------------------------------------------------------
    def _row_values(self, reg, cells, depth):
        """Per (pair, row): rows, owner pair, lower and upper value of ``a'u - b`` on the cell."""
        n = self.n
        splits = np.array([(depth - d + n - 1) // n for d in range(n)], dtype=np.int64)
        width = 2.0 ** (-splits.astype(np.float64))
        centre = (cells + 0.5) * width
        offs = self.regions.offsets
        rows, owner = _expand(offs[reg], offs[reg + 1] - offs[reg])
        A = self._Au[rows]
        mid = np.einsum("kj,kj->k", A, centre[owner]) - self._bu[rows]
        rad = np.abs(A) @ (0.5 * width + LOCATE_ROUNDING)
        return rows, owner, mid - rad, mid + rad

    def _classify(self, reg, cells, depth):
        """(misses, contains) of region ``reg[i]`` against cell ``cells[i]`` (chunked)."""
        misses = np.empty(reg.size, dtype=bool)
        contains = np.empty(reg.size, dtype=bool)
        for s in range(0, reg.size, _PAIR_CHUNK):
            r = reg[s:s + _PAIR_CHUNK]
            rows, owner, low, high = self._row_values(r, cells[s:s + _PAIR_CHUNK], depth)
            sl = self._slack[rows]
            misses[s:s + r.size] = np.bincount(owner, low > sl, minlength=r.size) > 0
            contains[s:s + r.size] = np.bincount(owner, high > -sl, minlength=r.size) == 0
        return misses, contains

    def _residual(self, reg, cells, depth):
        """Rows (flat indices) of each pair that do not hold on the whole cell, CSR."""
        out_rows, out_cnt = [], []
        for s in range(0, reg.size, _PAIR_CHUNK):
            r = reg[s:s + _PAIR_CHUNK]
            rows, owner, _, high = self._row_values(r, cells[s:s + _PAIR_CHUNK], depth)
            keep = high > -self._slack[rows]
            out_rows.append(rows[keep])
            out_cnt.append(np.bincount(owner[keep], minlength=r.size))
        if not out_rows:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(out_rows), np.concatenate(out_cnt)

    def _build(self, live, leaf_size, max_pairs):
        n, B = self.n, self.n * self._bits
        node_idx = np.zeros((1, n), dtype=np.int64)
        prefix = np.zeros(1, dtype=np.int64)
        pair_node = np.zeros(live.size, dtype=np.int64)
        pair_reg = live.astype(np.int64)
        parts = []  # per level: (leaf code starts, answers, entry owners, regions, rows, counts)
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
            has = count > 0
            head_contains = np.zeros(prefix.size, dtype=bool)
            head_contains[has] = contains[head[has]]
            split = has & ~head_contains & (count > leaf_size) & (depth < self.max_depth)
            if 2 * count[split].sum() > max_pairs:  # split the longest lists within the budget
                cand = np.flatnonzero(split)
                order = cand[np.argsort(-count[cand], kind="stable")]
                ok = np.cumsum(2 * count[order]) <= max_pairs
                split[:] = False
                split[order[ok]] = True
            leaf = ~split
            res = np.full(prefix.size, -2, dtype=np.int64)
            res[~has] = -1
            res[head_contains] = pair_reg[head[head_contains]]
            leaf_nodes = np.flatnonzero(leaf)
            local = np.full(prefix.size, -1, dtype=np.int64)
            local[leaf_nodes] = np.arange(leaf_nodes.size)
            in_list = leaf[pair_node] & (res[pair_node] == -2)
            ln, lr = pair_node[in_list], pair_reg[in_list]
            rows, cnt = self._residual(lr, node_idx[ln], depth)
            parts.append((prefix[leaf_nodes] << (B - depth), res[leaf_nodes], local[ln], lr, rows,
                          cnt))
            if not np.any(split):
                break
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
        self.depth = depth
        self._assemble(parts, B)

    def _assemble(self, parts, B):
        starts = np.concatenate([p[0] for p in parts])
        res = np.concatenate([p[1] for p in parts])
        base = np.cumsum([0] + [p[0].size for p in parts])
        owners = np.concatenate([base[i] + p[2] for i, p in enumerate(parts)])
        regs = np.concatenate([p[3] for p in parts])
        rows = np.concatenate([p[4] for p in parts])
        cnts = np.concatenate([p[5] for p in parts])
        order = np.argsort(starts, kind="stable")
        starts, res = starts[order], res[order]
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        owners = rank[owners]
        # merge runs of consecutive leaves with the same known answer (region or outside)
        same = np.r_[False, (res[1:] == res[:-1]) & (res[1:] != -2)]
        new_id = np.cumsum(~same) - 1
        starts, res = starts[~same], res[~same]
        owners = new_id[owners]
        o = np.lexsort((regs, owners))
        row_start = np.cumsum(cnts) - cnts
        self._rows, _ = _expand(row_start[o], cnts[o])
        self._rows = rows[self._rows]
        self._row_off = np.concatenate([[0], np.cumsum(cnts[o])]).astype(np.int64)
        self._cand = regs[o]
        self._starts = starts
        self._resolved = res
        self._leaf_off = np.concatenate(
            [[0], np.cumsum(np.bincount(owners, minlength=starts.size))]).astype(np.int64)
        self.leaves = int(starts.size)
        self.entries = int(self._cand.size)
        self.entry_rows = int(self._rows.size)

    # -- codes ------------------------------------------------------------------------------
    def cube_coordinates(self, X):
        """``u = M x + t`` for the points ``X`` (N, n): unit-cube coordinates of the tree."""
        return np.atleast_2d(np.asarray(X, dtype=np.float64)) @ self.M.T + self.t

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

    def leaf_of(self, X):
        """Leaf index of every point (``-1`` outside the cube): (N,) int64."""
        U = self.cube_coordinates(X)
        inside = np.all(np.isfinite(U), axis=1) & np.all((U >= 0.0) & (U <= 1.0), axis=1)
        leaf = np.searchsorted(self._starts, self._codes(np.where(inside[:, None], U, 0.0)),
                               side="right") - 1
        return np.where(inside, leaf, -1)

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
        leaf = self.leaf_of(X)
        ok = leaf >= 0
        res = np.full(X.shape[0], -1, dtype=np.int64)
        res[ok] = self._resolved[leaf[ok]]
        direct = res >= 0
        out[direct] = res[direct]
        active = np.flatnonzero(res == -2)
        start = self._leaf_off[leaf[active]]
        count = self._leaf_off[leaf[active] + 1] - start
        k = 0
        rows, bt = self.regions.rows, self.regions.b + self.tol
        while active.size:
            e = start + k
            r0, r1 = self._row_off[e], self._row_off[e + 1]
            flat, owner = _expand(r0, r1 - r0)
            rr = self._rows[flat]
            v = np.einsum("kj,kj->k", rows[rr], X[active[owner]]) <= bt[rr]
            inside = np.bincount(owner, ~v, minlength=active.size) == 0
            out[active[inside]] = self._cand[e[inside]]
            k += 1
            more = ~inside & (count > k)
            active, start, count = active[more], start[more], count[more]
        outside = np.flatnonzero(leaf < 0)
        if outside.size and self._unbounded.size:  # only unbounded regions reach beyond the cube
            sub = PolytopeStack.from_list([self.regions[int(r)] for r in self._unbounded],
                                          dim=self.n)
            hit = locate_sequential(sub, X[outside], self.tol)
            hit_ok = hit >= 0
            out[outside[hit_ok]] = self._unbounded[hit[hit_ok]]
        return out
