"""The compiled kernels of the mp-QP solver against HiGHS and plain numpy (independent references)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from pwactl.mpqp.certified_lps import (KERNEL_OPTIMAL, TOLS, box_of, box_sides, facet_cuts, lp_max,
                                      redundancy_pass)
from pwactl.mpqp.region_geometry import (coincidence, first_containing, gap_along, has_opposite,
                                        ray_facets, violates)


def _random_polytope(rng, n, m, degenerate=False):
    """Unit rows, a box of half-width 2 (bounded), the origin strictly inside."""
    A = rng.standard_normal((m, n))
    if degenerate:                       # integer normals: many rows through one vertex, ties
        A = np.round(A)
        A = A[np.linalg.norm(A, axis=1) > 0]
    A /= np.linalg.norm(A, axis=1)[:, None]
    b = np.ones(A.shape[0]) if degenerate else rng.uniform(0.1, 1.0, A.shape[0])
    A = np.vstack([A, np.eye(n), -np.eye(n)])
    b = np.concatenate([b, np.full(2 * n, 2.0)])
    return np.ascontiguousarray(A), b


def _highs_max(c, A, b, A_eq=None, b_eq=None):
    res = linprog(-c, A_ub=A, b_ub=b, A_eq=A_eq, b_eq=b_eq, bounds=[(None, None)] * A.shape[1],
                  method="highs")
    assert res.status == 0
    return -res.fun


@pytest.mark.parametrize("degenerate", [False, True])
def test_lp_max_equals_highs(degenerate):
    """Certified optima equal HiGHS' (inequalities only, some rows skipped, and with one
    row held as an equality); almost every LP is certified."""
    rng = np.random.default_rng(7 if degenerate else 3)
    done = undecided = 0
    for _ in range(400):
        n = int(rng.integers(1, 6))
        A, b = _random_polytope(rng, n, int(rng.integers(n + 1, 25)), degenerate)
        m = A.shape[0]
        c = rng.standard_normal(n) if rng.random() < 0.7 else A[int(rng.integers(m))].copy()
        skip = rng.random(m) < 0.2
        skip[-2 * n:] = False                               # keep the box: bounded
        st, val, x = lp_max(c, A, b, skip, np.zeros(n), -1, TOLS)
        if st != KERNEL_OPTIMAL:
            undecided += 1
            continue
        done += 1
        assert val == pytest.approx(_highs_max(c, A[~skip], b[~skip]), abs=1e-8)
        assert np.all(A[~skip] @ x <= b[~skip] + 1e-8)
        # the facet of row 0 (a point on it: the origin pushed along its normal, if feasible)
        p = b[0] * A[0]
        if not skip[0] and np.all(A[~skip] @ p <= b[~skip] + 1e-12):
            st, val, x = lp_max(c, A, b, skip, p, 0, TOLS)
            if st == KERNEL_OPTIMAL:
                sel = ~skip
                sel[0] = False
                ref = _highs_max(c, A[sel], b[sel], A[:1], b[:1])
                assert val == pytest.approx(ref, abs=1e-8)
                assert abs(A[0] @ x - b[0]) <= 1e-9
    assert done >= 0.95 * (done + undecided)


def test_lp_max_reports_unbounded_as_undecided():
    A = np.array([[1.0, 0.0], [0.0, 1.0]])
    st, _, _ = lp_max(np.array([-1.0, 0.0]), A, np.ones(2), np.zeros(2, dtype=bool), np.zeros(2), -1,
                      TOLS)
    assert st != KERNEL_OPTIMAL


def test_redundancy_pass_matches_highs_row_by_row():
    """Rows the pass drops are redundant among the rows kept, rows it keeps are not
    (HiGHS); it stops only on rows it cannot decide, which the caller then handles."""
    rng = np.random.default_rng(11)
    for _ in range(60):
        n = int(rng.integers(2, 6))
        A, b = _random_polytope(rng, n, int(rng.integers(n + 2, 20)))
        keep = np.ones(A.shape[0], dtype=bool)
        order = np.arange(A.shape[0], dtype=np.int64)
        pos = 0
        undecided = set()
        while pos < order.size:
            pos, _ = redundancy_pass(A, b, keep, order, pos, np.zeros(n), 1.0, 1e-9, TOLS)
            undecided.add(int(pos))                      # stays (the caller's LP decides it)
            pos += 1
        for i in np.flatnonzero(keep):
            if i in undecided:
                continue
            sel = keep.copy()
            sel[i] = False
            assert _highs_max(A[i], np.vstack([A[sel], A[i]]),
                              np.concatenate([b[sel], [b[i] + 1.0]])) > b[i] + 1e-9
        # the kept rows describe the same polytope: each dropped row is implied
        for i in np.flatnonzero(~keep):
            assert _highs_max(A[i], A[keep], b[keep]) <= b[i] + 1e-7


def test_box_of_equals_highs():
    rng = np.random.default_rng(5)
    for _ in range(40):
        n = int(rng.integers(1, 6))
        A, b = _random_polytope(rng, n, int(rng.integers(n + 1, 15)))
        ok, lo, hi = box_of(A, b, np.zeros(n), TOLS)
        assert ok
        for j in range(n):
            e = np.zeros(n)
            e[j] = 1.0
            assert hi[j] == pytest.approx(_highs_max(e, A, b), abs=1e-8)
            assert lo[j] == pytest.approx(-_highs_max(-e, A, b), abs=1e-8)


def test_box_sides_certified_sides_equal_highs():
    """Every side box_sides certifies equals HiGHS' bound; on a polytope with a degenerate vertex
    (many nearly parallel rows through it) some sides may be uncertified, never wrong."""
    rng = np.random.default_rng(11)
    certified = 0
    for t in range(40):
        n = int(rng.integers(2, 6))
        A, b = _random_polytope(rng, n, int(rng.integers(n + 1, 15)))
        if t % 2:                      # rows nearly parallel to the first, through one vertex
            extra = A[0] + 1e-6 * rng.standard_normal((6, n))
            extra /= np.linalg.norm(extra, axis=1)[:, None]
            A, b = np.vstack([A, extra]), np.concatenate([b, extra @ (b[0] * A[0])])
        ok_lo, ok_hi, lo, hi = box_sides(A, b, np.zeros(n), TOLS)
        for j in range(n):
            e = np.zeros(n)
            e[j] = 1.0
            if ok_hi[j]:
                certified += 1
                assert hi[j] == pytest.approx(_highs_max(e, A, b), abs=1e-8)
            if ok_lo[j]:
                certified += 1
                assert lo[j] == pytest.approx(-_highs_max(-e, A, b), abs=1e-8)
        ok, lo2, hi2 = box_of(A, b, np.zeros(n), TOLS)
        assert ok == bool(ok_lo.all() and ok_hi.all())
    assert certified > 100


def test_facet_cuts_equal_highs():
    """A neighbour's row cuts the facet exactly when HiGHS' maximum over the facet exceeds
    the threshold; skipped rows are opposite or implied ones."""
    rng = np.random.default_rng(9)
    checked = 0
    for _ in range(80):
        n = int(rng.integers(2, 5))
        A, b = _random_polytope(rng, n, int(rng.integers(n + 2, 12)))
        r = 0
        p = b[r] * A[r]
        if not np.all(A @ p <= b + 1e-12):
            continue
        N, nb = _random_polytope(rng, n, 6)
        nb = nb + rng.uniform(-0.5, 0.5, nb.size)
        verdict = facet_cuts(A, b, r, A.shape[0], N, nb, 0.0, p, 1e-7, 1e-9, TOLS)
        sel = np.ones(A.shape[0], dtype=bool)
        sel[r] = False
        for j in range(N.shape[0]):
            if verdict[j] == 2:
                assert N[j] @ A[r] <= -1.0 + 1e-9 or np.any((A @ N[j] >= 1.0 - 1e-9) & (b <= nb[j] + 1e-7))
                continue
            if verdict[j] < 0:
                continue
            top = _highs_max(N[j], A[sel], b[sel], A[r:r + 1], b[r:r + 1])
            assert verdict[j] == int(top > nb[j] + 1e-7)
            checked += 1
    assert checked > 100


def test_point_tests_equal_numpy():
    rng = np.random.default_rng(2)
    rows, rhs = _random_polytope(rng, 3, 10)
    starts = np.array([0, 4, 10, rows.shape[0]], dtype=np.int64)
    for _ in range(300):
        x = rng.uniform(-2.5, 2.5, 3)
        a = rng.standard_normal(3)
        a /= np.linalg.norm(a)
        ins = [bool(np.all(rows[s:e] @ x <= rhs[s:e] + 1e-7)) for s, e in zip(starts[:-1], starts[1:])]
        expect = ins.index(True) if any(ins) else -1
        assert first_containing(rows, rhs, starts, 3, x, 1e-7) == expect
        assert violates(rows, rhs, x, 1e-7) == bool(np.any(rows @ x > rhs + 1e-7))
        viol = rows @ x - rhs
        bad = viol > 1e-7
        if not bad.any():
            ref = 0.0
        elif np.any(rows[bad] @ a >= 0):
            ref = np.inf
        else:
            ref = np.max(viol[bad] / -(rows[bad] @ a))
        assert gap_along(rows, rhs, x, a, 1e-7) == pytest.approx(ref, rel=1e-12)
    assert has_opposite(rows, rhs, -rows[2], -rhs[2], 1e-7, 1e-9)
    assert not has_opposite(rows, rhs, -rows[2], -rhs[2] + 1e-3, 1e-7, 1e-9)


def test_ray_facets_are_facets_and_coincidence_counts():
    rng = np.random.default_rng(4)
    for _ in range(30):
        n = int(rng.integers(2, 5))
        A, b = _random_polytope(rng, n, 10)
        facet = ray_facets(A, b, np.zeros(n), 1e-6)
        for i in np.flatnonzero(facet):                 # removing row i enlarges the polytope
            sel = np.ones(A.shape[0], dtype=bool)
            sel[i] = False
            assert _highs_max(A[i], A[sel], b[sel]) > b[i] + 1e-9
        A2, b2 = np.vstack([A, A[:2]]), np.concatenate([b, b[:2]])   # duplicates
        lo, hi = -2.0 * np.ones(n), 2.0 * np.ones(n)
        coinc, keep = coincidence(A2, b2, np.argsort(b2, kind="stable"), lo, hi, 1e-9, 1e-9)
        assert coinc[0] == 2 and coinc[1] == 2 and coinc[-1] == 2
        assert keep[:2].sum() + keep[-2:].sum() == 2    # one of each duplicate pair goes


def test_chebyshev_ball_equals_highs():
    """The compiled Chebyshev-ball LP: its certified radius equals HiGHS' optimum, its centre
    is a ball of that radius inside the polytope; empty sets give a negative radius."""
    from pwactl.mpqp.certified_lps import chebyshev_ball

    rng = np.random.default_rng(11)
    done = 0
    for trial in range(200):
        n = int(rng.integers(1, 6))
        A, b = _random_polytope(rng, n, int(rng.integers(n + 1, 20)), degenerate=trial % 3 == 0)
        if trial % 5 == 0:                      # shifted away from the origin: start infeasible
            s = rng.standard_normal(n)
            b = b + A @ s
        if trial % 7 == 0:                      # an empty set: two opposite rows that cross
            A = np.vstack([A, A[:1], -A[:1]])
            b = np.concatenate([b, [-0.5], [-0.5]])
        A = np.ascontiguousarray(A)
        st, centre, rad = chebyshev_ball(A, b, 1e7, TOLS)
        if st != KERNEL_OPTIMAL:
            continue
        done += 1
        Aub = np.hstack([A, np.ones((A.shape[0], 1))])
        ref = _highs_max(np.r_[np.zeros(n), 1.0], Aub, b)
        assert rad == pytest.approx(ref, abs=1e-8)
        assert np.all(A @ centre + rad <= b + 1e-8)
    assert done >= 180


def test_active_set_law_kernel_equals_numpy_kkt():
    """The compiled KKT solution of an active set equals the KKT system solved by numpy."""
    from pwactl.mpqp.region_geometry import active_set_law_kernel

    rng = np.random.default_rng(2)
    for _ in range(50):
        nz, nth, m = int(rng.integers(2, 7)), int(rng.integers(1, 5)), int(rng.integers(3, 12))
        M = rng.standard_normal((nz, nz))
        H = M @ M.T + 0.5 * np.eye(nz)
        f, F = rng.standard_normal(nz), rng.standard_normal((nz, nth))
        A, b, B = rng.standard_normal((m, nz)), rng.standard_normal(m), rng.standard_normal((m, nth))
        Hinv = np.linalg.inv(H)
        AHinv = A @ Hinv
        act = np.sort(rng.choice(m, size=int(rng.integers(1, min(nz, m) + 1)), replace=False))
        ok, K, k, L, l, P, p = active_set_law_kernel(AHinv @ A.T, B, AHinv @ F, b, AHinv @ f,
                                                     AHinv, -Hinv @ F, -Hinv @ f, act)
        assert ok
        th = rng.standard_normal(nth)
        # reference: the KKT system [H A_a'; A_a 0] [z; λ] = [-(f + Fθ); b_a + B_a θ]
        s = act.size
        KKT = np.block([[H, A[act].T], [A[act], np.zeros((s, s))]])
        sol = np.linalg.solve(KKT, np.r_[-(f + F @ th), b[act] + B[act] @ th])
        assert np.allclose(K @ th + k, sol[:nz], atol=1e-9)
        assert np.allclose(L @ th + l, sol[nz:], atol=1e-9)
        assert np.allclose(P @ th - p, A @ sol[:nz] - b - B @ th, atol=1e-9)


def test_farkas_boundary_certifies_only_infeasible_steps():
    """A constraint certified on the boundary of the feasible set: every parameter beyond its
    hyperplane is infeasible (checked by HiGHS), and a row outside the active rows' span, or
    with a positive coefficient, is not certified."""
    from pwactl.mpqp.region_geometry import farkas_boundary

    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(60):
        nz = int(rng.integers(2, 5))
        U = rng.standard_normal((nz - 1, nz))
        c_neg = -rng.uniform(0.2, 2.0, nz - 1)
        c_mix = c_neg.copy()
        c_mix[0] = 0.7
        rows = np.vstack([U, c_neg @ U, c_mix @ U, rng.standard_normal(nz)])
        A = rows / np.linalg.norm(rows, axis=1)[:, None]
        act = np.arange(nz - 1, dtype=np.int64)
        ok = farkas_boundary(np.ascontiguousarray(A), act, np.array([nz - 1, nz, nz + 1]), 1e-9)
        assert ok.tolist() == [True, False, False]
        # A_i z >= Σ c_j b_j on {A_act z <= b_act} (c <= 0), attained where the active rows are
        # tight: with b_i below that value the system is infeasible, above it feasible
        b_act = rng.uniform(-1, 1, nz - 1)
        z = np.linalg.lstsq(A[act], b_act, rcond=None)[0]
        bound = A[nz - 1] @ z                   # A_i z on the set where the active rows hold
        for delta, feasible in ((1e-3, True), (-1e-3, False)):
            res = linprog(np.zeros(nz), A_ub=np.vstack([A[act], A[nz - 1]]),
                          b_ub=np.r_[b_act, bound + delta], bounds=[(None, None)] * nz,
                          method="highs")
            assert (res.status == 0) == feasible
            checked += 1
    assert checked == 120


def test_qp_point_feasible_matches_numpy():
    from pwactl.mpqp.region_geometry import qp_point_feasible

    rng = np.random.default_rng(9)
    for _ in range(300):
        A = rng.standard_normal((int(rng.integers(1, 10)), int(rng.integers(1, 6))))
        x = rng.standard_normal(A.shape[1])
        bu = A @ x + rng.normal(0.0, 1e-6, A.shape[0])
        tol = 1e-6
        ref = bool(np.all(A @ x - bu <= tol * (1.0 + np.abs(bu)) * (1.0 + np.abs(x).max())))
        assert qp_point_feasible(A, x, bu, tol) == ref
    assert not qp_point_feasible(np.ones((2, 2)), np.array([np.nan, 0.0]), np.zeros(2), 1.0)


def test_facet_chebyshev_lp_is_the_frame_lp():
    """The facet Chebyshev LP built in one compiled call is, array for array, the LP of the
    facet's frame, and its solution is a ball of the facet (checked against HiGHS)."""
    from pwactl.geometry.lp import OPTIMAL, solve_lp_ineq
    from pwactl.mpqp.certified_lps import facet_chebyshev_lp
    from pwactl.mpqp.region_geometry import chebyshev_lp
    from pwactl.mpqp.regions import FacetFrame

    rng = np.random.default_rng(5)
    done = 0
    for _ in range(100):
        n = int(rng.integers(3, 6))
        A, b = _random_polytope(rng, n, int(rng.integers(n + 2, 18)))
        r = int(rng.integers(A.shape[0] - 2 * n))
        ok, p0, V, c, Ab, bb = facet_chebyshev_lp(A, b, r, 1e-9, 1e7)
        keep = np.arange(A.shape[0]) != r
        fr = FacetFrame(A[keep], b[keep], A[r], b[r])
        if not ok:
            assert fr.empty or fr.Ry.shape[0] == 0
            continue
        c2, A2, b2 = chebyshev_lp(np.ascontiguousarray(fr.Ry / fr.nrm[:, None]), fr.by / fr.nrm, 1e7)
        assert np.array_equal(c, c2) and np.array_equal(Ab, A2) and np.array_equal(bb, b2)
        assert np.array_equal(p0, fr.p0) and np.array_equal(V, fr.V)
        res = solve_lp_ineq(c, Ab, bb)
        assert res.status == OPTIMAL
        ref = _highs_max(-c, Ab, bb)
        assert -res.fun == pytest.approx(ref, abs=1e-6)
        done += 1
    assert done >= 80


def test_licq_bracket_agrees_with_eigenvalues():
    """licq_bracket says 1 only when the Gram matrix's smallest eigenvalue exceeds tol, 0 only
    when it is below tol, and decides (not -1) whenever that eigenvalue is clear of [tol/2, 2 tol];
    nearly dependent sets (a row plus a tiny perturbation of it) are included."""
    from pwactl.mpqp.region_geometry import licq_bracket

    rng = np.random.default_rng(13)
    tol = 1e-9
    seen = set()
    for t in range(400):
        nz = int(rng.integers(2, 7))
        A = rng.standard_normal((8, nz))
        if t % 2:
            A[1] = A[0] + 10.0 ** rng.uniform(-7, -2) * rng.standard_normal(nz)
        if t % 5 == 0:
            A[2] = A[0] + A[1]                       # exactly dependent
        A /= np.linalg.norm(A, axis=1)[:, None]
        s = int(rng.integers(1, nz + 2))
        act = np.sort(rng.choice(8, size=min(s, 8), replace=False)).astype(np.int64)
        U = A[act]
        ev = np.linalg.eigvalsh(U @ U.T)[0]
        v = licq_bracket(A, act, tol)
        seen.add(v)
        if v == 1:
            assert ev > tol
        elif v == 0:
            assert ev < tol
        else:
            assert v == -1 and 0.4 * tol <= ev <= 2.1 * tol
        if ev > 2.1 * tol or ev < 0.4 * tol:
            assert v != -1
    assert {0, 1} <= seen


def test_region_rows_is_the_composed_pipeline():
    """The fused region_rows equals assemble_region, numpy normalisation, the far-row filter and
    the parallel-row filter done step by step (on critical regions of a random mp-QP)."""
    from pwactl.mpqp.region_geometry import assemble_region, region_rows
    from pwactl.mpqp.regions import MPQPData, active_set_law, licq_holds

    rng = np.random.default_rng(17)
    nz, nth, m = 3, 3, 9
    M = rng.standard_normal((nz, nz))
    A = rng.standard_normal((m, nz))
    A /= np.linalg.norm(A, axis=1)[:, None]
    d = MPQPData(M @ M.T + np.eye(nz), rng.standard_normal(nz), rng.standard_normal((nz, nth)), A,
                 rng.uniform(0.5, 2.0, m), rng.standard_normal((m, nth)),
                 np.vstack([np.eye(nth), -np.eye(nth)]), np.ones(2 * nth))
    lo, hi = -np.ones(nth), np.ones(nth)
    compared = 0
    for act in [()] + [(i,) for i in range(m)] + [(i, j) for i in range(m) for j in range(i + 1, m)]:
        if not licq_holds(d, act):
            continue
        K, k, L, l, P, p = active_set_law(d, act)
        a = np.asarray(act, dtype=np.int64)
        args = (a, L, l, P, p, d.theta_A, d.theta_b, d.scale_row, d.rscale_row, d.absG, 1e-9)
        empty, deg, rows, rhs, kind, index = assemble_region(*args)
        out = region_rows(*args, lo, hi, True, 1e-9)
        assert out[0] == empty
        if empty:
            continue
        nr = np.linalg.norm(rows, axis=1)
        rows, rhs = rows / nr[:, None], rhs / nr
        far = (np.maximum(rows * hi, rows * lo).sum(axis=1) < rhs - 1e-9) & (kind != 2)
        rows, rhs, kind, index = rows[~far], rhs[~far], kind[~far], index[~far]
        coinc, keep = coincidence(rows, rhs, np.argsort(rhs, kind="stable"), lo, hi, 1e-9, 1e-9)
        rows, rhs, kind, index, coinc = rows[keep], rhs[keep], kind[keep], index[keep], coinc[keep]
        np.testing.assert_allclose(out[2], rows, rtol=0, atol=1e-14)
        np.testing.assert_allclose(out[3], rhs, rtol=0, atol=1e-14)
        assert np.array_equal(out[4], kind) and np.array_equal(out[5], index)
        assert np.array_equal(out[6], coinc) and out[1] == deg
        compared += 1
    assert compared > 10


def test_point_accepted_is_the_numpy_acceptance_test():
    """point_accepted equals solve_lp_ineq's numpy test of a DAQP point, on points just inside,
    just outside (absolute and relative violations) and with non-finite entries."""
    from pwactl.mpqp.certified_lps import point_accepted

    rng = np.random.default_rng(19)
    fast, tol = 1e-6, 1e-6
    outcomes = set()
    for t in range(600):
        n, m = int(rng.integers(1, 6)), int(rng.integers(1, 12))
        A = rng.standard_normal((m, n))
        x = rng.standard_normal(n) * 10.0 ** rng.uniform(-2, 4)
        b = A @ x + rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-9, -3, m) * (1 + abs(A @ x))
        if t % 17 == 0:
            x[0] = rng.choice([np.nan, np.inf, -np.inf])
        d = A.dot(x) - b
        ref = bool(d.max() <= fast or (np.all(np.isfinite(x)) and np.all(
            d <= tol * (1.0 + np.abs(b)) * (1.0 + np.abs(x).max()))))
        got = point_accepted(A, x, b, fast, tol)
        assert got == ref
        outcomes.add(ref)
    assert outcomes == {True, False}
