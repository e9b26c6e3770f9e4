"""Building the two-level point-location tree of a law (:func:`build_search_tree`).

The construction is described in :mod:`pwactl.locate.tree_builder` (region
trees: vertex classification, cells, trimming, exactness) and
:mod:`pwactl.locate.group_tree` (the group tree above them).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from pwactl.geometry.lp import lp_counts
from pwactl.geometry.tolerances import CONTAIN_TOL

from .frame import LocateFrame
from .group_tree import GroupBuilder, region_groups
from .search_tree import SearchTree
from .tree_builder import _Builder

__all__ = ["build_search_tree", "LEAF_ROWS", "CLIPPED_LEAF_ROWS", "CLIPPED_SPLIT_GAIN",
           "CLIPPED_MAX_MUST", "MASK_WIDTHS", "MASK_SLACK"]

#: Default ``leaf_rows`` of a region law's tree (regions partition each piece).
LEAF_ROWS = 24
#: Default ``leaf_rows`` of a clipped law's tree (``law.bounds``: one region per piece).
#: Its regions are whole pieces, nested across layers, so small leaves multiply the
#: candidate entries: powertrain contact phase, 71 pieces: 16 555 nodes, 1.5 MB of C
#: tables and ~150 s to build at 24; 220 nodes, 0.2 MB and ~10 s at 256, with the C
#: worst case per state inside K_N still under 1 us (docs/online.md).
CLIPPED_LEAF_ROWS = 256
#: A clipped law's tree splits a cell by the trimmed cost only when the worst child tests at
#: most this fraction of the cell's rows.  A piece's rows that cross the cell stay open in
#: both children, so "any decrease" (region laws: 1.0) crept to ``max_depth`` on the
#: powertrain's many-row pieces (contact: 14 595 nodes, 641 s).
CLIPPED_SPLIT_GAIN = 0.8
#: A clipped law's node forces at most this many of its first candidate's open rows into
#: the planes it scores (region laws: all of them).  With pieces of up to 725 rows every
#: forced plane cost two trims of the cell at every node.
CLIPPED_MAX_MUST = 4
#: Widths (bits) a leaf entry's row mask may take: the narrowest one whose rows tested
#: over all entries stay within ``1 + MASK_SLACK`` times those of the widest is used.
MASK_WIDTHS = (8, 16, 32, 64)
MASK_SLACK = 0.05


def _float32_up(v):
    """``v`` rounded up to float32 (as float64): the bands are stored as float in the C, and a
    wider band only hands more states to the sequential search, which answers them exactly."""
    v = np.asarray(v, dtype=np.float64)
    f = v.astype(np.float32)
    f = np.where(f.astype(np.float64) < v, np.nextafter(f, np.float32(np.inf)), f)
    return f.astype(np.float64)


def _entry_masks(pool, leaves, first_rows=None):
    """``(pool, entry_region, entry_mask, leaf_offsets, mask_bits)`` of the region leaves.

    Each region's rows are reordered by how many entries test them (most first; the pool's
    hyperplanes are unchanged, only the order of a region's references), so the rows a
    leaf must test gather in the low bits; ``first_rows`` (per region, positions in its
    rows) go before them (a clipped law: the rows that end most failing tests).  A mask of ``W`` bits then says: bit ``k < W - 1``
    set, test row ``k``; bit ``W - 1`` set, test every row ``k >= W - 1`` (set when any of
    them is open).  The narrowest width of :data:`MASK_WIDTHS` whose tested rows stay
    within ``MASK_SLACK`` of the 64-bit ones is chosen (else the widest): the masks dominated the tables
    (powertrain approach, 57 545 entries: 460 kB as 64-bit words)."""
    R = pool.offsets.size - 1
    nrows = np.diff(pool.offsets)
    used = [np.zeros(int(k), dtype=np.int64) for k in nrows]
    for entries in leaves:
        for i, keep in entries:
            used[i] += np.asarray(keep, dtype=bool)
    perm = [np.argsort(-u, kind="stable") for u in used]
    if first_rows is not None:  # these rows first (they end most failing tests), then by use
        perm = [np.concatenate([f, p[~np.isin(p, f)]]) if f.size else p
                for f, p in zip(first_rows, perm)]
    refs = np.concatenate([pool.refs[pool.offsets[r]:pool.offsets[r + 1]][perm[r]]
                           for r in range(R)] + [np.zeros(0, np.int64)]).astype(np.int64)
    region, leaf_offsets, opened = [], [0], []
    for entries in leaves:
        for i, keep in entries:
            region.append(i)
            opened.append(np.asarray(keep, dtype=bool)[perm[i]])
        leaf_offsets.append(len(region))

    def tested(w):  # rows the entries test with masks of w bits
        return sum(int(o[:w - 1].sum()) + (o.size - (w - 1) if o[w - 1:].any() else 0)
                   for o in opened)

    rows_by_width = {w: tested(w) for w in sorted(set(MASK_WIDTHS) | {64})}
    width = next((w for w in MASK_WIDTHS if rows_by_width[w] <= (1.0 + MASK_SLACK)
                  * rows_by_width[64]), MASK_WIDTHS[-1])
    masks = np.zeros(len(opened), dtype=np.uint64)
    for e, o in enumerate(opened):
        bits = np.flatnonzero(o[:width - 1]).tolist() + ([width - 1] if o[width - 1:].any() else [])
        masks[e] = np.uint64(sum(1 << k for k in bits))
    return (replace(pool, refs=refs), np.array(region, dtype=np.int64), masks,
            np.array(leaf_offsets, dtype=np.int64), int(width), rows_by_width)


def build_search_tree(regions, tol=CONTAIN_TOL, max_candidates=64, max_depth=60, leaf_rows=None,
                      trim_size=40, seed=0, boxes=None, frame=None, split_gain=None,
                      max_must=None) -> SearchTree:
    """Build the point-location tree for the regions of a law.

    Parameters
    ----------
    regions : PolytopeStack or PiecewiseAffineLaw
        Regions in first-hit order (a law's regions are ordered by layer).
    tol : float
        Point tolerance: ``x`` is in region ``r`` when ``A_r z <= b_r + tol`` with the
        region's rows made unit-norm in the frame's coordinates ``z`` (default
        ``CONTAIN_TOL``).
    max_candidates : int
        Splitting hyperplanes scored per node (a seeded sample of the facets).
    max_depth : int
        Bound on the depth.
    leaf_rows : int, optional
        Stop splitting when the leaf's region checks need at most this many row
        evaluations (all candidates' rows still tested, after trimming).  Default
        ``CLIPPED_LEAF_ROWS`` for a clipped law (a law with ``bounds``), else ``LEAF_ROWS``.
    trim_size : int
        Trim the candidate list on the node's cell (see
        :mod:`pwactl.locate.tree_builder`) at nodes with at most this many candidates
        (and wherever no split helps).
    seed : int
        Seed of the candidate sampling (the tree is deterministic).
    boxes : tuple of arrays, optional
        Per-region bounding boxes ``(lo, hi)``, shape (R, n) each (as stored in a
        result file); only their overall extent is used, to scale coordinates.
    split_gain : float, optional
        A split scored by the trimmed cost is taken only when its worst child tests at
        most this fraction of the node's rows (sample-weighted cost aside).  Default
        ``CLIPPED_SPLIT_GAIN`` for a clipped law, else 1.0 (any decrease).
    max_must : int, optional
        At most this many of the first candidate's open rows are forced into the scored
        planes and the shortlist of a node.  Default ``CLIPPED_MAX_MUST`` for a clipped law,
        else unlimited.
    frame : LocateFrame, optional
        The coordinates containment is tested in (:mod:`pwactl.locate.frame`; the
        controller passes the problem's scaled coordinates); default the identity.
        The tree is built and descended in ``z = (x - centre) / scale``.

    Returns
    -------
    SearchTree
        ``build_info`` has ``seconds``, ``lps`` (Chebyshev LPs), ``trimmed_cells``
        and the options.

    Raises
    ------
    pwactl.geometry.errors.GeometryError
        If a region is unbounded.
    """
    clipped = getattr(regions, "bounds", None) is not None
    if leaf_rows is None:
        leaf_rows = CLIPPED_LEAF_ROWS if clipped else LEAF_ROWS
    stack = getattr(regions, "regions", regions)
    frame = LocateFrame.identity(stack.dim) if frame is None else frame
    stack = frame.stack(stack)
    if boxes is not None:
        boxes = frame.boxes(*boxes)
    t0 = time.perf_counter()
    lp0 = sum(lp_counts().values())
    if split_gain is None:
        split_gain = CLIPPED_SPLIT_GAIN if clipped else 1.0
    if max_must is None:
        max_must = CLIPPED_MAX_MUST if clipped else None
    b = _Builder(stack, tol, max_candidates, max_depth, leaf_rows, trim_size, seed, boxes,
                 split_gain, max_must)
    starts = region_groups(regions if hasattr(regions, "regions") else None, b.alive)
    G = starts.size - 1
    gb = GroupBuilder(b, starts)
    group_root = np.zeros(G, dtype=np.int64)
    group_lo = np.full((G, b.n), np.inf)
    group_hi = np.full((G, b.n), -np.inf)
    for g in range(G):   # the region trees first: the group tree's nodes follow theirs
        group_lo[g], group_hi[g] = gb.group_box(g)
        group_root[g] = b.build(gb.live[g], group_lo[g], group_hi[g])
    root = gb.build(np.flatnonzero(gb.alive).astype(np.int64), b.box[0], b.box[1])
    hulls = [gb.hull_rows(g) for g in range(G)]
    group_hull_offsets = np.concatenate([[0], np.cumsum([h[0].size for h in hulls])]).astype(np.int64)
    group_hull_ref = np.concatenate([h[0] for h in hulls] + [np.zeros(0, np.int64)])
    group_hull_ext = np.concatenate([h[1] for h in hulls] + [np.zeros(0)])
    group_leaf_offsets = np.concatenate([[0], np.cumsum([len(l) for l in gb.leaves])])
    group_entry = np.array([g for l in gb.leaves for g in l], dtype=np.int64)
    # a clipped law's regions (whole pieces, nested across layers) test first the rows
    # that reject most states of later regions
    first_rows = ([gb.rejecting_rows(r, hull=hulls[r]) for r in range(len(b.alive))]
                  if clipped else None)  # (a clipped law: one group per region)
    pool, entry_region, entry_mask, leaf_offsets, mask_bits, rows_by_width = _entry_masks(
        b.pool, b.leaves, first_rows)
    i64 = np.int64
    info = {"seconds": time.perf_counter() - t0, "lps": sum(lp_counts().values()) - lp0,
            "trimmed_cells": b.trims + gb.trims, "groups": G, "max_candidates": max_candidates,
            "seed": seed, "leaf_rows": leaf_rows, "trim_size": trim_size,
            "split_gain": split_gain, "max_must": max_must,
            "dropped_empty_regions": int(np.count_nonzero(~b.alive)),
            "mask_bits": mask_bits, "entry_rows_by_mask_bits": rows_by_width}
    return SearchTree(pool=pool, tol=float(tol), box_lo=b.box[0], box_hi=b.box[1],
                      node_plane=np.array(b.node_plane, dtype=i64),
                      node_band=_float32_up(b.band[np.array(b.node_plane, dtype=i64)]),
                      node_child=np.array(b.node_child, dtype=i64).reshape(-1, 2),
                      root=int(root), group_leaf_offsets=group_leaf_offsets.astype(i64),
                      group_entry=group_entry, group_root=group_root, group_lo=group_lo,
                      group_hi=group_hi, group_offsets=starts,
                      group_hull_offsets=group_hull_offsets, group_hull_ref=group_hull_ref,
                      group_hull_ext=group_hull_ext,
                      leaf_offsets=np.array(leaf_offsets, dtype=i64),
                      entry_region=entry_region,
                      entry_mask=entry_mask, mask_bits=mask_bits, build_info=info,
                      frame=frame)
