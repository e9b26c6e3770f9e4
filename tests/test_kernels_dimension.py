"""The compiled kernels in any state dimension: their coordinate loops run to a constant
(``UNROLL``) and then on, so dimensions below, at and above it are checked against
independent references (a Python loop summing in the documented order; first hit)."""

import numpy as np
import pytest

from pwactl.export.synthetic import grid_law, law_from_regions
from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.geometry.tolerances import CONTAIN_TOL
from pwactl.law.clip_kernel import UNROLL, law_kernel
from pwactl.law.table import InputBounds, PiecewiseAffineLaw
from pwactl.locate import build_search_tree

DIMENSIONS = (1, 3, UNROLL, UNROLL + 3)
#: The tree's cells are vertex sets (2^n corners at the root): one dimension past UNROLL
TREE_DIMENSIONS = (1, 3, UNROLL, UNROLL + 1)


def _clipped_law(n, rng, regions=6, per_region=7):
    """Random boxes with a random gain and random lower/upper bounds (user units)."""
    polys = [Polytope.from_box(-np.ones(n) - k, np.ones(n) + k) for k in range(regions)]
    K = regions * per_region
    bounds = InputBounds(F=rng.standard_normal((K, n)), G=rng.standard_normal(K),
                         side=np.where(rng.random(K) < 0.5, -1, 1).astype(np.int8),
                         offsets=np.arange(regions + 1, dtype=np.int64) * per_region)
    zeros = np.zeros(regions, dtype=np.int64)
    return PiecewiseAffineLaw(phase="p", regions=PolytopeStack.from_list(polys),
                              F=rng.standard_normal((regions, 1, n)),
                              G=rng.standard_normal((regions, 1)), layer=zeros + 1,
                              mode=zeros, piece=np.arange(regions), successor=zeros - 1,
                              bounds=bounds)


def _reference_input(law, r, x):
    """The clipped law at one state, each affine value summed as G, then F_j x_j."""
    def affine(F, G):
        v = G
        for j in range(x.size):
            v += F[j] * x[j]
        return v

    u = affine(law.F[r, 0], law.G[r, 0])
    F, G, side = law.bounds.rows_of(r)
    lo = max([affine(F[k], G[k]) for k in range(side.size) if side[k] < 0], default=-np.inf)
    hi = min([affine(F[k], G[k]) for k in range(side.size) if side[k] > 0], default=np.inf)
    return min(max(u, lo), hi)


@pytest.mark.parametrize("n", DIMENSIONS)
def test_law_kernel_sums_in_order_in_every_dimension(n):
    rng = np.random.default_rng(n)
    law = _clipped_law(n, rng)
    X = rng.standard_normal((400, n))
    region = rng.integers(0, len(law), X.shape[0])
    got = law_kernel(law, region, X)
    ref = np.array([_reference_input(law, r, x) for r, x in zip(region, X)])
    assert np.array_equal(got[:, 0], ref)  # bitwise: the same operations in the same order


def _boxes_law(n, rng):
    """Nested boxes (layers 1-3) and one off-centre box, in first-hit order."""
    polys = [Polytope.from_box(np.full(n, -k - 1.0), np.full(n, k + 1.0)) for k in range(3)]
    polys.append(Polytope.from_box(np.full(n, 0.5), np.full(n, 2.5)))
    return law_from_regions(polys, [1, 2, 3, 1], 1, rng)


@pytest.mark.parametrize("n", TREE_DIMENSIONS)
def test_tree_kernel_equals_the_first_hit_in_every_dimension(n):
    rng = np.random.default_rng(10 + n)
    if n <= 3:
        law = grid_law(np.zeros(n), np.ones(n), 3, rng=rng, hole_fraction=0.2, overlap_cells=1)
        X = rng.uniform(-0.2, 1.2, (3000, n))
    else:
        law = _boxes_law(n, rng)
        X = rng.uniform(-3.5, 3.5, (3000, n)) * rng.random((3000, 1))
    tree = build_search_tree(law)
    ref = np.full(X.shape[0], -1)
    for r in range(len(law) - 1, -1, -1):  # the lowest index written last wins
        ref[law.regions[r].contains_points(X, CONTAIN_TOL)] = r
    assert (ref >= 0).any() and (ref == -1).any()
    assert np.array_equal(tree.locate(X), ref)
