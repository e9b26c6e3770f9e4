"""chebyshev_ball / bounding_box on badly scaled polytopes (state units), against HiGHS and
vertex enumeration computed independently here."""

import numpy as np
from hypothesis import given

import test_region_law as T
from pwactl.errors import SolverError
from pwactl.geometry.lp import OPTIMAL, solve_lp
from pwactl.geometry.operations import bounding_box, chebyshev_ball, is_empty
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import CHEB_FRAME_SCALE, LP_PRIMAL_TOL
from strategies import geometry_settings, scaled_polytopes


def _highs_ball(P):
    m, n = P.A.shape
    A = np.hstack([P.A, np.linalg.norm(P.A, axis=1)[:, None]])
    c = np.zeros(n + 1)
    c[n] = -1.0
    res = solve_lp(c, A, P.b, backend="highs")
    assert res.status == OPTIMAL
    return res.x[:n], res.x[n]


def _best_highs_ball(P, V):
    """The better (larger realized radius ``min(b - A x)``) of two HiGHS balls: on ``P`` as given
    and on ``P`` translated and scaled to the box of its vertices ``V`` (HiGHS alone was seen
    2% short on a 5e-6 slab at a scale of 600)."""
    x1, _ = _highs_ball(P)
    x0 = 0.5 * (V.max(axis=0) + V.min(axis=0))
    D = 0.5 * (V.max(axis=0) - V.min(axis=0))
    m, n = P.A.shape  # rows renormalised in y; the coefficient 1 / |a_i D| keeps r in x units
    w = np.linalg.norm(P.A * D[None, :], axis=1)
    A = np.hstack([P.A * D[None, :] / w[:, None], 1.0 / w[:, None]])
    c = np.zeros(n + 1)
    c[n] = -1.0
    try:
        res = solve_lp(c, A, (P.b - P.A @ x0) / w, backend="highs")
    except SolverError:  # HiGHS gave up on this formulation (seen on a 6e-7 slab): the other one
        res = None
    xs = [x1]
    if res is not None:
        assert res.status == OPTIMAL
        xs.append(x0 + D * res.x[:n])
    x = max(xs, key=lambda x: float(np.min(P.b - P.A @ x)))
    return x, float(np.min(P.b - P.A @ x))


def _highs_box(P):
    n = P.dim
    lo, hi = np.empty(n), np.empty(n)
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        lo[j] = solve_lp(e, P.A, P.b, backend="highs").fun
        hi[j] = -solve_lp(-e, P.A, P.b, backend="highs").fun
    return lo, hi


def _powertrain_region():
    box_A = np.vstack([np.eye(4), -np.eye(4)])
    box_b = np.concatenate([T._CX + T._SX, -(T._CX - T._SX)])
    return Polytope(np.vstack([T._THIN_A, box_A]), np.concatenate([T._THIN_B, box_b]))


def test_powertrain_thin_region_ball_and_box_match_highs():
    P = _powertrain_region()
    xc, r = chebyshev_ball(P)
    _, r_ref = _highs_ball(P)
    assert r_ref > 0
    assert abs(r - r_ref) <= 1e-5 * r_ref
    assert np.all(P.A @ xc <= P.b - r + 1e-12 * (1 + np.abs(P.b)))  # centre inside, ball inside
    assert not is_empty(P)
    lo, hi = bounding_box(P)
    lo_ref, hi_ref = _highs_box(P)
    np.testing.assert_allclose(lo, lo_ref, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(hi, hi_ref, rtol=1e-7, atol=1e-12)


@geometry_settings(60)
@given(scaled_polytopes())
def test_scaled_polytope_ball_and_box(case):
    """Badly scaled (|x| up to ~1e3, axis ratios up to 1e4, half of them thin slabs): radius to
    1e-5 relative against HiGHS (the better of two formulations), box to 1e-7 of the scale
    against the vertices mapped from the well-conditioned polytope.  Sets that came out well scaled
    (|V| <= 4 CHEB_FRAME_SCALE) are left to DAQP by design: only its accuracy (LP_PRIMAL_TOL)
    is asked of them."""
    P, V = case  # P = {x = t + S z : z in Q}, V = its vertices mapped from Q's (exact up to round-off)
    slack = 0.0 if np.abs(V).max() > 4 * CHEB_FRAME_SCALE else 2 * LP_PRIMAL_TOL
    xc, r = chebyshev_ball(P)
    _, r_ref = _best_highs_ball(P, V)
    assert abs(r - r_ref) <= 1e-5 * abs(r_ref) + 1e-9 + slack
    tol = 1e-9 * (1.0 + np.abs(P.b).max()) + slack
    assert np.all(P.A @ xc <= P.b + tol)  # the centre is in P ...
    assert np.min(P.b - P.A @ xc) >= r - 1e-5 * abs(r_ref) - tol  # ... with the ball claimed
    lo, hi = bounding_box(P)
    scale = np.abs(V).max(axis=0) + (V.max(axis=0) - V.min(axis=0))
    np.testing.assert_allclose(lo, V.min(axis=0), rtol=0, atol=1e-7 * scale.max() + slack)
    np.testing.assert_allclose(hi, V.max(axis=0), rtol=0, atol=1e-7 * scale.max() + slack)


def test_set_flat_to_round_off_in_one_coordinate():
    """A set flat up to round-off in z (z in [0, 1.6e-209]) at a scale above CHEB_FRAME_SCALE:
    the re-solve's frame keeps D_z = 1 (dividing by the half-width 8e-210 gave HiGHS
    coefficients of 4e124, a "model error" the Chebyshev LP reported as infeasible); found by
    the set-difference property test, whose failing family is checked too."""
    from pwactl.geometry.setdiff import covers, uncovered_point

    I3 = np.eye(3)
    box = np.vstack([I3, -I3])
    tiny = 2.58344229e-125
    P = Polytope(np.vstack([box, I3[[0, 0, 0]], [[0.0, tiny, 1.0]]]),
                 np.array([1.0, 3, 1, 1, 1, 1, 1, 1, 1, 1]))
    Qs = [Polytope(box, np.ones(6)),
          Polytope(box, np.array([1.0, 2, 1, 0, 0, -1.60469074e-209])),
          Polytope(box, np.array([1.0, 3, 1, 0, 0, 0]))]
    # the piece of P \ Q_1 (y >= 1) inside Q_2's complement side z <= 1.6e-209, cut by Q_3
    cut = np.array([[-1.0, 0, 0], [0, -1, 0], [0, 0, -1], [0, 0, 1], [0, -1, 0], [-1, 0, 0],
                    [0, -1, 0], [0, 0, 1]])
    flat = Polytope(np.vstack([P.A, cut, box]),
                    np.concatenate([P.b, [1.0, 1, 1, 1, -1, 0, 0, 1.60469074e-209],
                                    [1.0, 3, 1, 0, 0, 0]]))
    _, r = chebyshev_ball(flat)
    assert abs(r) <= 1e-9
    lo, hi = bounding_box(flat)
    np.testing.assert_allclose(lo, [0.0, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(hi, [1.0, 3.0, 0.0], atol=1e-9)
    assert not covers(P, Qs)
    w = uncovered_point(P, Qs)
    assert P.contains_point(w) and all(np.any(Q.A @ w > Q.b) for Q in Qs)
