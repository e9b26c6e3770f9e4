"""Supervisor sequence, bumpless transfer and the LQ on the hand-built powertrain."""

import numpy as np
import pytest

from pwactl.geometry.polytope import Polytope
from pwactl.sim.closed_loop import run_closed_loop
from pwactl.sim.plant import HybridPlant
from pwactl.sim.scenario import InputSaturation, Scenario
from pwactl.sim.supervisor import LQOnly, PhaseSupervisor
from test_sim_models import P, powertrain_problem


class _Eval:
    def __init__(self, u, region):
        self.u, self.region = u, region


class FakeController:
    """Test double of the stored controller: per phase a set K_N and an affine law on it."""

    def __init__(self, sets, laws):
        self.sets, self.laws, self.calls = sets, laws, []

    def evaluate(self, X, phase=None):
        X = np.atleast_2d(X)
        self.calls.append(phase)
        inside = self.sets[phase].contains_points(X)
        u = np.full((X.shape[0], 1), np.nan)
        u[inside, 0] = [self.laws[phase](x) for x in X[inside]]
        return _Eval(u, np.where(inside, 0, -1))


def _box_theta(lo, hi):
    e = np.array([0.0, 0.0, 1.0, 0.0])
    return Polytope([e, -e], [hi, -lo])


def _setup():
    pb = powertrain_problem()
    sc = Scenario.from_problem(pb)
    lq = sc.make_lq(pb)
    sat = InputSaturation(pb.phases[-1].U)
    return pb, sc, lq, sat


def test_supervisor_sequence_on_scripted_states():
    pb, sc, lq, sat = _setup()
    a = P["alpha"]
    ctrl = FakeController({"approach": _box_theta(-0.04, a), "contact": _box_theta(a - 0.001, 0.14)},
                          {"approach": lambda x: 5.0, "contact": lambda x: 7.0})
    sup = PhaseSupervisor(pb, sc, ctrl, lq, sat)
    in_app_target = np.array([12 * 30.2, 30.0, a - 0.002, 0.0])   # in approach target, outside K_N(contact)
    assert pb.phase("approach").target.contains_point(in_app_target)
    # contact target: co+ steady at ~1.5 m/s^2 (equal accelerations, zero relative speed)
    th = a + (P["J_l"] * 1.5 / P["r"] + P["b_l"] * 30.0) / P["k"]
    Tm = P["J_m"] * 12 * 1.5 / P["r"] + P["k"] * (th - a) / 12
    in_con_target = np.array([12 * 30.0, 30.0, th, Tm])
    assert pb.phase("contact").target.contains_point(in_con_target)
    script = [
        (np.array([360.0, 30.0, -0.0444, -20.0]), "backup:approach"),   # outside K_N(approach)
        (np.array([360.0, 30.0, -0.035, 0.0]), "law:approach"),
        (np.array([360.0, 30.0, 0.0, 0.0]), "law:approach"),
        (in_app_target, "backup:contact"),                              # target 1 reached
        (np.array([12 * 30.1, 30.0, a - 0.0005, 0.0]), "law:contact"),
        (in_con_target, "lq"),                                          # target 2 reached
        (in_con_target, "lq"),
    ]
    us = []
    for k, (x, label) in enumerate(script):
        us.append(sup(k * pb.Ts, x)[0])
        assert sup.label == label, k
    assert sup.tracker.reached == {"approach": 3 * pb.Ts, "contact": 5 * pb.Ts}
    assert [s[2] for s in sup.switches] == ["backup:approach", "law:approach", "backup:contact",
                                            "law:contact", "lq"]
    assert us[1] == us[2] == 5.0 and us[4] == 7.0
    # bumpless: the first LQ output at each hand-over equals the previous input
    assert us[3] == pytest.approx(us[2], abs=1e-9)
    assert us[5] == pytest.approx(us[4], abs=1e-9)
    assert us[0] == pytest.approx(-20.0, abs=1e-9)     # from the input held before t = 0


def test_closed_loop_switches_are_bumpless_and_laws_are_used():
    pb, sc, lq, sat = _setup()
    a = P["alpha"]
    # approach law: a crude P-law on theta_d (good enough to cross the gap), K_N = upper gap half
    ctrl = FakeController({"approach": _box_theta(-0.01, a), "contact": _box_theta(a - 0.005, 0.14)},
                          {"approach": lambda x: float(np.clip(-2000 * (x[2] - a + 0.01), -200, 150)),
                           "contact": lambda x: 30.0})
    plant = HybridPlant(pb)
    sup = PhaseSupervisor(pb, sc, ctrl, lq, sat)
    tr = run_closed_loop(plant, sup, sc.x0, 0.4, pb.Ts, sc.u_before)
    labels = [s[2] for s in tr.controller_switches]
    assert labels[0] == "backup:approach" and "law:approach" in labels
    # every hand-over to the LQ keeps u continuous
    for t, old, new in tr.controller_switches:
        if old is not None and not old.startswith("backup") and old != "lq" and \
                (new == "lq" or new.startswith("backup")):
            k = int(round(t / pb.Ts))
            assert tr.sample_u[k, 0] == pytest.approx(tr.sample_u[k - 1, 0], abs=1e-9)
    assert np.all(tr.sample_u >= -200 - 1e-12) and np.all(tr.sample_u <= 150 + 1e-12)


def test_lq_tracks_the_acceleration_request():
    pb, sc, lq, sat = _setup()
    assert np.max(np.abs(lq.closed_loop_eigenvalues)) <= 1 + 1e-9
    th = P["alpha"] + P["b_l"] * 30.0 / P["k"]          # co+, steady speed, no acceleration
    x0 = np.array([360.0, 30.0, th, P["k"] * (th - P["alpha"]) / 12])
    tr = run_closed_loop(HybridPlant(pb), LQOnly(pb, sc, lq, sat), x0, 3.0, pb.Ts, x0[[3]])
    # independent: the acceleration from finite differences of the load speed
    k = tr.sample_t > 2.5
    acc = P["r"] * np.gradient(tr.sample_x[:, 1], pb.Ts)[k]
    assert np.all(np.abs(acc - 1.5) < 0.1)


class LawController:
    """A one-region PiecewiseAffineLaw per phase, located exactly (no tolerance)."""

    def __init__(self, laws):
        self.laws = laws

    def evaluate(self, X, phase=None):
        X = np.atleast_2d(X)
        law = self.laws[phase]
        R = law.regions.to_list()[0]
        inside = R.contains_points(X, 0.0)
        u = np.full((X.shape[0], 1), np.nan)
        u[inside] = X[inside] @ law.F[0].T + law.G[0]
        return _Eval(u, np.where(inside, 0, -1))


def _one_region_law(phase, R, g):
    from pwactl.geometry.polytope import PolytopeStack
    from pwactl.law.table import PiecewiseAffineLaw

    one = np.zeros(1, dtype=np.int64)
    return PiecewiseAffineLaw(phase, PolytopeStack.from_list([R], dim=4), np.zeros((1, 1, 4)),
                              np.full((1, 1), g), one + 1, one, one * 0, one * 0)


def test_an_active_law_is_held_just_outside_K_N_and_only_there():
    from pwactl.scaling import Scaling
    from pwactl.sim.supervisor import HOLD_DISTANCE

    pb, sc, lq, sat = _setup()
    a = P["alpha"]
    laws = {"approach": _one_region_law("approach", _box_theta(-0.04, 0.0), 5.0),
            "contact": _one_region_law("contact", _box_theta(a - 0.001, 0.14), 7.0)}
    sup = PhaseSupervisor(pb, sc, LawController(laws), lq, sat)
    s_theta = Scaling.from_problem(pb).sx[2]
    just_out = 0.5 * HOLD_DISTANCE * s_theta      # theta_d beyond the region's edge, scaled
    far_out = 2.0 * HOLD_DISTANCE * s_theta
    x = np.array([360.0, 30.0, -0.02, 0.0])
    assert sup(0.0, x)[0] == 5.0 and sup.label == "law:approach"
    assert sup(0.01, x + [0, 0, 0.02 + just_out, 0])[0] == 5.0      # held
    assert sup.label == "law:approach" and sup.held == 1
    sup(0.02, x + [0, 0, 0.02 + far_out, 0])                         # too far: back-up
    assert sup.label == "backup:approach" and sup.held == 1
    # a state just outside K_N before the law was ever active is not taken over
    sup2 = PhaseSupervisor(pb, sc, LawController(laws), lq, sat)
    sup2(0.0, x + [0, 0, 0.02 + just_out, 0])
    assert sup2.label == "backup:approach" and sup2.held == 0
    off = PhaseSupervisor(pb, sc, LawController(laws), lq, sat, hold_distance=0.0)
    off(0.0, x)
    off(0.01, x + [0, 0, 0.02 + just_out, 0])
    assert off.label == "backup:approach"
