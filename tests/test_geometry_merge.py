"""Merging preserves the union (sampling); convexity detection against constructed cases."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pwactl.geometry.merge import is_convex_union, merge_union
from pwactl.geometry.polytope import Polytope

from strategies import (bounded_polytopes, geometry_settings, grid_cells, margin, polytope_families,
                        qhull_vertices)

TOL = 1e-6


def _union_mask(polys, X, sign):
    if not polys:
        return np.zeros(len(X), dtype=bool)
    return np.any([sign * margin(P, X) > TOL for P in polys], axis=0)


def _same_union(A, B, X):
    inA = _union_mask(A, X, 1)
    inB = _union_mask(B, X, 1)
    outA = ~np.any([margin(P, X) > -TOL for P in A], axis=0) if A else np.ones(len(X), bool)
    outB = ~np.any([margin(P, X) > -TOL for P in B], axis=0) if B else np.ones(len(X), bool)
    return not np.any(inA & outB) and not np.any(inB & outA)


@geometry_settings(80)
@given(grid_cells(), st.integers(0, 2**31))
def test_merge_grid_preserves_union(gc, seed):
    cells, full = gc
    merged = merge_union(cells)
    rng = np.random.default_rng(seed)
    X = rng.uniform(-0.1, 1.1, size=(4000, cells[0].dim))
    assert _same_union(cells, merged, X)
    assert len(merged) <= len(cells)
    if full:  # the whole box: one piece, and the union is convex
        assert len(merged) == 1
        ok, hull = is_convex_union(cells)
        assert ok and np.all(margin(hull, qhull_vertices(hull)) > -1e-9)
        assert np.allclose(np.sort(np.abs(qhull_vertices(hull)).ravel()).max(), 1.0)


@geometry_settings(80)
@given(polytope_families(count=(1, 5)), st.integers(0, 2**31))
def test_merge_random_families_preserves_union(fam, seed):
    P, Qs = fam
    polys = [P] + Qs
    merged = merge_union(polys)
    rng = np.random.default_rng(seed)
    X = rng.uniform(-5, 5, size=(4000, P.dim))
    assert _same_union(polys, merged, X)


@geometry_settings(80)
@given(bounded_polytopes(dims=(2, 4)), st.integers(0, 2**31))
def test_split_polytope_is_convex_union(P, seed):
    """P cut by a hyperplane through its interior: the two halves' union is P (convex)."""
    rng = np.random.default_rng(seed)
    V = qhull_vertices(P)
    a = rng.standard_normal(P.dim)
    a /= np.linalg.norm(a)
    beta = float(a @ V.mean(axis=0))
    H1 = Polytope(np.vstack([P.A, a]), np.append(P.b, beta))
    H2 = Polytope(np.vstack([P.A, -a]), np.append(P.b, -beta))
    ok, hull = is_convex_union([H1, H2])
    assert ok
    X = rng.uniform(V.min(0) - 0.5, V.max(0) + 0.5, size=(3000, P.dim))
    mp = margin(P, X)
    clear = np.abs(mp) > TOL
    assert np.array_equal((mp > 0)[clear], (margin(hull, X) > 0)[clear])
    assert len(merge_union([H1, H2])) == 1


def test_non_convex_unions():
    a = Polytope.from_box([0, 0], [1, 1])
    b = Polytope.from_box([2, 0], [3, 1])  # disjoint
    c = Polytope.from_box([1, 0], [2, 2])  # L-shape with a
    assert is_convex_union([a, b]) == (False, None)
    assert not is_convex_union([a, c])[0]
    assert is_convex_union([a, c, b])[0] is False
    assert len(merge_union([a, b])) == 2
    # a + bridge + b  is the box [0,3]x[0,1]
    bridge = Polytope.from_box([1, 0], [2, 1])
    assert len(merge_union([a, b, bridge])) == 1
    # thin and empty members are dropped
    thin = Polytope.from_box([0, 0], [1, 0])
    empty = Polytope(np.array([[1.0, 0], [-1.0, 0]]), np.array([-1.0, 0.0]))
    assert len(merge_union([a, thin, empty])) == 1
