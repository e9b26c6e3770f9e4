"""``[simulation.options]``: figure, metrics and tip_in are checked with key paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from pwactl.cli import main
from pwactl.errors import SimulationError
from pwactl.sim.run import simulate_problem
from pwactl.spec import load_spec

SPECS = Path(__file__).resolve().parent.parent / "specs"

TIP_IN = """
figure = "tip_in"
metrics = "tip_in"
[simulation.options.tip_in]
motor_speed = "omega_m"
load_speed = "omega_l"
displacement = "theta_d"
engine_torque = "T_m"
gap = "alpha"
gear_ratio = "i"
contact_mode = "co+"
load_inertia = "J_l"
load_damping = "b_l"
"""


def powertrain_with(tmp_path, extra):
    """The bundled powertrain cut after its plain [simulation.options] keys, plus ``extra``."""
    text = (SPECS / "powertrain.toml").read_text()
    cut = text.index("\n", text.index("existing_strategy_hold_time")) + 1
    assert "\n[" not in text[text.index("[simulation.options]"):cut]  # no table in between
    path = tmp_path / "pt.toml"
    path.write_text(text[:cut] + extra)
    return path


def test_tip_in_options_compile(tmp_path):
    pb = load_spec(powertrain_with(tmp_path, TIP_IN))
    opts = pb.simulation.options
    assert opts["figure"] == "tip_in" and opts["metrics"] == "tip_in"
    ti = opts["tip_in"]
    assert ti["gap"] == pytest.approx(pb.parameters["alpha"])
    assert ti["gear_ratio"] == pytest.approx(pb.parameters["i"])
    assert ti["load_torque"] == 0.0 and ti["contact_mode"] == "co+"
    assert ti["motor_speed"] == "omega_m"


@pytest.mark.parametrize("extra, key, message", [
    ('figure = "fancy"\n', "simulation.options.figure", "expected one of 'states', 'tip_in'"),
    ('metrics = 3\n', "simulation.options.metrics", "expected a string"),
    ('figure = "tip_in"\n', "simulation.options.figure", "needs the table"),
    (TIP_IN.replace('"omega_m"', '"omega"'), "simulation.options.tip_in.motor_speed",
     "unknown state 'omega'"),
    (TIP_IN.replace('contact_mode = "co+"\n', ""), "simulation.options.tip_in",
     "missing required key 'contact_mode'"),
    (TIP_IN.replace('"co+"', '"co"'), "simulation.options.tip_in.contact_mode", "unknown mode"),
    (TIP_IN + "colour = 1\n", "simulation.options.tip_in.colour", "unknown key"),
    ('input_delay = -2\n', "simulation.options.input_delay", "integer >= 0"),
    ('input_delay = 1.5\n', "simulation.options.input_delay", "integer >= 0"),
    ('acceleration_state = 7\n', "simulation.options.acceleration_state", "<= 3"),
])
def test_bad_options_name_the_key(tmp_path, extra, key, message):
    res = CliRunner().invoke(main, ["check", str(powertrain_with(tmp_path, extra))])
    assert res.exit_code == 2
    assert key in res.output and message in res.output, res.output
    assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1


def test_lq_on_a_discrete_spec_is_refused_in_one_line(tmp_path):
    """check and synth took it; only simulate refused it, first asking for an
    acceleration_state (an independent test).  The spec is refused, with the key."""
    from pwactl.errors import SpecError

    text = (SPECS / "double_integrator.toml").read_text()
    path = tmp_path / "di.toml"
    path.write_text(text + '\n[simulation.lq]\nQ = [1, 1]\nR = 1\n')
    with pytest.raises(SpecError, match="discrete") as err:
        load_spec(path)
    assert err.value.key == "simulation.lq"
    r = CliRunner().invoke(main, ["check", str(path)])
    assert r.exit_code == 2 and "simulation.lq" in r.output and r.output.count("\n") == 1


def test_without_simulation_x0_and_t_end_are_required(tmp_path):
    text = (SPECS / "double_integrator.toml").read_text()
    text = text[:text.index("[simulation]")]
    path = tmp_path / "di.toml"
    path.write_text(text)
    pb = load_spec(path)
    assert pb.simulation is None
    with pytest.raises(SimulationError, match="no \\[simulation\\] section"):
        simulate_problem(pb, strategy="supervisor", controller=object(), x0=np.zeros(2))


@pytest.mark.parametrize("t_end, samples", [(2.5, 2), (3.5, 3), (3.0, 3), (0.4, None)])
def test_the_duration_takes_the_whole_samples_in_it(t_end, samples):
    """t_end was rounded half to even: 0.8 s at Ts 0.5 ran to 1.0 s, 2.5 s two samples and
    3.5 s four (an independent test).  Now never past t_end; under one sample is refused."""
    pb = load_spec(SPECS / "double_integrator.toml")
    ctrl = _ZeroLaw(pb)
    if samples is None:
        with pytest.raises(SimulationError, match="shorter than one sample"):
            simulate_problem(pb, ctrl, t_end=t_end, open_loop=False)
        return
    res = simulate_problem(pb, ctrl, t_end=t_end, open_loop=False)
    assert res.metrics["end"]["reason"] == "duration"
    assert len(res.trace.sample_u) == samples and res.trace.sample_t[-1] == samples * pb.Ts


class _ZeroLaw:
    """A controller that holds every state of the box with u = 0 (a law is not the point)."""

    def __init__(self, problem):
        self.n = problem.n

    def evaluate(self, X, phase=None):
        from pwactl.controller import EvalResult

        X = np.atleast_2d(X)
        N = X.shape[0]
        return EvalResult(np.zeros((N, 1)), np.zeros(N, dtype=np.int64),
                          np.ones(N, dtype=np.int64), np.zeros(N, dtype=np.int64))
