"""The facet covering test of verify's coverage check (pwactl.verify.facet_cover):
it may only say "covered" when the union really covers the polytope.  References
are independent: dense random samples of the polytope tested against the pieces."""

import numpy as np
import pytest

from pwactl.geometry.operations import bounding_box, chebyshev_ball, intersect, minimal
from pwactl.geometry.polytope import Polytope
from pwactl.verify.facet_cover import facets_cover


def _boxes(polys):
    bx = [bounding_box(P) for P in polys]
    return np.array([b[0] for b in bx]) - 1e-6, np.array([b[1] for b in bx]) + 1e-6


def _bsp(P, rng, cells):
    """Split ``P`` by random hyperplanes (binary space partition): T-junctions, not
    facet to facet."""
    out = [P]
    while len(out) < cells:
        k = int(rng.integers(len(out)))
        Q = out.pop(k)
        c, r = chebyshev_ball(Q)
        a = rng.standard_normal(P.dim)
        a /= np.linalg.norm(a)
        beta = float(a @ c + rng.uniform(-0.5, 0.5) * r)
        for half in (Polytope(a[None], [beta]), Polytope(-a[None], [-beta])):
            H = minimal(intersect(Q, half))
            if chebyshev_ball(H)[1] > 1e-3:
                out.append(H)
    return out


def _uncovered_fraction(P, pieces, rng, count=20000):
    lo, hi = bounding_box(P)
    Z = rng.uniform(lo, hi, size=(count, P.dim))
    Z = Z[P.contains_points(Z, 0.0)]
    inside = np.zeros(len(Z), dtype=bool)
    for Q in pieces:
        inside |= Q.contains_points(Z, 1e-9)
    return float(np.mean(~inside))


def test_grid_partition_is_covered():
    P = Polytope.from_box([0, 0], [2, 2])
    cells = [Polytope.from_box([i, j], [i + 1, j + 1]) for i in (0, 1) for j in (0, 1)]
    assert facets_cover(P, cells, _boxes(cells))
    assert not facets_cover(P, cells[:3], _boxes(cells[:3]))


@pytest.mark.parametrize("seed", range(6))
def test_bsp_partitions(seed):
    rng = np.random.default_rng(seed)
    dim = 2 + seed % 2
    P = minimal(intersect(Polytope.from_box(-np.ones(dim), np.ones(dim)),
                          Polytope(rng.standard_normal((3, dim)), np.full(3, 0.8))))
    cells = _bsp(P, rng, 8)
    assert _uncovered_fraction(P, cells, rng) == 0.0
    assert facets_cover(P, cells, _boxes(cells))
    for k in range(len(cells)):  # delete any one cell: never "covered"
        rest = cells[:k] + cells[k + 1:]
        assert _uncovered_fraction(P, rest, rng) > 0.0
        assert not facets_cover(P, rest, _boxes(rest))


def test_overlapping_members_and_hole_inside():
    # two overlapping boxes cover P; a third configuration leaves a hole in the middle
    P = Polytope.from_box([0, 0], [3, 1])
    ok = [Polytope.from_box([0, 0], [2, 1]), Polytope.from_box([1, 0], [3, 1])]
    assert facets_cover(P, ok, _boxes(ok))
    ring = [Polytope.from_box([0, 0], [1, 1]), Polytope.from_box([2, 0], [3, 1]),
            Polytope.from_box([1, 0], [2, 0.4]), Polytope.from_box([1, 0.6], [2, 1])]
    assert _uncovered_fraction(P, ring, np.random.default_rng(1)) > 0.0
    assert not facets_cover(P, ring, _boxes(ring))


def test_members_outside_the_piece_do_not_cover_it():
    P = Polytope.from_box([0, 0], [1, 1])
    far = [Polytope.from_box([2, 0], [3, 1])]
    assert not facets_cover(P, far, _boxes(far))
    assert not facets_cover(P, [], (np.zeros((0, 2)), np.zeros((0, 2))))
