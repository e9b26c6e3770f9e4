"""Set difference, covering and its witness, checked by sampling and vertex oracles."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pwactl.geometry.operations import bounding_box, intersect
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.setdiff import covers, overlap_radius, set_difference, uncovered_point

from strategies import (geometry_settings, highs_chebyshev, highs_max, margin, polytope_families,
                        qhull_vertices)

TOL = 1e-6  # sampled points closer than this to any boundary are not judged


def _inside(Q, X):
    return margin(Q, X) > TOL


def _outside(Q, X):
    return margin(Q, X) < -TOL


@geometry_settings(150)
@given(polytope_families(), st.integers(0, 2**31))
def test_set_difference_pieces_by_sampling(fam, seed):
    P, Qs = fam
    pieces = set_difference(P, Qs)
    rng = np.random.default_rng(seed)
    lo, hi = bounding_box(P)
    X = rng.uniform(lo, hi, size=(3000, P.dim))
    inQ = np.any([_inside(Q, X) for Q in Qs], axis=0)
    outQ = np.all([_outside(Q, X) for Q in Qs], axis=0)
    for R in pieces:
        # inside P (vertices) and full-dimensional
        assert np.all(margin(P, qhull_vertices(R)) > -1e-7)
        assert highs_chebyshev(R.A, R.b)[1] > 1e-7
        # outside every Q: no sample deep inside both R and some Q
        assert not np.any(_inside(R, X) & inQ)
    inside_pieces = np.array([_inside(R, X) for R in pieces] or np.zeros((0, len(X)), dtype=bool))
    # disjoint: no sample deep inside two pieces
    assert np.all(inside_pieces.sum(axis=0) <= 1)
    # cover: every sample deep inside P and outside all Q is in some piece (allow the
    # dropped slivers: such points are within MIN_RADIUS-ish of a boundary only)
    need = _inside(P, X) & outQ
    near_any = np.zeros(len(X), dtype=bool)
    for R in pieces:
        near_any |= margin(R, X) > -TOL
    assert np.all(near_any[need])


@geometry_settings(150)
@given(polytope_families(count=(1, 6)))
def test_covers_agrees_with_set_difference_and_witness(fam):
    P, Qs = fam
    c = covers(P, Qs)
    assert c == (len(set_difference(P, Qs)) == 0)
    w = uncovered_point(P, Qs)
    if c:
        assert w is None
    else:
        assert w is not None and P.contains_point(w)
        assert all(np.any(Q.A @ w > Q.b) for Q in Qs)
    # P is always covered once its own difference is added back
    assert covers(P, Qs + set_difference(P, Qs))


@geometry_settings(60)
@given(polytope_families(count=(2, 4)))
def test_covering_by_own_pieces(fam):
    """Split P into P ∩ Q_i and P \\ ∪Q: these always cover P; dropping a non-thin piece does not."""
    P, Qs = fam
    diff = set_difference(P, Qs)
    parts = [intersect(P, Q) for Q in Qs] + diff
    assert covers(P, parts)
    if diff:
        big = max(diff, key=lambda R: highs_chebyshev(R.A, R.b)[1])
        rest = [Q for Q in parts if Q is not big]
        assert not covers(P, rest)


def test_covering_grid_in_4d_and_degenerate_inputs():
    n = 4
    cells = []
    for idx in np.ndindex(2, 2, 2, 3):
        lo = np.array(idx, float) / np.array([2, 2, 2, 3])
        cells.append(Polytope.from_box(lo, lo + 1 / np.array([2, 2, 2, 3])))
    B = Polytope.from_box(np.zeros(n), np.ones(n))
    assert covers(B, cells)
    assert not covers(B, cells[1:])
    w = uncovered_point(B, cells[1:])
    assert cells[0].contains_point(w)
    # empty / thin P is covered by anything; no Qs covers nothing full-dimensional
    E = Polytope(np.array([[1.0, 0, 0, 0]]), np.array([-1.0]))
    E = Polytope(np.vstack([E.A, -E.A]), np.array([-1.0, 0.0]))
    assert covers(E, []) and set_difference(E, []) == []
    assert not covers(B, [])
    assert len(set_difference(B, [])) == 1
    # unbounded P, bounded Qs: never covered
    H = Polytope(np.array([[1.0, 0, 0, 0]]), np.array([0.0]))
    assert not covers(H, cells)
    assert overlap_radius(B, cells[0]) > 0.1


@st.composite
def jittered_grids(draw):
    """(B, cells): a box cut into a grid whose cell bounds are moved by ±delta (delta from
    exact-touching through sub-MIN_RADIUS to visible gaps/overlaps); some cells may be dropped,
    some replaced by a rotated (non-box) copy."""
    n = draw(st.integers(2, 4))
    shape = [draw(st.integers(1, 3 if n < 4 else 2)) for _ in range(n)]
    delta = draw(st.sampled_from([0.0, 0.0, 1e-8, 1e-7, 1e-3]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    cells = []
    for idx in np.ndindex(*shape):
        lo = np.array(idx, float) / np.array(shape)
        hi = lo + 1 / np.array(shape)
        lo = lo + delta * rng.uniform(-1, 1, n)
        hi = hi + delta * rng.uniform(-1, 1, n)
        C = Polytope.from_box(lo, hi)
        if rng.uniform() < 0.15:  # a slightly rotated cell (general rows)
            t = 0.02 * rng.standard_normal((n, n))
            c = (lo + hi) / 2
            A = C.A @ (np.eye(n) + t)
            C = Polytope(A, C.b + A @ c - C.A @ c)
        cells.append(C)
    drop = draw(st.lists(st.integers(0, len(cells) - 1), max_size=1, unique=True))
    cells = [C for k, C in enumerate(cells) if k not in drop]
    return Polytope.from_box(np.zeros(n), np.ones(n)), cells


@geometry_settings(100)
@given(jittered_grids())
def test_covers_with_box_pretests_agrees_with_set_difference(case):
    """covers() (bounding-box, slab and centre pre-tests) == emptiness of set_difference()
    (which uses none of them), on grids with touching faces, tiny gaps and overlaps."""
    B, cells = case
    c = covers(B, cells)
    assert c == (len(set_difference(B, cells)) == 0)
    if not c:
        w = uncovered_point(B, cells)
        assert w is not None and B.contains_point(w)


@geometry_settings(100)
@given(st.integers(1, 4), st.integers(0, 2**32 - 1))
def test_bounding_box_of_boxes_and_cache(n, seed):
    """The LP-free box read-off and the per-object cache agree with HiGHS (and with emptiness)."""
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-2, 2, n)
    hi = lo + rng.uniform(-0.5, 2, n)  # may be empty
    free = rng.uniform(size=n) < 0.2
    lo[free] = -np.inf
    B = Polytope.from_box(lo, hi)
    got = bounding_box(B)
    empty = np.any(hi < lo)
    if empty:
        assert np.all(got[0] == np.inf) and np.all(got[1] == -np.inf)
    else:
        for j in range(n):
            e = np.eye(n)[j]
            up, st_up = highs_max(e, B.A, B.b)
            down, st_down = highs_max(-e, B.A, B.b)
            assert got[1][j] == pytest.approx(up) and got[0][j] == pytest.approx(-down)
    got[0][:] = 123.0  # callers may modify the returned arrays: the cache must not see it
    again = bounding_box(B)
    assert not np.any(again[0] == 123.0)
    assert np.array_equal(again[1], got[1])
