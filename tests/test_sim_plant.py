"""The continuous plant: closed-form backlash dynamics, event times at the gap edges."""

import numpy as np
import pytest
from scipy.optimize import brentq

from pwactl.sim.plant import HybridPlant
from test_sim_models import P, powertrain_problem


def bl_closed_form(t, x0, u, p=P):
    """Backlash mode with constant u (b_m = 0): T_m first order, omega_m integrates T_m/J_m,
    omega_l decays with b_l/J_l, theta_d integrates the relative speed."""
    assert p["b_m"] == 0.0
    J_m, J_l, b_l, i, tau = p["J_m"], p["J_l"], p["b_l"], p["i"], p["tau_eng"]
    wm0, wl0, th0, T0 = x0
    e = np.exp(-t / tau)
    T = u + (T0 - u) * e
    intT = u * t + (T0 - u) * tau * (1 - e)                       # ∫ T_m
    iintT = u * t ** 2 / 2 + (T0 - u) * tau * (t - tau * (1 - e))   # ∫∫ T_m
    wm = wm0 + intT / J_m
    c = b_l / J_l
    wl = wl0 * np.exp(-c * t)
    th = th0 + (wm0 * t + iintT / J_m) / i - wl0 * (1 - np.exp(-c * t)) / c
    return np.stack([wm, wl, th, T], axis=-1)


def test_backlash_mode_matches_closed_form():
    pb = powertrain_problem()
    plant = HybridPlant(pb)
    x0 = np.array([12 * 30.0, 30.0, -0.02, 5.0])
    x, u = x0.copy(), 40.0
    for k in range(6):
        x, tr = plant.step(x, [u], k * pb.Ts, pb.Ts)
        assert not tr.switches and np.all(tr.mode == 1)
        ref = bl_closed_form(tr.t, x0, u)
        np.testing.assert_allclose(tr.x, ref, rtol=1e-8, atol=1e-9)
    assert abs(x[2]) < P["alpha"]  # stayed inside the gap: the test exercised bl only


@pytest.mark.parametrize("rel, edge, new_mode", [(1.0, P["alpha"], 2), (-1.5, -P["alpha"], 0)])
def test_event_time_at_gap_edge(rel, edge, new_mode):
    pb = powertrain_problem()
    plant = HybridPlant(pb)
    x0 = np.array([12 * (30.0 + rel), 30.0, 0.0, 0.0])
    t_hit = brentq(lambda t: bl_closed_form(t, x0, 0.0)[2] - edge, 1e-6, 1.0, xtol=1e-14)
    x, t, switch = x0, 0.0, None
    for k in range(100):
        x, tr = plant.step(x, [0.0], k * pb.Ts, pb.Ts)
        if tr.switches:
            switch = tr.switches[0]
            break
    assert switch is not None
    t_sw, old, new, rate = switch
    assert old == 1 and new == new_mode
    assert t_sw == pytest.approx(t_hit, abs=1e-9)
    # the crossing rate is the relative speed (signed outward through the facet)
    assert rate == pytest.approx(abs(bl_closed_form(t_hit, x0, 0.0)[0] / 12 - bl_closed_form(
        t_hit, x0, 0.0)[1]), rel=1e-6)
    # after the switch the trajectory is in the contact mode and beyond the edge
    assert np.all(tr.mode[tr.t > t_sw] == new_mode)
    assert np.sign(x[2] - edge) == np.sign(rel)


def test_mode_on_shared_facet_follows_the_flow():
    pb = powertrain_problem()
    plant = HybridPlant(pb)
    a = P["alpha"]
    closing = np.array([12 * 31.0, 30.0, a, 0.0])   # moving into co+
    opening = np.array([12 * 29.0, 30.0, a, 0.0])   # moving back into bl
    assert plant.mode_at(closing, [0.0]) == 2
    assert plant.mode_at(opening, [0.0]) == 1


def test_a_sample_without_a_switch_ends_at_the_mode_exact_flow():
    """The end state is the matrix exponential's, i.e. the spec's own ZOH model to
    round-off: the integrator's 1e-11 moved states the law puts 1e-12 inside their
    successor's edge out of it, and steps were lost (an independent test)."""
    pb = powertrain_problem()
    plant = HybridPlant(pb)
    x = np.array([12 * 30.0, 30.0, -0.02, 5.0])
    md = pb.modes[1]
    for k in range(6):
        want = md.A @ x + md.B @ np.array([40.0]) + md.f
        x, tr = plant.step(x, [40.0], k * pb.Ts, pb.Ts)
        assert not tr.switches
        np.testing.assert_allclose(x, want, rtol=1e-14, atol=1e-12)
        assert np.array_equal(tr.x[-1], x)


def _double_integrator_plant():
    from pwactl.spec import load_spec

    text = """
[system]
states = ["p", "v"]
inputs = ["u"]
sample_time = 0.5
discretization = "zoh"
[modes.left]
A = [[0, 1], [0, 0]]
B = [0, 1]
domain = ["p <= 0"]
[modes.right]
A = [[0, 1], [0, -0.5]]
B = [0, 1]
domain = ["p >= 0"]
[constraints]
states = { p = [-5, 5], v = [-5, 5] }
inputs = { u = [-1, 1] }
[phases.go]
target = ["-0.5 <= p <= 0.5", "-0.5 <= v <= 0.5"]
[phases.go.cost]
Q = [1, 1]
R = 1
[phases.go.stop]
max_steps = 1
"""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "di.toml"
        path.write_text(text)
        return HybridPlant(load_spec(path))


@pytest.mark.parametrize("v0", np.linspace(0.3, 2.0, 12))
def test_a_facet_met_at_the_sample_instant_is_one_switch(v0):
    """The flow meets p = 0 at t = Ts within round-off: no event fires inside the sample,
    and the next sample starts in the other mode.  That switch went unreported."""
    plant = _double_integrator_plant()
    Ts, u = 0.5, 0.2
    x = np.array([-(v0 * Ts + u * Ts ** 2 / 2), v0])  # left mode's flow reaches p = 0 at Ts
    x, first = plant.step(x, [u], 0.0, Ts)
    assert abs(x[0]) < 1e-12
    mode = int(first.mode[-1])
    x, second = plant.step(x, [u], Ts, Ts, mode_hint=mode)
    switches = first.switches + second.switches
    assert len(switches) == 1 and switches[0][1:3] == (0, 1), switches
    assert switches[0][0] == pytest.approx(Ts, abs=1e-9) and switches[0][3] > 0
