"""End-to-end `simulate_problem` with a test double of the controller: metrics, CSV, figure."""

import csv
import json

import numpy as np
import pytest

from pwactl.geometry.polytope import Polytope
from pwactl.sim.run import simulate_problem
from test_sim_models import P, powertrain_problem


class _Eval:
    def __init__(self, u, region):
        self.u, self.region = u, region


class GapLaw:
    """Test double: K_N = the gap's upper half for both phases, a P-law on theta_d."""

    def evaluate(self, X, phase=None):
        X = np.atleast_2d(X)
        e = np.array([0.0, 0.0, 1.0, 0.0])
        K = Polytope([e, -e], [0.14, 0.0 if phase == "approach" else -(P["alpha"] - 0.005)])
        inside = K.contains_points(X)
        u = np.where(inside, np.clip(-3000 * (X[:, 2] - P["alpha"] + 0.004), -200, 150), np.nan)
        return _Eval(u[:, None], np.where(inside, 0, -1))


@pytest.fixture(scope="module")
def result():
    return simulate_problem(powertrain_problem(), GapLaw(), t_end=0.5)


def test_metrics_at_contact_match_the_state(result):
    tr, m = result.trace, result.metrics
    sw = [s for s in tr.mode_switches if s[2] == 2]
    assert sw, "the run must reach positive contact"
    t_c = sw[0][0]
    assert m["contact_time"] == pytest.approx(t_c)
    k = int(np.flatnonzero(np.isclose(tr.t, t_c))[-1])
    x = tr.x[k]
    assert x[2] == pytest.approx(P["alpha"], abs=1e-9)
    rel = x[0] / P["i"] - x[1]
    assert m["relative_speed_at_contact"] == pytest.approx(rel, rel=1e-6)
    # jerk from the co+ equations by hand: a = r*w_l', a' = r*(-b_l/J_l*w_l' + k/J_l*theta_d')
    wl_dot = -P["b_l"] / P["J_l"] * x[1] + P["k"] / P["J_l"] * (x[2] - P["alpha"])
    jerk = P["r"] * (-P["b_l"] / P["J_l"] * wl_dot + P["k"] / P["J_l"] * rel)
    assert m["jerk_at_contact"] == pytest.approx(jerk, rel=1e-6)
    # shaft torque k*(theta_d - alpha) in co+, 0 in the gap
    ts = np.where(tr.mode == 2, P["k"] * (tr.x[:, 2] - P["alpha"]),
                  np.where(tr.mode == 0, P["k"] * (tr.x[:, 2] + P["alpha"]), 0.0))
    assert m["peak_shaft_torque"] == pytest.approx(np.max(np.abs(ts)), rel=1e-6)


def test_summary_is_json_and_has_open_loop(result):
    s = json.loads(json.dumps(result.summary()))
    assert s["open_loop"]["steps"]["approach"] >= 1
    assert all(s["open_loop"]["verified"].values())
    kinds = {e["kind"] for e in s["events"]}
    assert {"controller", "mode"} <= kinds
    # the closed loop cannot beat the open-loop minimum time of the phases it completed
    for ph, t in s["metrics"]["target_times"].items():
        if t is not None and ph in s["open_loop"]["target_times"]:
            assert t >= s["open_loop"]["target_times"][ph] - 1e-9


def test_csv_and_figure(result, tmp_path):
    from pwactl.plot import plot_tip_in
    path = tmp_path / "trace.csv"
    result.write_csv(path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:6] == ["t", "omega_m", "omega_l", "theta_d", "T_m", "u"]
    assert len(rows) - 1 == result.trace.t.size
    assert {r[-1] for r in rows[1:]} >= {"co-", "bl"}
    fig = tmp_path / "fig.png"
    plot_tip_in(result, fig)
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
