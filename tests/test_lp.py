"""The LP core agrees with HiGHS (scipy.optimize.linprog) on tiny LPs, statuses included."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.optimize import linprog

from pwactl.geometry import lp
from pwactl.geometry.lp import (INFEASIBLE, OPTIMAL, lp_counts, reset_lp_counts, solve_lp,
                                solve_lp_ineq, solve_qp)

from strategies import geometry_settings


def _highs(c, A, b):
    free = [(None, None)] * len(c)
    res = linprog(c, A_ub=A, b_ub=b, bounds=free, method="highs")
    if res.status not in (0, 3):
        # HiGHS' presolve may call a feasible unbounded LP "infeasible", or meet numerical
        # trouble (status 4): confirm without it
        res = linprog(c, A_ub=A, b_ub=b, bounds=free, method="highs",
                      options={"presolve": False})
    # "undecided": the oracle itself cannot decide this LP (the property tests skip it)
    return {0: "optimal", 2: "infeasible", 3: "unbounded"}.get(res.status, "undecided"), res


@st.composite
def tiny_lps(draw):
    """Random LPs (dim <= 6, rows <= 60): feasible bounded, infeasible or unbounded."""
    seed = draw(st.integers(0, 2**32 - 1))
    kind = draw(st.sampled_from(["bounded", "bounded", "infeasible", "unbounded", "degenerate"]))
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 7))
    m = int(rng.integers(n + 1, 61))
    A = rng.standard_normal((m, n))
    x0 = rng.standard_normal(n)
    b = A @ x0 + rng.uniform(0.01, 2.0, m)
    c = rng.standard_normal(n)
    if kind == "infeasible":
        a = rng.standard_normal(n)
        A = np.vstack([A, a, -a])
        b = np.concatenate([b, [a @ x0 - 1.0, -(a @ x0) - 0.5]])
    elif kind == "unbounded":
        A[:, 0] = np.abs(A[:, 0]) + 0.1  # -e0 is a recession direction
        c = np.zeros(n)
        c[0] = 1.0
    elif kind == "degenerate":
        # many rows through one vertex x0 and duplicated rows
        b[: m // 2] = A[: m // 2] @ x0
        A = np.vstack([A, A[:3]])
        b = np.concatenate([b, b[:3]])
    return c, A, b


@geometry_settings(400)
@given(tiny_lps())
def test_lp_core_agrees_with_highs(prob):
    c, A, b = prob
    status, ref = _highs(c, A, b)
    assume(status != "undecided")
    for res in (solve_lp_ineq(c, A.copy(), b.copy()), solve_lp(c, A, b)):
        assert res.status == status
        if status == "optimal":
            assert res.fun == pytest.approx(ref.fun, rel=1e-6, abs=1e-6)
            assert np.all(A @ res.x <= b + 1e-6 * (1 + np.abs(b)))


def test_fast_path_does_not_modify_inputs_and_counts():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((20, 4))
    b = np.ones(20) + A @ np.zeros(4)
    c = rng.standard_normal(4)
    A0, b0, c0 = A.copy(), b.copy(), c.copy()
    reset_lp_counts()
    solve_lp_ineq(c, A, b)
    A.setflags(write=False)  # read-only input (as Polytope arrays are) must work too
    solve_lp_ineq(c, A, b)
    assert np.array_equal(A, A0) and np.array_equal(b, b0) and np.array_equal(c, c0)
    assert lp_counts().get("daqp", 0) + lp_counts().get("highs", 0) == 2


def test_fast_path_falls_back_to_highs_when_daqp_point_is_bad(monkeypatch):
    """A returned point violating the rows is not trusted: HiGHS re-solves."""
    A = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]])
    b = np.array([1.0, 1.0, 0.0])
    c = np.array([-1.0, -1.0])

    def liar(H, c, A, bu, bl, sense, **kw):
        return np.array([5.0, 5.0]), 0.0, 1, {"lam": np.zeros(A.shape[0])}

    monkeypatch.setattr(lp, "_daqp_solve", liar)
    reset_lp_counts()
    res = solve_lp_ineq(c, A, b)
    assert res.status == "optimal" and res.backend == "highs"
    assert res.fun == pytest.approx(-2.0)
    assert lp_counts()["highs"] == 1


def test_qp_matches_closed_form():
    H = np.diag([2.0, 4.0])
    f = np.array([-2.0, -4.0])  # unconstrained optimum (1, 1)
    res = solve_qp(H, f, A_ub=np.array([[1.0, 1.0]]), b_ub=np.array([1.0]))
    # min (x-1)^2 + 2(y-1)^2 s.t. x + y <= 1  ->  x = 1/3, y = 2/3
    assert res.status == "optimal"
    assert np.allclose(res.x, [1 / 3, 2 / 3], atol=1e-6)


@geometry_settings(400)
@given(tiny_lps())
def test_certificate_verdicts_agree_with_highs(prob):
    """certify_infeasible_or_unbounded (DAQP phase one / ray + numpy check) never contradicts
    HiGHS: on a feasible bounded LP it returns None, otherwise the right status or None."""
    c, A, b = prob
    status, _ = _highs(c, A, b)
    assume(status != "undecided")
    cert = lp.certify_infeasible_or_unbounded(c, A, b)
    if status == "optimal":
        assert cert is None
    elif cert is not None:
        assert cert.status == status and cert.backend == "daqp-cert"


def test_certificates_replace_highs_on_most_infeasible_and_unbounded_lps():
    """The fast path decides DAQP's infeasible/unbounded verdicts without HiGHS in most cases."""
    rng = np.random.default_rng(7)
    certified = {"infeasible": 0, "unbounded": 0}
    for k in range(200):
        n = int(rng.integers(1, 7))
        m = int(rng.integers(n + 1, 41))
        A = rng.standard_normal((m, n))
        x0 = rng.standard_normal(n)
        b = A @ x0 + rng.uniform(0.01, 2.0, m)
        if k % 2:
            a = rng.standard_normal(n)
            A = np.vstack([A, a, -a])
            b = np.concatenate([b, [a @ x0 - 1.0, -(a @ x0) - 0.5]])
            c, want = rng.standard_normal(n), "infeasible"
        else:
            A[:, 0] = np.abs(A[:, 0]) + 0.1
            c, want = np.eye(n)[0], "unbounded"
        res = solve_lp_ineq(c, A, b)
        assert res.status == want == _highs(c, A, b)[0]
        certified[want] += res.backend == "daqp-cert"
    assert certified["infeasible"] >= 90 and certified["unbounded"] >= 90


@geometry_settings(200)
@given(tiny_lps(), st.integers(0, 2**32 - 1))
def test_general_wrapper_with_bounds_and_equalities_agrees_with_highs(prob, seed):
    c, A, b = prob
    rng = np.random.default_rng(seed)
    n = c.size
    lb = np.where(rng.uniform(size=n) < 0.5, -rng.uniform(0.5, 3, n), -np.inf)
    ub = np.where(rng.uniform(size=n) < 0.5, rng.uniform(0.5, 3, n), np.inf)
    Aeq = rng.standard_normal((1, n)) if rng.uniform() < 0.5 else None
    beq = None if Aeq is None else rng.standard_normal(1)
    ref = linprog(c, A_ub=A, b_ub=b, A_eq=Aeq, b_eq=beq, bounds=list(zip(
        np.where(np.isfinite(lb), lb, None), np.where(np.isfinite(ub), ub, None))), method="highs")
    assume(ref.status in (0, 2, 3))  # status 4: the oracle met numerical trouble
    status = {0: "optimal", 2: "infeasible", 3: "unbounded"}[ref.status]
    res = solve_lp(c, A, b, Aeq, beq, lb, ub)
    if status == "infeasible" and res.status == "unbounded":
        # HiGHS' presolve may report "infeasible or unbounded" as infeasible: check feasibility
        feas = linprog(np.zeros(n), A_ub=A, b_ub=b, A_eq=Aeq, b_eq=beq, bounds=list(zip(
            np.where(np.isfinite(lb), lb, None), np.where(np.isfinite(ub), ub, None))),
            method="highs")
        assert feas.status == 0
        return
    assert res.status == status
    if status == "optimal":
        assert res.fun == pytest.approx(ref.fun, rel=1e-6, abs=1e-6)


def test_highs_status_unknown_on_an_infeasible_lp_is_decided_by_the_relaxation():
    """A 5-variable LP of a robust delay-aware synthesis: HiGHS answers "model status
    unknown" with every method, yet the LP is infeasible by 5e-4 (the relaxed LP's optimum
    and, independently, clarabel say so).  It must come back INFEASIBLE, not raise."""
    import cvxpy as cp

    data = np.load(Path(__file__).parent / "data" / "highs_unknown_lp.npz")
    c, A, b = data["c"], data["A"], data["b"]
    z = cp.Variable(c.size)
    prob = cp.Problem(cp.Minimize(c @ z), [A @ z <= b])
    prob.solve(solver="CLARABEL")
    assert prob.status == "infeasible"
    assert solve_lp(c, A, b, backend="highs").status == INFEASIBLE
    assert solve_lp(c, A, b).status == INFEASIBLE
    # relaxed by 1e-3 it is feasible, and then solved
    assert solve_lp(c, A, b + 1e-3, backend="highs").status == OPTIMAL
