"""Textbook explicit MPC (double integrator): region counts against an independent
brute-force active-set enumeration written here (none of pwactl's geometry or mp-QP
code: the enumeration's many small LPs are solved by calling DAQP directly, and every
region it accepts is confirmed by an independent HiGHS LP)."""

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linprog

from pwactl.law.linear_mpc import condensed_mpqp, prediction_matrices
from pwactl.mpqp import solve_mpqp

A_DI = np.array([[1.0, 1.0], [0.0, 1.0]])
B_DI = np.array([[0.5], [1.0]])


def _daqp_lp(c, A_ub, b_ub, eq_rows=()):
    """min c'x s.t. A_ub x <= b_ub (rows in eq_rows as equalities): (status, x, value)."""
    import daqp

    n = c.size
    bl = np.full(b_ub.size, -1e30)
    sense = np.zeros(b_ub.size, dtype=np.int32)
    for i in eq_rows:
        bl[i] = b_ub[i]
        sense[i] = 5
    x, fval, flag, _ = daqp.solve(np.zeros((n, n)), np.ascontiguousarray(c, dtype=float),
                                  np.ascontiguousarray(A_ub, dtype=float),
                                  np.ascontiguousarray(b_ub, dtype=float), bl, sense)
    if flag in (1, 2):
        return "optimal", np.asarray(x), float(c @ x)
    if flag == -1:
        return "infeasible", None, np.inf
    raise AssertionError(f"oracle LP failed (DAQP flag {flag})")


def _feasible_equalities(S, A, b, B, thA, thb):
    """Is there (z, θ) with A_S z = b_S + B_S θ, A z <= b + Bθ, θ ∈ Θ?"""
    nz, nth = A.shape[1], B.shape[1]
    A_ub = np.vstack([np.hstack([A, -B]), np.hstack([np.zeros((thA.shape[0], nz)), thA])])
    b_ub = np.concatenate([b, thb])
    return _daqp_lp(np.zeros(nz + nth), A_ub, b_ub, eq_rows=S)[0] == "optimal"


def _region_rows(S, H, f, F, A, b, B, thA, thb):
    """Rows (unit norm) of the critical region of S, None if LICQ fails or it is empty."""
    S = list(S)
    nth = F.shape[1]
    Hi = np.linalg.inv(H)
    if S:
        As = A[S]
        if np.linalg.matrix_rank(As, tol=1e-9) < len(S):
            return None
        M = As @ Hi @ As.T
        L = -np.linalg.solve(M, B[S] + As @ Hi @ F)
        l = -np.linalg.solve(M, b[S] + As @ Hi @ f)
        K = -Hi @ (F + As.T @ L)
        k = -Hi @ (f + As.T @ l)
    else:
        L, l = np.zeros((0, nth)), np.zeros(0)
        K, k = -Hi @ F, -Hi @ f
    rows = np.vstack([-L, A @ K - B, thA])
    rhs = np.concatenate([l, b - A @ k, thb])
    nr = np.linalg.norm(rows, axis=1)
    zero = nr < 1e-10
    if np.any(rhs[zero] < -1e-9):
        return None
    return rows[~zero] / nr[~zero, None], rhs[~zero] / nr[~zero]


def _chebyshev_radius(rows, rhs, highs=False):
    nth = rows.shape[1]
    c = np.zeros(nth + 1)
    c[-1] = -1.0
    Ab = np.hstack([rows, np.ones((rows.shape[0], 1))])
    if highs:
        res = linprog(c, A_ub=Ab, b_ub=rhs, bounds=[(None, None)] * nth + [(None, 1e3)],
                      method="highs")
        return -res.fun if res.status == 0 else -np.inf
    Ab = np.vstack([Ab, np.append(np.zeros(nth), 1.0)])
    st, _, val = _daqp_lp(c, Ab, np.append(rhs, 1e3))
    return -val if st == "optimal" else -np.inf


def _full_dim_region(S, H, f, F, A, b, B, thA, thb):
    """Critical region of S (LICQ by rank) is full-dimensional (Chebyshev radius > 1e-6)."""
    rr = _region_rows(S, H, f, F, A, b, B, thA, thb)
    if rr is None or not _chebyshev_radius(*rr) > 1e-6:
        return False
    assert _chebyshev_radius(*rr, highs=True) > 1e-6, f"DAQP and HiGHS disagree on {S}"
    return True


def brute_force_active_sets(H, f, F, A, b, B, thA, thb):
    """All active sets of size <= nz with LICQ and a full-dimensional critical region.

    Level-wise enumeration: a set is examined only when all its subsets one smaller
    are feasible as equality sets with linearly independent rows (an infeasible or
    rank-deficient set has only infeasible or rank-deficient supersets).
    """
    m, nz = A.shape
    feasible = {()}
    level = [()]
    found = [()] if _full_dim_region((), H, f, F, A, b, B, thA, thb) else []
    for size in range(1, nz + 1):
        cands = set()
        for S in level:
            for i in range((S[-1] + 1) if S else 0, m):
                T = S + (i,)
                if all(T[:j] + T[j + 1:] in feasible for j in range(len(T))):
                    cands.add(T)
        level = []
        for T in sorted(cands):
            if np.linalg.matrix_rank(A[list(T)], tol=1e-9) < len(T):
                continue
            if _feasible_equalities(T, A, b, B, thA, thb):
                feasible.add(T)
                level.append(T)
                if _full_dim_region(T, H, f, F, A, b, B, thA, thb):
                    found.append(T)
    return found


def _dare(R):
    return scipy.linalg.solve_discrete_are(A_DI, B_DI, np.eye(2), np.atleast_2d(R))


CASES = [(N, R, term) for N in range(2, 7) for R, term in ((1.0, "Q"), (0.1, "dare"))]


@pytest.mark.parametrize("N,R,term", CASES)
def test_double_integrator_region_count_matches_brute_force(N, R, term):
    P = np.eye(2) if term == "Q" else _dare(R)
    H, f, F, A, b, B, Th = condensed_mpqp(A_DI, B_DI, np.eye(2), R, P, N, -5.0, 5.0, -1.0, 1.0)
    sol = solve_mpqp(H, f, F, A, b, B, Th)
    expected = brute_force_active_sets(H, f, F, A, b, B, Th.A, Th.b)
    assert len(sol.regions) == len(expected)
    assert sorted(r.active for r in sol.regions) == sorted(expected)
    assert sol.counters.get("unresolved_facets", 0) == 0


def test_prediction_matrices_reproduce_simulation():
    rng = np.random.default_rng(1)
    Sx, Su = prediction_matrices(A_DI, B_DI, 4)
    x0, U = rng.standard_normal(2), rng.standard_normal(4)
    x, xs = x0, []
    for u in U:
        x = A_DI @ x + B_DI[:, 0] * u
        xs.append(x)
    assert np.allclose(Sx @ x0 + Su @ U, np.concatenate(xs))


def test_condensed_cost_equals_simulated_cost():
    rng = np.random.default_rng(2)
    Q, R, P = np.diag([1.0, 2.0]), np.array([[0.3]]), np.diag([3.0, 1.0])
    H, f, F, A, b, B, Th = condensed_mpqp(A_DI, B_DI, Q, R, P, 3, -5, 5, -1, 1)
    x0, U = rng.standard_normal(2), rng.standard_normal(3)
    x, J = x0, 0.0
    for k, u in enumerate(U):
        J += x @ Q @ x + R[0, 0] * u * u
        x = A_DI @ x + B_DI[:, 0] * u
    J += x @ P @ x
    Sx, _ = prediction_matrices(A_DI, B_DI, 3)
    Qbar = scipy.linalg.block_diag(Q, Q, P)
    const = x0 @ (Q + Sx.T @ Qbar @ Sx) @ x0
    assert np.isclose(0.5 * U @ H @ U + (f + F @ x0) @ U + const, J)
    # constraints: rows hold exactly when inputs and predicted states are in bounds
    Xs = Sx @ x0 + prediction_matrices(A_DI, B_DI, 3)[1] @ U
    inside = np.all(np.abs(U) <= 1) and np.all(np.abs(Xs) <= 5)
    assert bool(np.all(A @ U <= b + B @ x0)) == inside
