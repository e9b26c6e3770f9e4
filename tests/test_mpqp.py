"""The mp-QP solver as a mathematician checks it: optimiser and value against direct
QP solves (cvxpy + Clarabel), disjoint regions (pairwise overlap LPs with HiGHS),
coverage of the feasible parameter set (sampling with direct LPs, and pwactl's
covering test), degenerate problems, input validation and the solution file."""

import itertools

import cvxpy as cp
import h5py
import numpy as np
import pytest
from scipy.optimize import linprog

from pwactl.geometry.polytope import Polytope
from pwactl.mpqp import solve_mpqp
from pwactl.mpqp.solution_file import read_mpqp_solution, write_mpqp_solution


def random_problem(rng, nth, nz, m, box=1.0):
    M = rng.standard_normal((nz, nz))
    H = M @ M.T + 0.5 * np.eye(nz)
    f = rng.standard_normal(nz)
    F = rng.standard_normal((nz, nth))
    A = rng.standard_normal((m, nz))
    b = rng.uniform(0.5, 2.0, m)
    B = rng.standard_normal((m, nth))
    return H, f, F, A, b, B, Polytope.from_box(-box * np.ones(nth), box * np.ones(nth))


def direct_qp(H, f, F, A, b, B, theta):
    """(z*, value) by cvxpy + Clarabel, or (None, None) when infeasible."""
    z = cp.Variable(H.shape[0])
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(H)) + (f + F @ theta) @ z),
                      [A @ z <= b + B @ theta])
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    if prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return None, None
    assert prob.status == cp.OPTIMAL
    return z.value, prob.value


def lp_feasible(A, b, B, theta):
    res = linprog(np.zeros(A.shape[1]), A_ub=A, b_ub=b + B @ theta,
                  bounds=[(None, None)] * A.shape[1], method="highs")
    return res.status == 0


def inside(sol, theta, tol=1e-9):
    return [i for i, r in enumerate(sol.regions) if r.polytope.contains_point(theta, tol)]


def check_against_direct(prob, sol, rng, samples=60):
    H, f, F, A, b, B, Th = prob
    lo, hi = -np.ones(F.shape[1]), np.ones(F.shape[1])
    n_feasible = 0
    for theta in rng.uniform(lo, hi, (samples, F.shape[1])):
        if not Th.contains_point(theta):
            continue
        z_ref, v_ref = direct_qp(H, f, F, A, b, B, theta)
        hit = inside(sol, theta)
        assert (z_ref is not None) == bool(hit) == lp_feasible(A, b, B, theta)
        if z_ref is None:
            continue
        n_feasible += 1
        for i in hit:                 # every region containing θ (boundaries!) gives z*
            r = sol.regions[i]
            assert np.allclose(r.K @ theta + r.k, z_ref, atol=1e-6, rtol=0)
            assert np.isclose(r.value(theta), v_ref, atol=1e-6, rtol=1e-7)
    return n_feasible


def assert_disjoint(sol):
    """No two regions share interior: Chebyshev LP (HiGHS) of each intersection <= 1e-6."""
    n = sol.ntheta
    c = np.zeros(n + 1)
    c[-1] = -1.0
    for P, Q in itertools.combinations([r.polytope for r in sol.regions], 2):
        A = np.vstack([P.A, Q.A])
        res = linprog(c, A_ub=np.hstack([A, np.ones((A.shape[0], 1))]),
                      b_ub=np.concatenate([P.b, Q.b]), bounds=[(None, None)] * n + [(None, 10)],
                      method="highs")
        assert res.status != 0 or -res.fun <= 1e-6


SIZES = [(2, 1, 4), (2, 2, 6), (3, 2, 8), (2, 3, 10), (4, 2, 6), (3, 3, 7)]


@pytest.mark.parametrize("seed,size", list(enumerate(SIZES)))
def test_random_problem_matches_direct_qp_and_partitions(seed, size):
    rng = np.random.default_rng(100 + seed)
    prob = random_problem(rng, *size)
    sol = solve_mpqp(*prob)
    assert sol.regions, "the origin is feasible (b > 0), so the solution cannot be empty"
    assert check_against_direct(prob, sol, rng) > 0
    assert_disjoint(sol)
    for r in sol.regions:               # each stored region is minimal and full-dimensional
        assert r.polytope.n_rows >= sol.ntheta + 1
    c = sol.counters
    for key in ("lps", "qps", "regions_explored", "active_sets_tried"):
        assert c[key] > 0
    assert sol.seconds > 0


def _feasible_set(prob):
    from pwactl.geometry.projection import project

    H, f, F, A, b, B, Th = prob
    nz, nth = A.shape[1], F.shape[1]
    lifted = Polytope(np.vstack([np.hstack([A, -B]), np.hstack([np.zeros((Th.n_rows, nz)), Th.A])]),
                      np.concatenate([b, Th.b]))
    return project(lifted, list(range(nz, nz + nth)))


@pytest.mark.parametrize("seed", [0, 1])
def test_regions_cover_the_feasible_parameter_set(seed):
    setdiff = pytest.importorskip("pwactl.geometry.setdiff")
    rng = np.random.default_rng(7 + seed)
    prob = random_problem(rng, 2, 2, 6)
    sol = solve_mpqp(*prob)
    K = _feasible_set(prob)
    assert setdiff.covers(K, [r.polytope for r in sol.regions])
    # and nothing outside: every region lies in the feasible set
    X = rng.uniform(-1, 1, (400, 2))
    checked = 0
    for x in X:
        depth = np.min(K.b - K.A @ x)      # > 0 inside the feasible set, < 0 outside
        if abs(depth) > 1e-6:
            assert bool(inside(sol, x, 1e-9)) == (depth > 0)
            checked += 1
    assert checked > 300


def test_duplicate_constraints():
    """Every constraint twice (and one scaled copy): same optimiser, no overlaps."""
    rng = np.random.default_rng(5)
    H, f, F, A, b, B, Th = random_problem(rng, 2, 2, 5)
    A2 = np.vstack([A, A, 3.0 * A[:1]])
    b2 = np.concatenate([b, b, 3.0 * b[:1]])
    B2 = np.vstack([B, B, 3.0 * B[:1]])
    sol1 = solve_mpqp(H, f, F, A, b, B, Th)
    sol2 = solve_mpqp(H, f, F, A2, b2, B2, Th)
    prob2 = (H, f, F, A2, b2, B2, Th)
    assert check_against_direct(prob2, sol2, rng) > 0
    assert_disjoint(sol2)
    assert len(sol2.regions) == len(sol1.regions)


def _dependent_problem():
    """z in R², z1 <= 1, z2 <= 1, z1 + z2 <= 2 (dependent at z = (1, 1)), |z| <= 3,
    cost ½|z|² - 3θ'z: on a full-dimensional set all three upper rows are active."""
    H = np.eye(2)
    f = np.zeros(2)
    F = -3.0 * np.eye(2)
    A = np.array([[1, 0], [0, 1], [1, 1], [-1, 0], [0, -1]], dtype=float)
    b = np.array([1.0, 1.0, 2.0, 3.0, 3.0])
    B = np.zeros((5, 2))
    Th = Polytope.from_box([-2, -2], [2, 2])
    return H, f, F, A, b, B, Th


def test_linearly_dependent_active_sets():
    prob = _dependent_problem()
    sol = solve_mpqp(*prob)
    rng = np.random.default_rng(3)
    assert check_against_direct(prob, sol, rng, samples=150) > 0
    assert_disjoint(sol)
    # independent reference for the region around θ = (1, 1): z* = (1, 1)
    i = inside(sol, np.array([1.0, 1.0]))
    assert i and np.allclose(sol.regions[i[0]].K @ [1, 1] + sol.regions[i[0]].k, [1, 1])
    # coverage: the whole box is feasible
    X = rng.uniform(-2, 2, (500, 2))
    assert all(inside(sol, x) for x in X)
    # total area = 16 (regions disjoint, so areas add up), measured by sampling
    assert sum(len(inside(sol, x, -1e-9)) for x in X) <= 500


def test_equality_pair_gives_lower_dimensional_candidates():
    """z1 <= θ1 and -z1 <= -θ1 force z1 = θ1: every candidate region with one of the
    pair inactive is degenerate; the solution must still match the direct QP."""
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    f = np.array([0.3, -0.2])
    F = np.array([[1.0, 0.0], [0.0, 1.0]])
    A = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]], dtype=float)
    b = np.array([0.0, 0.0, 0.5, 0.5])
    B = np.array([[1, 0], [-1, 0], [0, 0], [0, 0]], dtype=float)
    Th = Polytope.from_box([-1, -1], [1, 1])
    prob = (H, f, F, A, b, B, Th)
    sol = solve_mpqp(*prob)
    rng = np.random.default_rng(11)
    assert check_against_direct(prob, sol, rng, samples=100) > 0
    assert_disjoint(sol)
    X = rng.uniform(-1, 1, (300, 2))
    assert all(inside(sol, x) for x in X)


def test_infeasible_problem_has_no_regions():
    H = np.eye(1)
    A = np.array([[1.0], [-1.0]])
    b = np.array([-1.0, -1.0])            # z <= -1 and z >= 1
    sol = solve_mpqp(H, [0.0], [[0.0]], A, b, np.zeros((2, 1)), Polytope.from_box([-1], [1]))
    assert sol.regions == []


def test_one_parameter_and_no_constraints():
    sol = solve_mpqp(np.eye(1), [0.0], [[-1.0]], np.zeros((0, 1)), np.zeros(0), np.zeros((0, 1)),
                     Polytope.from_box([-1], [2]))
    assert len(sol.regions) == 1
    assert np.allclose(sol.regions[0].K, [[1.0]]) and np.allclose(sol.regions[0].k, [0.0])
    sol = solve_mpqp(np.eye(1), [0.0], [[-1.0]], np.array([[1.0]]), np.array([0.5]),
                     np.zeros((1, 1)), Polytope.from_box([-1], [2]))
    assert sorted(r.active for r in sol.regions) == [(), (0,)]
    assert np.isclose(sol.optimizer([1.5])[0], 0.5) and np.isclose(sol.optimizer([0.2])[0], 0.2)


@pytest.mark.parametrize("bad,match", [
    (dict(H=-np.eye(2)), "positive definite"),
    (dict(H=np.array([[1.0, 2.0], [0.0, 1.0]])), "symmetric"),
    (dict(F=np.zeros((3, 2))), "F must have shape"),
    (dict(b=np.ones(4)), "B must have shape|A must have shape"),
    (dict(f=np.array([np.nan, 0.0])), "non-finite"),
])
def test_validation(bad, match):
    args = dict(H=np.eye(2), f=np.zeros(2), F=np.eye(2), A=np.eye(2), b=np.ones(2),
                B=np.zeros((2, 2)))
    args.update(bad)
    with pytest.raises(ValueError, match=match):
        solve_mpqp(args["H"], args["f"], args["F"], args["A"], args["b"], args["B"],
                   Polytope.from_box([-1, -1], [1, 1]))


def test_solution_file_round_trip(tmp_path):
    rng = np.random.default_rng(21)
    H, f, F, A, b, B, Th = random_problem(rng, 3, 2, 6)
    sol = solve_mpqp(H, f, F, A, b, B, Th)
    path = tmp_path / "sol.h5"
    write_mpqp_solution(path, sol, dict(H=H, f=f, F=F, A=A, b=b, B=B, theta_A=Th.A, theta_b=Th.b),
                        pwactl_version="test")
    back = read_mpqp_solution(path)
    assert len(back.regions) == len(sol.regions)
    for r1, r2 in zip(sol.regions, back.regions):
        assert np.array_equal(r1.polytope.A, r2.polytope.A) and np.array_equal(r1.polytope.b, r2.polytope.b)
        assert np.array_equal(r1.K, r2.K) and np.array_equal(r1.k, r2.k) and r1.active == r2.active
        assert np.array_equal(r1.Vq, r2.Vq) and r1.Vc == r2.Vc
    with h5py.File(path, "r") as h:               # plain h5py sees the documented layout
        R = h.attrs["n_regions"]
        assert h.attrs["pwactl_version"] == b"test"
        assert h["regions/offsets"].dtype == np.int64 and h["regions/offsets"].shape == (R + 1,)
        assert h["K"].shape == (R, 2, 3) and h["active"].dtype == np.int64
        assert h["regions/rows"].shape[0] == h["regions/offsets"][-1]
    assert not [p for p in tmp_path.iterdir() if p.name != "sol.h5"]   # no temp file left


def test_overlapping_degenerate_regions_are_cut():
    """With z1 <= 1, z2 <= 1, z1 + z2 <= 2 all active at z = (1, 1), the regions of
    {0, 2}, {1, 2} and {0, 1} are all valid and {0, 1} is the union of the other two.
    Adding {0, 2} and then {0, 1} must leave {0, 1} minus {0, 2}: no overlap, same union."""
    from collections import Counter

    from pwactl.mpqp.explore import Explorer
    from pwactl.mpqp.regions import MPQPData, build_region

    H, f, F, A, b, B, Th = _dependent_problem()
    d = MPQPData(H, f, F, A, b, B, Th.A, Th.b)
    counters = Counter()
    ex = Explorer(d, counters, 0)
    R02 = build_region(d, (0, 2), counters)
    R01 = build_region(d, (0, 1), counters)
    assert R02.degenerate and R01.degenerate
    ex._add(R02, R02.centre)
    rid = ex._add(R01, np.array([0.5, 0.8]))      # a point of {0,1} outside {0,2}
    assert rid >= 0 and counters["overlaps_cut"] == 1
    pieces = ex.regions[1:]
    assert pieces and all(p.piece and p.active == (0, 1) for p in pieces)
    rng = np.random.default_rng(1)
    for theta in rng.uniform(-2, 2, (2000, 2)):
        n_in = sum(bool(np.all(r.rows @ theta < r.rhs - 1e-9)) for r in ex.regions)
        assert n_in <= 1                                      # interiors disjoint
        in_01 = theta[0] > 1 / 3 + 1e-9 and theta[1] > 1 / 3 + 1e-9 and theta.max() < 2
        assert (n_in == 1) == in_01 or min(abs(theta[0] - theta[1]), abs(theta - 1 / 3).min()) < 1e-6


def test_nearly_parallel_rows_are_not_merged_unless_implied_on_the_box():
    """Two rows ~2e-5 rad apart: the looser one at the centre cuts near the box edge, so the
    reduction must keep it (merging 'parallel' rows by keeping the tightest lost it)."""
    from collections import Counter

    from pwactl.mpqp.regions import KIND_PRIMAL, reduce_rows

    a2 = np.array([1.0, 2e-5]) / np.linalg.norm([1.0, 2e-5])
    rows = np.vstack([[1.0, 0.0], a2, -np.eye(2), [[0.0, 1.0]]])
    rhs = np.array([0.5, 0.5 + 1e-6, 1.0, 1.0, 1.0])
    kind = np.full(5, KIND_PRIMAL)
    box = (-np.ones(2), np.ones(2))
    out = reduce_rows(rows, rhs, kind, np.arange(5), Counter(), box)
    R, r = out[0], out[1]
    p = np.array([0.5, 0.99])           # satisfies row 0, violates row 1 by ~1.9e-5
    assert a2 @ p > rhs[1] + 1e-5
    assert np.any(R @ p > r + 1e-6)     # the reduced description still excludes it
    q = np.array([0.5 - 3e-5, 0.99])    # inside both rows
    assert np.all(R @ q <= r + 1e-12)


def _lp_redundant(A, b, keep, i):
    """Row i implied by the rows in ``keep`` (other than i) — HiGHS, independent of pwactl."""
    sel = keep.copy()
    sel[i] = False
    res = linprog(-A[i], A_ub=A[sel], b_ub=b[sel], bounds=[(None, None)] * A.shape[1], method="highs")
    return res.status == 0 and -res.fun <= b[i] + 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_polygon_sweep_gives_the_minimal_form(seed):
    """The 2-D half-plane sweep keeps exactly the rows whose removal enlarges the polygon
    (checked row by row with HiGHS), with duplicate and concurrent rows thrown in."""
    from pwactl.mpqp.regions import _polygon_facets

    rng = np.random.default_rng(seed)
    checked = 0
    for _ in range(60):
        m = int(rng.integers(3, 18))
        A = rng.standard_normal((m, 2))
        A /= np.linalg.norm(A, axis=1)[:, None]
        b = rng.uniform(0.1, 1.0, m)
        v = rng.uniform(-0.2, 0.2, 2)                  # three rows through one vertex
        for ang in rng.uniform(0, 2 * np.pi, 3):
            a = np.array([np.cos(ang), np.sin(ang)])
            A, b = np.vstack([A, a]), np.append(b, a @ v + 0.3)
        A, b = np.vstack([A, A[0], np.eye(2), -np.eye(2)]), np.concatenate([b, [b[0]], np.ones(4)])
        keep = _polygon_facets(A, b)
        if keep is None:                               # untrusted: the caller falls back to LPs
            continue
        checked += 1
        for i in range(A.shape[0]):
            assert keep[i] != _lp_redundant(A, b, keep, i)
    assert checked >= 50


def test_segment_facet_lps_are_closed_form():
    """max c'θ and the centre over a facet of a polygon (a segment) equal HiGHS' answers."""
    from pwactl.mpqp.regions import FacetFrame, frame_chebyshev

    rng = np.random.default_rng(3)
    for _ in range(50):
        a = rng.standard_normal(2)
        a /= np.linalg.norm(a)
        rows = rng.standard_normal((6, 2))
        rows /= np.linalg.norm(rows, axis=1)[:, None]
        rhs = rng.uniform(0.5, 1.5, 6)
        fr = FacetFrame(np.vstack([rows, np.eye(2), -np.eye(2)]), np.concatenate([rhs, 2 * np.ones(4)]),
                        a, 0.2)
        c = rng.standard_normal(2)
        got = fr.max_of(c, {"lps": 0})
        res = linprog(-c, A_ub=np.vstack([rows, np.eye(2), -np.eye(2)]),
                      b_ub=np.concatenate([rhs, 2 * np.ones(4)]), A_eq=a[None, :], b_eq=[0.2],
                      bounds=[(None, None)] * 2, method="highs")
        if res.status == 2:                           # the facet misses the polygon
            assert got is None
            continue
        assert got == pytest.approx(-res.fun, abs=1e-9)
        v = np.array([-a[1], a[0]])                   # the segment's direction
        ends = []
        for sign in (1.0, -1.0):
            r2 = linprog(-sign * v, A_ub=np.vstack([rows, np.eye(2), -np.eye(2)]),
                         b_ub=np.concatenate([rhs, 2 * np.ones(4)]), A_eq=a[None, :], b_eq=[0.2],
                         bounds=[(None, None)] * 2, method="highs")
            ends.append(r2.x)
        p, rad = frame_chebyshev(fr)
        assert a @ p == pytest.approx(0.2, abs=1e-12)
        assert p == pytest.approx(0.5 * (ends[0] + ends[1]), abs=1e-9)
        assert rad == pytest.approx(0.5 * np.linalg.norm(ends[0] - ends[1]), abs=1e-9)
