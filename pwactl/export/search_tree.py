"""The binary search tree for on-line point location (data and queries).

Structure (all flat arrays, exactly what the C exporter writes out):

- a root **box** ``[box_lo, box_hi]`` enclosing every region (expanded by the
  point tolerance): a state outside it is outside the controllable set;
- **internal nodes** ``k``: hyperplane ``pool.a[node_plane[k]] x <= pool.b[...]``
  sends the state to ``node_child[k, 0]`` (left, "<=") else ``node_child[k, 1]``;
  a child code ``c >= 0`` is a node, ``c < 0`` is leaf ``-c - 1``;
- **leaves** ``l``: entries ``leaf_offsets[l]:leaf_offsets[l+1]``, each a
  candidate region ``entry_region[e]`` (ascending, i.e. in layer order) and a
  row mask ``entry_mask[e]``: bit ``k`` set means row ``k`` of the region
  must be tested (rows implied by the leaf cell are cleared; rows ``k >= 64``
  are always tested).  The first entry whose tested rows all hold wins; no
  winner means "outside" (-1).

Point test: a row ``s (a_h x - b_h) <= 0`` holds when ``s (a_h x - b_h) <= tol``
with ``tol = CONTAIN_TOL`` — the same test as
:meth:`pwactl.geometry.polytope.Polytope.contains_points`, so the tree returns
what a sequential first-hit search over all regions returns, except possibly
within ``2 MIN_RADIUS`` of a splitting hyperplane on the state's path
(:meth:`SearchTree.path_clearance`; the precise statement is in
:mod:`pwactl.export.tree_builder`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .hyperplanes import HyperplanePool

__all__ = ["SearchTree", "TreeStats"]


@dataclass(frozen=True)
class TreeStats:
    """Size and cost figures of a :class:`SearchTree`.

    Attributes
    ----------
    regions, hyperplanes, nodes, leaves, entries, entry_rows : int
    depth : int
        Longest root-to-leaf path (hyperplane tests).
    worst_evaluations : int
        Max over leaves of depth + all residual rows of all its entries
        (hyperplane evaluations, the final region checks included; the
        ``2 n`` box comparisons are not counted).
    mean_evaluations : float
        The same averaged over the leaves (unweighted).
    empty_leaves : int
        Leaves with no candidate (cells outside every region).
    max_entries : int
        Most candidates in one leaf.
    """

    regions: int
    hyperplanes: int
    nodes: int
    leaves: int
    entries: int
    entry_rows: int
    depth: int
    worst_evaluations: int
    mean_evaluations: float
    empty_leaves: int
    max_entries: int

    def as_dict(self):
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class SearchTree:
    """Point location structure for one :class:`~pwactl.law.table.PiecewiseAffineLaw`.

    Built by :func:`pwactl.export.tree_builder.build_search_tree`; see the
    module docstring for the layout.  ``build_info`` holds the construction
    time and LP count.
    """

    pool: HyperplanePool
    tol: float
    box_lo: np.ndarray
    box_hi: np.ndarray
    node_plane: np.ndarray
    node_child: np.ndarray
    root: int
    leaf_offsets: np.ndarray
    entry_region: np.ndarray
    entry_mask: np.ndarray
    build_info: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        return self.box_lo.size

    def entry_rows(self, e):
        """Pool references of the rows entry ``e`` tests (in the region's row order)."""
        r = int(self.entry_region[e])
        refs = self.pool.refs[self.pool.offsets[r]:self.pool.offsets[r + 1]]
        k = np.arange(refs.size)
        bits = (int(self.entry_mask[e]) >> np.minimum(k, 63)) & 1
        return refs[(k >= 64) | (bits == 1)]

    # -- queries ------------------------------------------------------------------
    def _descend(self, X):
        """Walk every point of ``X`` down the tree.

        Returns ``(code, inbox, clear)``: the final node code per point (a leaf is
        ``-(leaf + 1)``), whether the point lies in the root box, and the smallest
        distance to a splitting hyperplane on its path (``inf`` if none)."""
        inbox = np.all((X >= self.box_lo) & (X <= self.box_hi), axis=1)
        code = np.full(X.shape[0], self.root, dtype=np.int64)
        clear = np.full(X.shape[0], np.inf)
        active = inbox & (code >= 0)
        while np.any(active):
            idx = np.flatnonzero(active)
            node = code[idx]
            h = self.node_plane[node]
            s = np.einsum("ij,ij->i", X[idx], self.pool.a[h]) - self.pool.b[h]
            clear[idx] = np.minimum(clear[idx], np.abs(s))
            code[idx] = self.node_child[node, (s > 0).astype(np.int64)]
            active[idx] = code[idx] >= 0
        return code, inbox, clear

    def leaf_of(self, X):
        """Leaf index per point (``-1`` for points outside the root box): (N,) int64."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        code, inbox, _ = self._descend(X)
        leaf = -code - 1
        leaf[~inbox] = -1
        return leaf

    def path_clearance(self, X):
        """Distance of each point to the nearest splitting hyperplane on its path
        (``inf`` outside the root box or for a single-leaf tree): (N,)."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        return self._descend(X)[2]

    def locate(self, X):
        """Region per point by tree descent and leaf checks; ``-1`` outside. (N,) int64."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        leaf = self.leaf_of(X)
        region = np.full(X.shape[0], -1, dtype=np.int64)
        pending = np.flatnonzero(leaf >= 0)
        pos = np.zeros(X.shape[0], dtype=np.int64)  # entry position within the leaf
        while pending.size:
            e = self.leaf_offsets[leaf[pending]] + pos[pending]
            alive = e < self.leaf_offsets[leaf[pending] + 1]
            pending, e = pending[alive], e[alive]
            if not pending.size:
                break
            hit = np.ones(pending.size, dtype=bool)
            reg = self.entry_region[e]
            start, stop = self.pool.offsets[reg], self.pool.offsets[reg + 1]
            mask = self.entry_mask[e].astype(np.uint64)
            for k in range(int((stop - start).max(initial=0))):
                has = start + k < stop
                if k < 64:
                    has &= ((mask >> np.uint64(k)) & np.uint64(1)) == 1
                refs = self.pool.refs[np.where(has, start + k, 0)]
                h, sgn = refs // 2, np.where(refs % 2 == 1, -1.0, 1.0)
                s = sgn * (np.einsum("ij,ij->i", X[pending], self.pool.a[h]) - self.pool.b[h])
                hit &= ~has | (s <= self.tol)
            region[pending[hit]] = self.entry_region[e[hit]]
            pending = pending[~hit]
            pos[pending] += 1
        return region

    def evaluation_counts(self, X):
        """Hyperplane evaluations per point the C code performs (tree tests plus
        rows tested in the leaf, stopping at the first failing row); 0 outside the box."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        leaf = self.leaf_of(X)
        depth = self._leaf_depths()
        counts = np.zeros(X.shape[0], dtype=np.int64)
        for i in np.flatnonzero(leaf >= 0):
            x = X[i]
            c = int(depth[leaf[i]])
            for e in range(self.leaf_offsets[leaf[i]], self.leaf_offsets[leaf[i] + 1]):
                ok = True
                for ref in self.entry_rows(e):
                    c += 1
                    a, bb = self.pool.row(ref)
                    if a @ x - bb > self.tol:
                        ok = False
                        break
                if ok:
                    break
            counts[i] = c
        return counts

    # -- statistics ---------------------------------------------------------------
    def _leaf_depths(self):
        L = self.leaf_offsets.size - 1
        depth = np.zeros(L, dtype=np.int64)
        stack = [(self.root, 0)]
        while stack:
            c, d = stack.pop()
            if c < 0:
                depth[-c - 1] = d
            else:
                stack.append((int(self.node_child[c, 0]), d + 1))
                stack.append((int(self.node_child[c, 1]), d + 1))
        return depth

    def stats(self) -> TreeStats:
        depth = self._leaf_depths()
        rows_per_entry = np.array([self.entry_rows(e).size for e in range(self.entry_region.size)],
                                  dtype=np.int64)
        L = self.leaf_offsets.size - 1
        per_leaf = np.array([rows_per_entry[self.leaf_offsets[l]:self.leaf_offsets[l + 1]].sum()
                             for l in range(L)], dtype=np.int64)
        total = depth + per_leaf
        n_entries = np.diff(self.leaf_offsets)
        return TreeStats(regions=int(self.pool.offsets.size - 1), hyperplanes=int(self.pool.count),
                         nodes=int(self.node_plane.size), leaves=int(L),
                         entries=int(self.entry_region.size),
                         entry_rows=int(rows_per_entry.sum()),
                         depth=int(depth.max(initial=0)), worst_evaluations=int(total.max(initial=0)),
                         mean_evaluations=float(total.mean()) if L else 0.0,
                         empty_leaves=int(np.count_nonzero(n_entries == 0)),
                         max_entries=int(n_entries.max(initial=0)))
