"""Basic operations and minimal() against HiGHS / qhull / sampling oracles."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pwactl.geometry.operations import (bounding_box, chebyshev_ball, contains, empty_polytope,
                                        is_empty, is_full_dim, minimal, preimage, affine_image)
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import LP_PRIMAL_TOL, MIN_RADIUS

from strategies import (any_polytopes, bounded_polytopes, duplicated_polytopes, empty_polytopes,
                        many_row_polytopes, minimal_reference,
                        geometry_settings, highs_chebyshev, highs_max, margin, qhull_vertices,
                        thin_polytopes, unbounded_polytopes)


@geometry_settings(150)
@given(any_polytopes(dims=(1, 4)))
def test_chebyshev_radius_matches_highs(P):
    x, r = chebyshev_ball(P)
    xr, rr = highs_chebyshev(P.A, P.b, big=1e7)
    if rr > 1e6:
        assert r == np.inf
    else:
        assert abs(r - rr) <= 1e-6 * (1 + abs(rr))
        if r >= 0:
            assert np.all(P.A @ x + r <= P.b + 1e-6)


@geometry_settings(100)
@given(empty_polytopes())
def test_empty_detected(P):
    assert is_empty(P) and not is_full_dim(P)
    M = minimal(P)
    assert is_empty(M) and M.n_rows == 1


@geometry_settings(100)
@given(thin_polytopes())
def test_thin_is_not_full_dimensional_and_minimal_keeps_its_hull(P):
    assert not is_full_dim(P) and not is_empty(P)
    M = minimal(P)
    rng = np.random.default_rng(0)
    x, _ = highs_chebyshev(P.A, P.b)
    X = x + 1e-3 * rng.standard_normal((200, P.dim))  # mostly off the thin slab
    assert np.array_equal(P.contains_points(X, 0.0), M.contains_points(X, 0.0))


def _check_membership(P, M, rng):
    lo, hi = bounding_box(P)
    lo, hi = lo - 0.5, hi + 0.5
    X = rng.uniform(lo, hi, size=(2000, P.dim))
    mp = margin(P, X)
    clear = np.abs(mp) > 1e-7  # skip points within round-off of the boundary
    assert np.array_equal((mp > 0)[clear], (margin(M, X) > 0)[clear])


@geometry_settings(200)
@given(st.one_of(bounded_polytopes(), duplicated_polytopes()), st.integers(0, 2**31))
def test_minimal_preserves_membership_is_irredundant_and_idempotent(P, seed):
    M = minimal(P)
    _check_membership(P, M, np.random.default_rng(seed))
    # every kept row is needed: dropping it lets the max of its normal grow (HiGHS oracle),
    # up to the accuracy of the LPs that decide it (a row redundant by 6e-8 may stay)
    for i in range(M.n_rows):
        others = np.delete(np.arange(M.n_rows), i)
        if others.size == 0:
            continue
        val, status = highs_max(M.A[i], M.A[others], M.b[others])
        assert status == "unbounded" or val > M.b[i] - LP_PRIMAL_TOL
    MM = minimal(M)
    assert MM.n_rows == M.n_rows
    assert np.allclose(np.sort(MM.b), np.sort(M.b))


@geometry_settings(60)
@given(unbounded_polytopes(), st.integers(0, 2**31))
def test_minimal_on_unbounded(P, seed):
    M = minimal(P)
    rng = np.random.default_rng(seed)
    X = rng.uniform(-10, 10, size=(2000, P.dim))
    mp = margin(P, X)
    clear = np.abs(mp) > 1e-7
    assert np.array_equal((mp > 0)[clear], (margin(M, X) > 0)[clear])


@geometry_settings(100)
@given(bounded_polytopes(dims=(1, 4)))
def test_bounding_box_matches_vertices(P):
    V = qhull_vertices(P)
    lo, hi = bounding_box(P)
    assert np.allclose(lo, V.min(axis=0), atol=1e-6) and np.allclose(hi, V.max(axis=0), atol=1e-6)


@geometry_settings(100)
@given(bounded_polytopes(dims=(2, 3)), bounded_polytopes(dims=(2, 3)))
def test_contains_matches_vertex_oracle(P, Q):
    if P.dim != Q.dim:
        Q = Polytope.from_box(-np.ones(P.dim), np.ones(P.dim))
    VQ = qhull_vertices(Q)
    m = margin(P, VQ).min()
    if abs(m) > 1e-6:
        assert contains(P, Q) == (m > 0)
    assert contains(P, empty_polytope(P.dim))
    assert contains(P, minimal(P))


@geometry_settings(60)
@given(bounded_polytopes(dims=(2, 3)), st.integers(0, 2**31))
def test_affine_image_and_preimage_by_points(P, seed):
    rng = np.random.default_rng(seed)
    n = P.dim
    M = rng.standard_normal((n, n)) + 3 * np.eye(n)
    t = rng.standard_normal(n)
    V = qhull_vertices(P)
    img = affine_image(P, M, t)
    assert np.all(margin(img, V @ M.T + t) > -1e-7)
    pre = preimage(img, M, t)
    X = rng.uniform(V.min(0) - 1, V.max(0) + 1, size=(500, n))
    mp = margin(P, X)
    clear = np.abs(mp) > 1e-6
    assert np.array_equal((mp > 0)[clear], (margin(pre, X) > 0)[clear])


def test_minimal_degenerate_inputs_never_crash():
    n = 3
    assert minimal(Polytope.universe(n)).n_rows == 0
    assert is_empty(minimal(empty_polytope(n)))
    # a single point (three pairs of opposite rows)
    eye = np.eye(n)
    pt = Polytope(np.vstack([eye, -eye]), np.zeros(2 * n))
    M = minimal(pt)
    assert not is_empty(M) and chebyshev_ball(M)[1] <= MIN_RADIUS
    assert M.contains_point(np.zeros(n)) and not M.contains_point(np.full(n, 1e-3))
    # halfspace with many scaled copies
    hs = Polytope(np.array([[1.0, 0, 0], [2.0, 0, 0], [0.5, 0, 0]]), np.array([1.0, 2.0, 0.5]))
    assert minimal(hs).n_rows == 1


@geometry_settings(80)
@given(many_row_polytopes(), st.integers(0, 2**31))
def test_minimal_with_vertex_filter_matches_highs_reference(P, seed):
    """The qhull vertex filter and vertex-aimed rays (many undecided rows) give the same set and,
    away from near-ties, the same number of facets as one-row-at-a-time HiGHS redundancy LPs."""
    M = minimal(P)
    R = minimal_reference(P)
    _check_membership(P, M, np.random.default_rng(seed))
    for i in range(M.n_rows):  # irredundant (HiGHS oracle)
        others = np.delete(np.arange(M.n_rows), i)
        val, status = highs_max(M.A[i], M.A[others], M.b[others])
        assert status == "unbounded" or val > M.b[i] + 1e-9
    if highs_chebyshev(P.A, P.b)[1] <= 1e-6:
        return  # lower-dimensional: the minimal representation is not unique
    # every facet of the reference is present in M (same normal, same offset)
    G = R.A @ M.A.T
    match = (G > 1 - 1e-9) & (np.abs(R.b[:, None] - M.b[None, :]) < 1e-7)
    assert np.all(match.any(axis=1))
