"""The explicit law equals a direct QP solve of each piece's one-step problem."""

import dataclasses

import cvxpy as cp
import numpy as np
import pytest

import pwactl
from pwactl.controller import Controller
from pwactl.geometry.operations import chebyshev_ball, intersect, minimal
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import CONTAIN_TOL
from pwactl.law.region_law import explicit_law
from pwactl.model import Mode, Phase
from pwactl.reach.preset import pre_set
from pwactl.results import PhaseLayers, Piece, StepRow

from test_store import SPECS, hand_layers


def multi_mode_layers(problem, phase_name, steps, per_layer=6):
    """Layers from pre-sets under every mode of every piece below (capped per layer)."""
    phase = problem.phase(phase_name)
    modes = [i for i, md in enumerate(problem.modes) if md.name in phase.modes]
    layers = [(Piece(minimal(intersect(phase.target, phase.X)), 0, -1, -1),)]
    rows = []
    for j in range(1, steps + 1):
        new = []
        for k, below in enumerate(layers[-1]):
            for i in modes:
                P = pre_set(problem, phase, i, below)
                if chebyshev_ball(P)[1] > 1e-3 and len(new) < per_layer:
                    new.append(Piece(P, j, i, k))
        layers.append(tuple(new))
        rows.append(StepRow(j, len(new), 0, 0, len(new), sum(map(len, layers[1:])), 0.0, "none",
                            0, 0.0))
    return PhaseLayers(phase_name, tuple(layers), tuple(rows), "max_steps", None)


def two_input_problem():
    """The double integrator with a second input acting on the velocity (m = 2)."""
    base = pwactl.load_spec(SPECS / "double_integrator.toml")
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5, 0.0], [1.0, 0.4]])
    mode = Mode("linear", A, B, np.array([0.02, -0.01]), Polytope.universe(2))
    X = Polytope.from_box([-5, -5], [5, 5])
    U = Polytope.from_box([-1, -0.5], [1, 0.5])
    mixed = Polytope(np.array([[0.0, 0.0, 1.0, 1.0]]), np.array([1.2]))  # u1 + u2 <= 1.2
    cons = intersect(Polytope(np.hstack([X.A, np.zeros((4, 2))]), X.b),
                     Polytope(np.hstack([np.zeros((4, 2)), U.A]), U.b), mixed)
    old = base.phases[0]
    cost = dataclasses.replace(old.cost, R=np.diag([0.1, 0.3]), u_ref=np.array([0.05, 0.0]),
                               x_ref=np.array([0.1, 0.0]), P=np.array([[2.0, 0.3], [0.3, 1.0]]))
    phase = Phase(old.name, old.modes, cons, X, U, old.target, cost, old.stop, None)
    return dataclasses.replace(base, inputs=("u1", "u2"), modes=(mode,), phases=(phase,))


def qp_reference(problem, phase, mode, successor, x):
    """The one-step QP at one state, solved by cvxpy + Clarabel (independent of the mp-QP)."""
    n, m = problem.n, problem.m
    md = problem.modes[mode]
    u = cp.Variable(m)
    xp = md.A @ x + md.B.reshape(n, m) @ u + md.f
    C = phase.constraints
    cons = [successor.A @ xp <= successor.b, C.A[:, :n] @ x + C.A[:, n:] @ u <= C.b]
    c = phase.cost
    obj = cp.quad_form(xp - c.x_ref, c.P) + cp.quad_form(u - c.u_ref, c.R)
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert prob.status == cp.OPTIMAL
    return np.asarray(u.value)


def check_against_qp(problem, pl, law, samples, seed):
    phase = problem.phase(pl.phase)
    ctrl = Controller(problem, {pl.phase: law})
    rng = np.random.default_rng(seed)
    lo = np.array([-5.0] * problem.n)
    X = rng.uniform(lo, -lo, (samples * 20, problem.n))
    res = ctrl.evaluate(X)
    inside = np.flatnonzero(res.region >= 0)[:samples]
    assert inside.size >= samples // 2
    worst = 0.0
    for i in inside:
        r = res.region[i]
        succ = pl.layers[law.layer[r] - 1][law.successor[r]].polytope
        piece = pl.layers[law.layer[r]][law.piece[r]]
        assert piece.polytope.contains_point(X[i])
        u_ref = qp_reference(problem, phase, law.mode[r], succ, X[i])
        worst = max(worst, np.abs(res.u[i] - u_ref).max())
    assert worst <= 1e-6, worst


def test_double_integrator_law_equals_qp():
    problem = pwactl.load_spec(SPECS / "double_integrator.toml")
    pl = hand_layers(problem, "regulate", 5)
    law = explicit_law(problem, pl)
    assert np.all(np.diff(law.layer) >= 0) and law.layer.min() == 1
    assert law.F.shape == (len(law), 1, 2) and law.G.shape == (len(law), 1)
    check_against_qp(problem, pl, law, 60, seed=1)


def test_pwa_law_equals_qp():
    problem = pwactl.load_spec(SPECS / "pwa_sincos.toml")
    pl = multi_mode_layers(problem, "steer", 3)
    law = explicit_law(problem, pl)
    assert set(law.mode.tolist()) == {0, 1}
    check_against_qp(problem, pl, law, 60, seed=2)


def test_two_input_law_equals_qp():
    problem = two_input_problem()
    pl = hand_layers(problem, "regulate", 3)
    law = explicit_law(problem, pl)
    assert law.F.shape[1:] == (2, 2)
    check_against_qp(problem, pl, law, 60, seed=3)


def test_regions_cover_each_piece_without_overlap():
    problem = pwactl.load_spec(SPECS / "pwa_sincos.toml")
    pl = multi_mode_layers(problem, "steer", 2)
    law = explicit_law(problem, pl)
    rng = np.random.default_rng(4)
    for j in range(1, len(pl.layers)):
        for k, piece in enumerate(pl.layers[j]):
            mine = np.flatnonzero((law.layer == j) & (law.piece == k))
            X = rng.uniform(-10, 10, (20000, 2))
            X = X[piece.polytope.contains_points(X, tol=-1e-6)]  # strictly inside the piece
            hits = np.array([law.regions[r].contains_points(X, tol=-1e-9) for r in mine])
            assert np.all(hits.sum(axis=0) <= 1)  # interiors pairwise disjoint
            loose = np.array([law.regions[r].contains_points(X) for r in mine])
            assert np.all(loose.any(axis=0))  # the piece is covered


def test_piece_with_no_full_dimensional_region_is_skipped():
    problem = pwactl.load_spec(SPECS / "double_integrator.toml")
    pl = hand_layers(problem, "regulate", 1)
    flat = Polytope(np.array([[1.0, 0], [-1.0, 0], [0, 1.0], [0, -1.0]]), np.array([0, 0, 1, 1]))
    layers = (pl.layers[0], pl.layers[1] + (Piece(flat, 1, 0, 0),))
    law = explicit_law(problem, PhaseLayers(pl.phase, layers, pl.diagnostics, "max_steps"))
    assert 1 not in law.piece.tolist()
    with pytest.raises(KeyError):
        explicit_law(problem, PhaseLayers("nope", layers, (), "max_steps"))


def test_law_on_two_worker_processes_equals_the_serial_law():
    from pwactl.parallel import make_executor

    problem = pwactl.load_spec(SPECS / "pwa_sincos.toml")
    pl = multi_mode_layers(problem, "steer", 3)
    serial = explicit_law(problem, pl)
    ex = make_executor(2)
    try:
        par = explicit_law(problem, pl, executor=ex)
        # all phases in one run, largest pieces first (a one-phase result here)
        from pwactl.law.region_law import explicit_laws
        from pwactl.results import SynthesisResult

        together = explicit_laws(problem, SynthesisResult(problem, (pl,)), executor=ex)["steer"]
    finally:
        ex.close()
    assert len(par) == len(serial) > 0
    # the regions' Chebyshev balls and boxes, computed with the law on the workers, are what
    # the writer computes from the regions themselves
    from pwactl.scaling import Scaling
    from pwactl.law.table import law_geometry

    in_writer = law_geometry(dataclasses.replace(serial, geometry=None),
                             Scaling.from_problem(problem))
    for law in (par, together):
        for name in ("F", "G", "layer", "mode", "piece", "successor"):
            np.testing.assert_array_equal(getattr(law, name), getattr(serial, name), err_msg=name)
        for attr in ("rows", "b", "offsets"):
            np.testing.assert_array_equal(getattr(law.regions, attr), getattr(serial.regions, attr))
        for got, want in zip(law_geometry(law), in_writer):
            np.testing.assert_array_equal(got, want)
    centre, radius, lo, hi = in_writer
    for r, P in enumerate(serial.regions):  # each box holds its region's ball
        assert radius[r] > 0 and P.contains_points(centre[r][None, :])[0]
        tol = CONTAIN_TOL * (1.0 + np.abs(centre[r]))  # the LPs' accuracy
        assert np.all(lo[r] <= centre[r] - radius[r] + tol)
        assert np.all(centre[r] + radius[r] <= hi[r] + tol)


@pytest.mark.parametrize("workers", [1, 2])
def test_law_solved_during_the_synthesis_equals_the_law_solved_after_it(workers):
    from pwactl.law.region_law import LawDuringSynthesis, explicit_laws, unsolved_pieces
    from pwactl.reach import synthesize

    problem = pwactl.load_spec(SPECS / "powertrain.toml")
    work = LawDuringSynthesis()
    result = synthesize(problem, max_steps=11, workers=workers, side_work=work)
    assert unsolved_pieces(result, work.solved) == 0
    during = explicit_laws(problem, result, solved=work.solved)
    after = explicit_laws(problem, synthesize(problem, max_steps=11, workers=1))
    # a part solved during the synthesis, the rest after it (e.g. layers from a checkpoint)
    partly = {name: {key: v for key, v in got.items() if key[0] % 2 == 0}
              for name, got in work.solved.items()}
    assert 0 < unsolved_pieces(result, partly) < sum(ph.n_pieces for ph in result.phases)
    mixed = explicit_laws(problem, result, solved=partly)
    assert during.keys() == after.keys() == {"approach", "contact"}
    for name in after:
        assert len(after[name]) > 0
        for law in (during[name], mixed[name]):
            for attr in ("F", "G", "layer", "mode", "piece", "successor"):
                np.testing.assert_array_equal(getattr(law, attr), getattr(after[name], attr))
            for attr in ("rows", "b", "offsets"):
                np.testing.assert_array_equal(getattr(law.regions, attr),
                                              getattr(after[name].regions, attr))


# a thin law region of the powertrain (approach, layer 8) in state units: the axes' ranges
# differ by four orders of magnitude, and the Chebyshev/box LPs solved there called it empty
_THIN_A = np.array([
    [-1.6633761967514858e-03, 1.9952528694946774e-02, -9.9979954433137852e-01, -3.0546247444158867e-05],
    [1.1577966896503843e-03, -1.3892884187794465e-02, 9.9990281881123011e-01, 1.4461199710934255e-05],
    [-1.0908740760583306e-03, 1.3088697377368612e-02, -9.9991374418802137e-01, -1.3364360014726712e-05],
    [0.0, 1.0, 0.0, 0.0],
    [1.5240380218546792e-03, -1.8282508325070255e-02, 9.9983169857450271e-01, 4.1509954230607398e-05],
    [0.0, 0.0, 1.0, 0.0]])
_THIN_B = np.array([-3.0072838984987919e-02, 2.9746372034249447e-02, -2.9812932383853560e-02,
                    4.9999999999999993e+01, 3.0314183125164602e-02, 3.0000000000000002e-02])
_CX = np.array([360.0, 30.0, 0.03, 65.0])
_SX = np.array([360.0, 30.0, 0.11, 85.0])


def test_region_geometry_of_a_badly_scaled_region_matches_highs():
    from scipy.optimize import linprog

    from pwactl.law.table import region_geometry

    # the powertrain's state box, as the problem's constraints bound every region
    box_A = np.vstack([np.eye(4), -np.eye(4)])
    box_b = np.concatenate([_CX + _SX, -(_CX - _SX)])
    P = Polytope(np.vstack([_THIN_A, box_A]), np.concatenate([_THIN_B, box_b]))
    centre, radius, lo, hi = region_geometry(P, _CX, _SX)
    # HiGHS in state units, with its own presolve and scaling
    ref_lo, ref_hi = np.empty(4), np.empty(4)
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1.0
        ref_lo[j] = linprog(e, A_ub=P.A, b_ub=P.b, bounds=(None, None), method="highs").fun
        ref_hi[j] = -linprog(-e, A_ub=P.A, b_ub=P.b, bounds=(None, None), method="highs").fun
    norms = np.linalg.norm(P.A, axis=1)
    ch = linprog(np.r_[np.zeros(4), -1.0], A_ub=np.hstack([P.A, norms[:, None]]), b_ub=P.b,
                 bounds=(None, None), method="highs")
    assert ch.status == 0 and -ch.fun > 0  # a full-dimensional region
    np.testing.assert_allclose(lo, ref_lo, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(hi, ref_hi, rtol=1e-7, atol=1e-9)
    assert radius == pytest.approx(-ch.fun, rel=1e-5, abs=1e-10)
    assert P.contains_points(centre[None, :], 0.0)[0]
