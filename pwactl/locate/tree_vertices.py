"""Vertex sets that the search-tree construction classifies regions and cells with.

Regions of real laws are thin (the powertrain's are slabs a few 1e-6 wide in
some directions) and their coordinates differ by orders of magnitude, so
vertices are enumerated (qhull) in coordinates scaled to the law's overall
box, ``x = centre + scale * z``.

A region's vertex set must bound a *superset* of its expanded set
``{A x <= b + tol}`` (see :mod:`pwactl.locate.tree_builder`): it is enumerated
on that set padded by at least ``TREE_PAD`` (scaled units) and so that its
Chebyshev radius is at least ``TREE_PAD``; when qhull fails, the corners of the
padded set's bounding box are used instead (a coarser superset).  A tree cell's
vertices are clipped from its parent's (:func:`clip_cell`, one
double-description step); they need no padding: they only trim candidate
lists, with ``TREE_SIDE_SLACK`` absorbing the round-off.
"""

from __future__ import annotations

import itertools

import numpy as np

from pwactl.geometry.errors import GeometryError
from pwactl.geometry.operations import bounding_box, chebyshev_ball
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import TREE_CELL_TOL, TREE_PAD
from pwactl.scaling import centre_scale

__all__ = ["vertex_scaling", "region_vertex_sets", "box_cell", "clip_cell"]

_UNBOUNDED = 1e9  # |z| beyond this (scaled units) means qhull met an unbounded set


def _scaled(A, b, centre, scale):
    """Rows of ``{A x <= b}`` in ``z`` with ``x = centre + scale z``, unit-normalised."""
    As = A * scale
    bs = b - A @ centre
    nrm = np.linalg.norm(As, axis=1)
    nrm = np.where(nrm > 0, nrm, 1.0)
    return As / nrm[:, None], bs / nrm


def vertex_scaling(rows, tol, n, boxes=None):
    """Centre and half-widths of the overall box of the expanded regions (in dimension ``n``;
    0 and 1 without regions).

    ``boxes`` (per-region ``(lo, hi)``) saves the ``2 n`` LPs per region.
    Raises :class:`GeometryError` when a region is unbounded.
    """
    if boxes is not None:
        lo = np.min(np.asarray(boxes[0], dtype=np.float64), axis=0, initial=np.inf)
        hi = np.max(np.asarray(boxes[1], dtype=np.float64), axis=0, initial=-np.inf)
    else:
        lo, hi = np.full(n, np.inf), np.full(n, -np.inf)
        for A, b in rows:
            rlo, rhi = bounding_box(Polytope(A, b + tol, normalise=False))
            if np.all(rlo <= rhi):
                if not (np.all(np.isfinite(rlo)) and np.all(np.isfinite(rhi))):
                    raise GeometryError("search tree: a region is unbounded")
                lo, hi = np.minimum(lo, rlo), np.maximum(hi, rhi)
    if not np.all(lo <= hi):   # no region (or none non-empty): the identity
        return np.zeros(n), np.ones(n)
    return centre_scale(lo, hi)


def _qhull(As, bs, z0):
    from scipy.spatial import HalfspaceIntersection
    from scipy.spatial import QhullError

    try:
        Z = HalfspaceIntersection(np.hstack([As, -bs[:, None]]), z0).intersections
    except (QhullError, ValueError):
        return None
    if Z.size == 0 or not np.all(np.isfinite(Z)):
        return None
    return Z


def _corners(lo, hi):
    """The ``2^n`` corners of the box ``[lo, hi]`` (bit ``j`` of the row index: ``hi_j``)."""
    return np.array(list(itertools.product(*zip(lo, hi))), dtype=np.float64).reshape(-1, len(lo))


def _box_corners(As, bs):
    lo, hi = bounding_box(Polytope(As, bs, normalise=False))
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise GeometryError("search tree: a region is unbounded")
    return _corners(lo, hi)


def region_vertex_sets(rows, tol, centre, scale):
    """Per region, the vertices (physical units) of a padded superset of its expanded
    set, or None when the expanded set is empty (the point test never accepts it)."""
    out = []
    for A, b in rows:
        As, bs = _scaled(A, b + tol, centre, scale)
        z0, r = chebyshev_ball(Polytope(As, bs, normalise=False))
        if not np.isfinite(r):
            raise GeometryError("search tree: a region is unbounded")
        if r < -TREE_PAD:
            out.append(None)
            continue
        pad = max(TREE_PAD, 2 * TREE_PAD - r)
        Z = _qhull(As, bs + pad, z0)
        if Z is None:
            Z = _box_corners(As, bs + pad)
        if np.abs(Z).max() > _UNBOUNDED:
            raise GeometryError("search tree: a region is unbounded")
        out.append(centre + scale * Z)
    return out


def box_cell(lo, hi, centre, scale):
    """Vertices (scaled) and vertex-facet incidence of the box ``[lo, hi]``: the root cell.

    Column ``j`` of the incidence is the face ``x_j = hi_j``, column ``n + j`` the face
    ``x_j = lo_j``."""
    n = lo.size
    zlo, zhi = (lo - centre) / scale, (hi - centre) / scale
    corners = _corners(zlo, zhi)
    upper = np.array(list(itertools.product(*([(False, True)] * n))), dtype=bool).reshape(-1, n)
    return corners, np.hstack([upper, ~upper])


def clip_cell(W, inc, a, beta):
    """Vertices and incidence of ``cell ∩ {a z <= beta}`` from those of the cell (one
    double-description step, scaled coordinates).

    Vertices with ``a z - beta <= TREE_CELL_TOL`` stay; every edge between a dropped
    and a kept vertex contributes its crossing point.  Two vertices span an edge when
    they share at least ``n - 1`` facets and no third vertex lies on all of those
    (the combinatorial adjacency test of the double-description method, exact for
    degenerate cells too).  The new column of the incidence is the plane.  An empty
    result means the clipped cell is empty.
    """
    n = W.shape[1]
    h = W @ a - beta
    keep = h <= TREE_CELL_TOL
    on = np.abs(h) <= TREE_CELL_TOL
    out = h > TREE_CELL_TOL
    inside = h < -TREE_CELL_TOL
    Wk, Ik = W[keep], np.hstack([inc[keep], on[keep, None]])
    if not out.any() or not inside.any():
        return Wk, Ik
    io, ii = np.flatnonzero(out), np.flatnonzero(inside)
    I32 = inc.astype(np.int32)
    common = I32[io] @ I32[ii].T
    po, pi = np.nonzero(common >= n - 1)
    if po.size == 0:
        return Wk, Ik
    vo, vi = io[po], ii[pi]
    C = inc[vo] & inc[vi]                                  # (pairs, facets)
    # vertices lying on every common facet of a pair: exactly the pair itself for an edge
    missing = (1 - I32) @ C.T.astype(np.int32)             # (vertices, pairs)
    edge = np.count_nonzero(missing == 0, axis=0) == 2
    vo, vi, C = vo[edge], vi[edge], C[edge]
    t = h[vo] / (h[vo] - h[vi])
    Wn = W[vo] + t[:, None] * (W[vi] - W[vo])
    In = np.hstack([C, np.ones((vo.size, 1), dtype=bool)])
    return np.vstack([Wk, Wn]), np.vstack([Ik, In])
