"""Synthetic explicit laws with known geometry, for tests and benchmarks of point location.

These are inputs (not reference answers): a test builds a law here and checks
the search tree / exported C code against brute-force evaluation of the same
law.  Two families:

- :func:`grid_law`: an axis-aligned grid partition of a box, optionally with
  holes (cells left out: "outside") and an overlapping coarser layer on top
  (to exercise "lowest layer wins").
- :func:`triangulated_law`: a Kuhn triangulation of a randomly perturbed grid
  (general-position facets shared by neighbours, like an mp-QP partition),
  layered by distance from the centre, with holes and an overlapping coarser
  triangulation as the highest layer.
"""

from __future__ import annotations

from itertools import permutations, product

import numpy as np

from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.law.table import PiecewiseAffineLaw

__all__ = ["law_from_regions", "grid_law", "triangulated_law"]


def law_from_regions(polys, layers, m, rng, phase="synthetic"):
    """A :class:`PiecewiseAffineLaw` on ``polys`` with random affine feedback.

    Regions are sorted by ``layers`` (stable), as the law's contract requires.

    Parameters
    ----------
    polys : list of Polytope
    layers : sequence of int
    m : int
        Number of inputs.
    rng : numpy.random.Generator
    """
    layers = np.asarray(layers, dtype=np.int64)
    order = np.argsort(layers, kind="stable")
    polys = [polys[i] for i in order]
    layers = layers[order]
    R, n = len(polys), polys[0].dim
    F = rng.standard_normal((R, m, n))
    G = rng.standard_normal((R, m))
    zeros = np.zeros(R, dtype=np.int64)
    return PiecewiseAffineLaw(phase=phase, regions=PolytopeStack.from_list(polys), F=F, G=G,
                              layer=layers, mode=zeros.copy(), piece=np.arange(R, dtype=np.int64),
                              successor=zeros - 1)


def grid_law(lo, hi, cells, m=1, rng=None, hole_fraction=0.0, overlap_cells=0, phase="synthetic"):
    """Grid partition of the box ``[lo, hi]`` into ``cells`` boxes per axis (layer 1).

    ``hole_fraction`` of the cells are dropped; with ``overlap_cells > 0`` a
    second, coarser grid (``overlap_cells`` per axis, layer 2) covering the
    whole box is appended: it wins exactly where the fine grid has holes.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    polys, layers = [], []
    for level, k in ((1, cells), (2, overlap_cells)):
        if k <= 0:
            continue
        edges = [np.linspace(lo[j], hi[j], k + 1) for j in range(lo.size)]
        for idx in product(range(k), repeat=lo.size):
            if level == 1 and rng.random() < hole_fraction:
                continue
            clo = np.array([edges[j][i] for j, i in enumerate(idx)])
            chi = np.array([edges[j][i + 1] for j, i in enumerate(idx)])
            polys.append(Polytope.from_box(clo, chi))
            layers.append(level)
    return law_from_regions(polys, layers, m, rng, phase=phase)


def _simplex(V):
    """H-representation (unit rows) of the simplex with vertices ``V`` ((n+1) x n)."""
    n = V.shape[1]
    A, b = [], []
    for i in range(n + 1):
        others = np.delete(V, i, axis=0)
        D = others[1:] - others[0]
        _, _, vt = np.linalg.svd(D)
        a = vt[-1]
        c = a @ others[0]
        if a @ V[i] > c:
            a, c = -a, -c
        A.append(a)
        b.append(c)
    return Polytope(np.array(A), np.array(b))


def _kuhn_simplices(lo, hi, cells, rng, perturb):
    n = lo.size
    shape = (cells + 1,) * n
    step = (hi - lo) / cells
    nodes = lo + np.stack(np.meshgrid(*[np.arange(cells + 1)] * n, indexing="ij"), -1) * step
    inner = np.ones(shape, dtype=bool)
    for j in range(n):
        sl = [slice(None)] * n
        sl[j] = 0
        inner[tuple(sl)] = False
        sl[j] = cells
        inner[tuple(sl)] = False
    nodes = nodes + inner[..., None] * perturb * step * rng.uniform(-1, 1, nodes.shape)
    out = []
    for idx in product(range(cells), repeat=n):
        base = np.array(idx)
        for perm in permutations(range(n)):
            corner = base.copy()
            verts = [nodes[tuple(corner)]]
            for j in perm:
                corner[j] += 1
                verts.append(nodes[tuple(corner)])
            out.append(np.array(verts))
    return out


def triangulated_law(n=4, cells=3, m=1, rng=None, perturb=0.2, layers=4, hole_fraction=0.05,
                     coarse_cells=2, lo=None, hi=None, phase="synthetic"):
    """Kuhn triangulation of a perturbed grid in ``[lo, hi]`` (default ``[-1, 1]^n``).

    ``cells**n * n!`` simplices (1944 for n=4, cells=3), assigned to layers
    ``1..layers`` by the distance of their centroid from the centre;
    ``hole_fraction`` of them dropped; then a coarser (unperturbed) triangulation
    with ``coarse_cells`` per axis is added as layer ``layers + 1``, overlapping
    everything.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    lo = -np.ones(n) if lo is None else np.asarray(lo, dtype=float)
    hi = np.ones(n) if hi is None else np.asarray(hi, dtype=float)
    fine = _kuhn_simplices(lo, hi, cells, rng, perturb)
    centre = 0.5 * (lo + hi)
    scale = 0.5 * (hi - lo)
    dist = np.array([np.max(np.abs(V.mean(axis=0) - centre) / scale) for V in fine])
    band = np.minimum((dist * layers).astype(int) + 1, layers)
    polys, lay = [], []
    for V, k in zip(fine, band):
        if rng.random() < hole_fraction:
            continue
        polys.append(_simplex(V))
        lay.append(int(k))
    if coarse_cells > 0:
        for V in _kuhn_simplices(lo, hi, coarse_cells, rng, 0.0):
            polys.append(_simplex(V))
            lay.append(layers + 1)
    return law_from_regions(polys, lay, m, rng, phase=phase)
