"""Open-loop minimum-time MILP against hand-computed minima; sweep recompilation; CLI errors."""

import numpy as np
import pytest
from click.testing import CliRunner

from pwactl.cli import main
from pwactl.geometry.polytope import Polytope
from pwactl.model import Cost, Mode, Phase, Problem, Simulation, StopRules
from pwactl.sim.openloop import minimum_time_open_loop


def _pwa_1d(target_hw=0.5):
    """x+ = x + u (x >= 0), x+ = 2 x + u (x <= 0); |u| <= 1, |x| <= 10."""
    modes = (Mode("right", np.eye(1), np.eye(1), np.zeros(1), Polytope([[-1.0]], [0.0])),
             Mode("left", 2 * np.eye(1), np.eye(1), np.zeros(1), Polytope([[1.0]], [0.0])))
    box = Polytope.from_box([-10.0, -1.0], [10.0, 1.0])
    ph = Phase("only", ("right", "left"), box, Polytope.from_box([-10.0], [10.0]),
               Polytope.from_box([-1.0], [1.0]), Polytope.from_box([-target_hw], [target_hw]),
               Cost(np.eye(1), np.eye(1), np.eye(1), np.zeros(1), np.zeros(1)), StopRules(), None)
    return Problem("pwa1d", ("x",), ("u",), {}, 1.0, modes, (ph,), {},
                   Simulation(np.zeros(1), 1.0), "", "", "<test>")


def _brute_force_min_steps(x0, target_hw, n_max=10):
    """Independent oracle: reachable interval of the 1-D system, step by step."""
    if abs(x0) <= target_hw:
        return 0
    lo = hi = x0
    for N in range(1, n_max + 1):
        # the PWA map is continuous and increasing: image of [lo, hi], plus [-1, 1], within |x| <= 10
        g = lambda v: v if v >= 0 else 2 * v  # noqa: E731
        lo, hi = max(g(lo) - 1, -10), min(g(hi) + 1, 10)
        if lo > hi:
            return None
        if lo <= target_hw and hi >= -target_hw:
            return N
    return None


@pytest.mark.parametrize("x0", [3.2, -0.9, -0.95, 7.0, 0.3])
def test_minimum_time_matches_brute_force(x0):
    pb = _pwa_1d()
    ol = minimum_time_open_loop(pb, [x0])
    N = _brute_force_min_steps(x0, 0.5)
    assert ol.phases[0].steps == N
    # replay the inputs on the PWA map by hand
    x = x0
    for u in ol.u[:, 0]:
        x = (x if x >= 0 else 2 * x) + u
        assert abs(u) <= 1 + 1e-9
    assert abs(x) <= 0.5 + 1e-6


def test_unreachable_phase_is_left_out():
    pb = _pwa_1d()
    assert _brute_force_min_steps(-3.2, 0.5) is None
    assert minimum_time_open_loop(pb, [-3.2], max_steps=6).phases == ()


def test_sweep_recompiles_the_spec_with_overrides():
    import pwactl
    from pwactl.sim.sweep import default_cases, perturbed_problem
    pb = pwactl.load_spec("specs/powertrain.toml")
    k = pb.parameters["k"]
    pp = perturbed_problem(pb, {"k": 1.2 * k})
    J_l = pb.parameters["J_l"]
    assert pp.mode("co+").Ac[1, 2] == pytest.approx(1.2 * k / J_l, rel=1e-12)
    assert pb.mode("co+").Ac[1, 2] == pytest.approx(k / J_l, rel=1e-12)
    labels = [c[0] for c in default_cases(pb)]
    assert "nominal" in labels and "input delay 1 sample" in labels and len(labels) >= 8


def test_cli_simulate_missing_file_exits_2(tmp_path):
    res = CliRunner().invoke(main, ["simulate", str(tmp_path / "none.h5")])
    assert res.exit_code == 2
    assert "none.h5" in res.output
