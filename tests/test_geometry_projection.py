"""Projection and general affine images against vertex (qhull) and LP (HiGHS) oracles."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import linprog

from pwactl.geometry.operations import chebyshev_ball, is_empty, minimal
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.projection import affine_image_general, eliminate, project

from strategies import (any_polytopes, bounded_polytopes, geometry_settings, hull_inequalities,
                        many_row_polytopes,
                        margin, qhull_vertices)


def _keep(draw_list, n):
    keep = sorted(set(j % n for j in draw_list))
    return keep if keep else [0]


@geometry_settings(150)
@given(bounded_polytopes(dims=(2, 5), extra_rows=(0, 14)), st.lists(st.integers(0, 4), min_size=1,
                                                                     max_size=4))
def test_projection_equals_hull_of_projected_vertices(P, ks):
    keep = _keep(ks, P.dim)
    R = project(P, keep)
    V = qhull_vertices(P)[:, keep]
    # every projected vertex lies in R, every vertex of R lies in the hull of the projected vertices
    assert np.all(margin(R, V) > -1e-7)
    HA, Hb = hull_inequalities(V)
    VR = qhull_vertices(R)
    assert np.all(VR @ HA.T <= Hb + 1e-6)


def _in_projection_highs(P, keep, y):
    """Is y in the projection? (HiGHS feasibility LP with the kept coordinates fixed)."""
    n = P.dim
    drop = [j for j in range(n) if j not in keep]
    b = P.b - P.A[:, keep] @ y
    if not drop:
        return np.min(b) >= 0
    res = linprog(np.zeros(len(drop)), A_ub=P.A[:, drop], b_ub=b,
                  bounds=[(None, None)] * len(drop), method="highs")
    return res.status == 0


@geometry_settings(120)
@given(any_polytopes(dims=(2, 4)), st.lists(st.integers(0, 3), min_size=1, max_size=3),
       st.integers(0, 2**31))
def test_projection_membership_by_lp_oracle(P, ks, seed):
    """Works for empty, thin, unbounded and duplicated inputs too (points near the boundary skipped)."""
    keep = _keep(ks, P.dim)
    R = project(P, keep)
    if is_empty(P):
        assert is_empty(R)
        return
    rng = np.random.default_rng(seed)
    x, _ = chebyshev_ball(P)
    if not np.all(np.isfinite(x)):
        x = np.zeros(P.dim)
    Y = x[keep] + rng.uniform(-3, 3, size=(40, len(keep)))
    for y in Y:
        mr = margin(R, y[None, :])[0]
        if abs(mr) < 1e-6:
            continue
        assert (mr > 0) == _in_projection_highs(P, keep, y)


@geometry_settings(60)
@given(bounded_polytopes(dims=(2, 4), extra_rows=(0, 8)), st.integers(0, 2**31),
       st.integers(1, 5))
def test_affine_image_general_contains_image_vertices_and_is_their_hull(P, seed, k):
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((k, P.dim))
    t = rng.standard_normal(k)
    R = affine_image_general(P, M, t)
    W = qhull_vertices(P) @ M.T + t
    assert np.all(margin(R, W) > -1e-6)
    # points of R are images: check R's Chebyshev centre (when full-dimensional) is in hull(W)
    c, r = chebyshev_ball(R)
    if r > 1e-6 and k <= P.dim:
        lam = linprog(np.zeros(len(W)), A_eq=np.vstack([W.T, np.ones(len(W))]),
                      b_eq=np.append(c, 1.0), bounds=[(0, None)] * len(W), method="highs")
        assert lam.status == 0


def test_projection_degenerate_cases():
    # empty input
    E = Polytope(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, 0.0]))
    assert is_empty(project(E, [1]))
    # unbounded: x1 + x2 <= 1, x2 >= 0  ->  x1 <= 1
    U = Polytope(np.array([[1.0, 1.0], [0.0, -1.0]]), np.array([1.0, 0.0]))
    R = project(U, [0])
    assert R.contains_point([1.0]) and not R.contains_point([1.01]) and R.contains_point([-1e6])
    # segment in R^3 (lower-dimensional), projected to R^1
    eye = np.eye(3)
    S = Polytope(np.vstack([eye, -eye, [[1, -1, 0]], [[-1, 1, 0]]]),
                 np.array([1, 1, 1, 1, 1, 1, 0, 0.0]))
    R = project(S, [0])
    assert R.contains_point([1.0]) and R.contains_point([-1.0]) and not R.contains_point([1.1])
    # universe and eliminating every coordinate but one of a box with many rows
    assert project(Polytope.universe(3), [0, 2]).n_rows == 0
    B = Polytope.from_box(-np.ones(6), np.ones(6))
    assert minimal(eliminate(B, [1, 2, 3, 4, 5])).n_rows == 2


@geometry_settings(40)
@given(many_row_polytopes(dims=(3, 5), rows=(20, 60)), st.integers(0, 2**31))
def test_one_input_projection_of_many_row_polytopes_matches_vertices(P, seed):
    """The synthesis case: drop the last coordinate of a polytope with many (degenerate,
    duplicated, weakly redundant) rows; FM + minimal (qhull vertex filter) == hull of projected
    vertices, and the result is irredundant."""
    keep = list(range(P.dim - 1))
    R = project(P, keep)
    V = qhull_vertices(P)[:, keep]
    assert np.all(margin(R, V) > -1e-7)
    HA, Hb = hull_inequalities(V)
    assert np.all(qhull_vertices(R) @ HA.T <= Hb + 1e-6)
    for i in range(R.n_rows):
        others = np.delete(np.arange(R.n_rows), i)
        res = linprog(-R.A[i], A_ub=R.A[others], b_ub=R.b[others],
                      bounds=[(None, None)] * R.dim, method="highs")
        assert res.status == 3 or -res.fun > R.b[i] + 1e-9
