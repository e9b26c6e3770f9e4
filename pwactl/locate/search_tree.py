"""The binary search tree for on-line point location (data and queries).

Structure (all flat arrays, exactly what the C exporter writes out), two
levels (:mod:`pwactl.locate.group_tree` says why):

- a root **box** ``[box_lo, box_hi]`` enclosing every region (expanded by the
  point tolerance): a state outside it is outside the controllable set;
- **internal nodes** ``k`` (of both levels, one array): with
  ``v = pool.a[node_plane[k]] x - pool.b[...]``, ``v <= 0`` sends the state
  to ``node_child[k, 0]`` (left) else to ``node_child[k, 1]``; a child code
  ``c >= 0`` is a node, ``c < 0`` is leaf ``-c - 1`` (a group leaf while
  descending from ``root``, a region leaf below a group root).  Identical
  leaves are stored once.  ``|v| <= node_band[k]`` means the state is in the
  hyperplane's band: it is then located by the sequential search;
- **group leaves** ``l``: groups ``group_entry[group_leaf_offsets[l]:...]``
  (ascending); a **group** ``g`` (regions ``group_offsets[g]:group_offsets[g+1]``)
  has a box ``[group_lo[g], group_hi[g]]`` and hull rows
  ``group_hull_ref[group_hull_offsets[g]:...]`` (pool references, see
  :mod:`.hyperplanes`) with reaches ``group_hull_ext``: the group is skipped
  when the state is outside the box or ``s (a x - b) > ext`` for a hull row —
  no region of the group can then hold it —, else its region tree is entered
  at ``group_root[g]``;
- **region leaves** ``l``: entries ``leaf_offsets[l]:leaf_offsets[l+1]``, each
  a candidate region ``entry_region[e]`` (ascending, i.e. in layer order) and
  a row mask ``entry_mask[e]`` of ``mask_bits`` (``W``) bits: bit ``k < W - 1``
  set means row ``k`` of the region must be tested, bit ``W - 1`` set that every
  row ``k >= W - 1`` must be (rows implied by the leaf cell are cleared; a region's
  rows are ordered so that the tested ones come first, :func:`.build._entry_masks`).  The first entry whose tested rows all hold wins.  No
  winner in any group of the group leaf means "outside" (-1).

Coordinates: every table is in the tree's ``frame`` (:mod:`pwactl.locate.frame`),
``z = (x - centre) / scale``, the regions' rows unit-norm there; a state is
mapped to ``z`` once, on entry.  Point test: a row ``s (a_h z - b_h) <= 0`` holds
when ``s (a_h z - b_h) <= tol`` with ``tol = CONTAIN_TOL`` — the sequential
first-hit test of :func:`pwactl.law.point_location.locate_sequential` on the
regions in ``z``, so the tree returns what that search returns (the proof is in
:mod:`pwactl.locate.tree_builder`, :mod:`pwactl.locate.group_tree`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .frame import LocateFrame
from .hyperplanes import HyperplanePool

__all__ = ["SearchTree", "TreeStats"]


@dataclass(frozen=True)
class TreeStats:
    """Size and cost figures of a :class:`SearchTree`.

    Attributes
    ----------
    regions, hyperplanes, groups, nodes, entries, entry_rows : int
        ``nodes`` counts the internal nodes of both levels.
    group_leaves, group_entries : int
        Stored leaves of the group tree and the group references they hold.
    leaves : int
        Stored region leaves (identical leaves are stored once).
    depth : int
        Longest path: group-tree depth plus the deepest region tree of its groups.
    worst_evaluations : int
        Max over group leaves of the depth plus, for each of its groups, the
        worst region-tree path with all residual rows of all its entries
        (hyperplane evaluations, the final region checks included; the
        ``2 n`` box comparisons are not counted) — off the bands; a state in
        a hyperplane's band costs a sequential search (``band_fallback_rows``).
    mean_evaluations : float
        The same averaged over the group leaves (unweighted).
    empty_leaves : int
        Leaves with no candidate (cells outside every region).
    max_entries : int
        Most candidates in one leaf.
    band_fallback_rows : int
        Rows of all regions: the worst case of the sequential search that
        answers states in a band.
    """

    regions: int
    hyperplanes: int
    groups: int
    nodes: int
    group_leaves: int
    group_entries: int
    leaves: int
    entries: int
    entry_rows: int
    depth: int
    worst_evaluations: int
    mean_evaluations: float
    empty_leaves: int
    max_entries: int
    band_fallback_rows: int

    def as_dict(self):
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class SearchTree:
    """Point location structure for one :class:`~pwactl.law.table.PiecewiseAffineLaw`.

    Built by :func:`pwactl.locate.build_search_tree`; see the module docstring
    for the layout.  ``build_info`` holds the construction time and LP count.
    """

    pool: HyperplanePool
    tol: float
    box_lo: np.ndarray
    box_hi: np.ndarray
    node_plane: np.ndarray
    node_band: np.ndarray
    node_child: np.ndarray
    root: int
    group_leaf_offsets: np.ndarray
    group_entry: np.ndarray
    group_root: np.ndarray
    group_lo: np.ndarray
    group_hi: np.ndarray
    group_offsets: np.ndarray
    group_hull_offsets: np.ndarray
    group_hull_ref: np.ndarray
    group_hull_ext: np.ndarray
    leaf_offsets: np.ndarray
    entry_region: np.ndarray
    entry_mask: np.ndarray
    mask_bits: int = 64
    build_info: dict = field(default_factory=dict)
    frame: LocateFrame | None = None

    def to_z(self, X):
        """States in the tree's coordinates (its tables are in ``z``; ``frame`` None: ``x``)."""
        if self.frame is None:
            return np.ascontiguousarray(np.atleast_2d(np.asarray(X, dtype=np.float64)))
        return self.frame.to_z(X)

    @property
    def dim(self) -> int:
        return self.box_lo.size

    def entry_rows(self, e):
        """Pool references of the rows entry ``e`` tests (in the region's row order)."""
        r = int(self.entry_region[e])
        refs = self.pool.refs[self.pool.offsets[r]:self.pool.offsets[r + 1]]
        top = self.mask_bits - 1
        k = np.minimum(np.arange(refs.size), top).astype(np.uint64)
        # in uint64 throughout: a mask with bit 63 set is no int64
        bits = (np.uint64(self.entry_mask[e]) >> k) & np.uint64(1)
        return refs[bits == 1]

    def _entry_row_lists(self):
        """``(offsets (E + 1,), refs)``: every entry's tested rows as pool references, CSR
        (what its mask selects; the compiled search reads them instead of the masks)."""
        lists = [self.entry_rows(e) for e in range(self.entry_region.size)]
        off = np.concatenate([[0], np.cumsum([r.size for r in lists])]).astype(np.int64)
        refs = np.concatenate(lists + [np.zeros(1, np.int64)]).astype(np.int64)
        return off, refs

    # -- queries ------------------------------------------------------------------
    def kernel_arrays(self):
        """Contiguous typed arrays for :mod:`pwactl.locate.tree_kernel` (built once)."""
        cache = self.build_info.get("_kernel")
        if cache is None:
            def arr(v, dtype, empty):
                v = np.asarray(v)
                return np.ascontiguousarray(v if v.size else np.zeros(empty), dtype=dtype)

            n = self.dim
            f8, i8 = np.float64, np.int64
            has = self.node_plane.size > 0
            cache = {"lo": arr(self.box_lo, f8, n), "hi": arr(self.box_hi, f8, n),
                     "na": arr(self.pool.a[self.node_plane] if has else [], f8, (1, n)),
                     "nb": arr(self.pool.b[self.node_plane] if has else [], f8, 1),
                     "nband": arr(self.node_band, f8, 1),
                     "child": arr(self.node_child, i8, (1, 2)),
                     "gloff": arr(self.group_leaf_offsets, i8, 1),
                     "gent": arr(self.group_entry, i8, 1),
                     "groot": arr(self.group_root, i8, 1),
                     "glo": arr(self.group_lo, f8, (1, n)), "ghi": arr(self.group_hi, f8, (1, n)),
                     "ghoff": arr(self.group_hull_offsets, i8, 1),
                     "ghref": arr(self.group_hull_ref, i8, 1),
                     "ghext": arr(self.group_hull_ext, f8, 1),
                     "loff": arr(self.leaf_offsets, i8, 1),
                     "ereg": arr(self.entry_region, i8, 1),
                     **dict(zip(("erows_off", "erows"), self._entry_row_lists())),
                     "pa": arr(self.pool.a, f8, (1, n)), "pb": arr(self.pool.b, f8, 1),
                     "refs": arr(self.pool.refs, i8, 1), "roff": arr(self.pool.offsets, i8, 1)}
            # the entries' rows oriented and contiguous: a leaf's test reads them in order
            # instead of through the hyperplane table (bitwise the same values: negation is exact)
            er = cache["erows"]
            sgn = np.where(er % 2 == 1, -1.0, 1.0)
            cache["ea"] = np.ascontiguousarray(sgn[:, None] * cache["pa"][er // 2]) if er.size \
                else np.zeros((1, n))
            cache["eb"] = np.ascontiguousarray(sgn * cache["pb"][er // 2]) if er.size else np.zeros(1)
            self.build_info["_kernel"] = cache
        return cache

    def locate(self, X):
        """Region per point (``-1`` outside): tree descent and leaf checks, the sequential
        search for points in a splitting hyperplane's band; (N,) int64.  Compiled (numba)."""
        return self.locate_scaled(self.to_z(X))

    def locate_scaled(self, Z):
        """:meth:`locate` for states already in the tree's coordinates (``to_z``)."""
        from .tree_kernel import locate_tree

        return locate_tree(self, Z)[0]

    def in_band(self, X):
        """True for the points the tree hands to the sequential search (in the band of
        a hyperplane on their path): (N,) bool."""
        from .tree_kernel import locate_tree

        return locate_tree(self, self.to_z(X))[1]

    def evaluation_counts(self, X):
        """Hyperplane evaluations per point the C code performs: tree tests, then the
        rows tested in the region leaves of the group leaf's groups (stopping at a
        region's first failing row and at the first region that holds), or the
        sequential search's rows for a point in a band; 0 outside the box."""
        X = self.to_z(X)
        counts = np.zeros(X.shape[0], dtype=np.int64)
        R = self.pool.offsets.size - 1

        def holds(x, refs):
            c = 0
            for ref in refs:
                c += 1
                a, bb = self.pool.row(ref)
                if not (a @ x - bb <= self.tol):
                    return False, c
            return True, c

        def descend(x, code):
            c = 0
            while code >= 0:
                h = self.node_plane[code]
                v = self.pool.a[h] @ x - self.pool.b[h]
                c += 1
                if abs(v) <= self.node_band[code]:
                    return None, c
                code = int(self.node_child[code, int(v > 0)])
            return -code - 1, c

        def sequential(x):
            c = 0
            for r in range(R):
                ok, k = holds(x, self.pool.refs[self.pool.offsets[r]:self.pool.offsets[r + 1]])
                c += k
                if ok:
                    break
            return c

        inbox = np.all((X >= self.box_lo) & (X <= self.box_hi), axis=1)
        for i in np.flatnonzero(inbox):
            x = X[i]
            gl, c = descend(x, self.root)
            if gl is None:
                counts[i] = c + sequential(x)
                continue
            done = False
            for g in self.group_entry[self.group_leaf_offsets[gl]:self.group_leaf_offsets[gl + 1]]:
                if not np.all((x >= self.group_lo[g]) & (x <= self.group_hi[g])):
                    continue
                out = False
                for q in range(self.group_hull_offsets[g], self.group_hull_offsets[g + 1]):
                    a, bb = self.pool.row(self.group_hull_ref[q])
                    c += 1
                    if a @ x - bb > self.group_hull_ext[q]:
                        out = True
                        break
                if out:
                    continue
                leaf, k = descend(x, int(self.group_root[g]))
                c += k
                if leaf is None:
                    c += sequential(x)
                    break
                for e in range(self.leaf_offsets[leaf], self.leaf_offsets[leaf + 1]):
                    ok, k = holds(x, self.entry_rows(e))
                    c += k
                    if ok:
                        done = True
                        break
                if done:
                    break
            counts[i] = c
        return counts

    # -- statistics ---------------------------------------------------------------
    def _subtree(self, code):
        """``[(leaf, depth)]`` of the subtree at ``code``."""
        out, stack = [], [(int(code), 0)]
        while stack:
            c, d = stack.pop()
            if c < 0:
                out.append((-c - 1, d))
            else:
                stack.append((int(self.node_child[c, 0]), d + 1))
                stack.append((int(self.node_child[c, 1]), d + 1))
        return out

    def stats(self) -> TreeStats:
        rows_per_entry = np.array([self.entry_rows(e).size for e in range(self.entry_region.size)],
                                  dtype=np.int64)
        csum = np.concatenate([[0], np.cumsum(rows_per_entry)]).astype(np.int64)
        leaf_rows = csum[self.leaf_offsets[1:]] - csum[self.leaf_offsets[:-1]]
        G = self.group_root.size
        g_worst = np.zeros(G, dtype=np.int64)
        g_depth = np.zeros(G, dtype=np.int64)
        for g in range(G):
            sub = self._subtree(self.group_root[g])
            g_worst[g] = max(d + leaf_rows[l] for l, d in sub) \
                + self.group_hull_offsets[g + 1] - self.group_hull_offsets[g]
            g_depth[g] = max(d for _, d in sub)
        top = self._subtree(self.root)
        totals, depths = [], []
        for l, d in top:
            gs = self.group_entry[self.group_leaf_offsets[l]:self.group_leaf_offsets[l + 1]]
            totals.append(d + int(g_worst[gs].sum()))
            depths.append(d + int(g_depth[gs].max(initial=0)))
        totals = np.array(totals)
        n_entries = np.diff(self.leaf_offsets)
        return TreeStats(regions=int(self.pool.offsets.size - 1), hyperplanes=int(self.pool.count),
                         groups=int(G), nodes=int(self.node_plane.size),
                         group_leaves=int(self.group_leaf_offsets.size - 1),
                         group_entries=int(self.group_entry.size),
                         leaves=int(n_entries.size), entries=int(self.entry_region.size),
                         entry_rows=int(rows_per_entry.sum()), depth=int(max(depths)),
                         worst_evaluations=int(totals.max(initial=0)),
                         mean_evaluations=float(totals.mean()) if totals.size else 0.0,
                         empty_leaves=int(np.count_nonzero(n_entries == 0)),
                         max_entries=int(n_entries.max(initial=0)),
                         band_fallback_rows=int(self.pool.refs.size))
