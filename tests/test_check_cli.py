"""`pwactl check`: the summary on good specs, one-line errors with exit 2 on broken ones."""

import json
import re
from pathlib import Path

import pytest

import pwactl
from pwactl.cli import main
from pwactl.errors import SpecError

HERE = Path(__file__).resolve().parent
SPECS = HERE.parent / "specs"
BROKEN = HERE / "broken_specs"

# file -> (key path in the message, text the reported line must contain, message fragment)
CASES = {
    "unknown_state_in_domain": ("modes.right.domain[0]", '"theta >= 0"', "unknown name 'theta'"),
    "input_in_domain": ("modes.right.domain[0]", "x1 + u >= 0", "is an input"),
    "wrong_matrix_shape": ("modes.right.A[0]", "A = [[0.5, 0, 1]", "expected 2 columns"),
    "wrong_row_count": ("modes.right.B", "B = [[0], [1], [2]]", "2x1"),
    "non_numeric_entry": ("modes.right.A[1][0]", "true", "expected a number"),
    "eval_injection": ("parameters.g", "__import__", "not allowed"),
    "attribute_access": ("modes.right.A[1][1]", "g.__class__", "attribute access"),
    "huge_power": ("parameters.g", "9**9**9", "exponent"),
    "unknown_function": ("parameters.g", "abs(-0.5)", "call of 'abs'"),
    "nonlinear_constraint": ("constraints.mixed[1]", "x1*x2", "non-linear"),
    "unknown_parameter": ("modes.left.A[1][1]", '"gain"', "unknown name 'gain'"),
    "empty_target": ("phases.steer.target", "target =", "target is empty"),
    "lower_dimensional_target": ("phases.steer.target", "target =", "lower-dimensional"),
    "target_outside_constraints": ("phases.steer.target", "target =", "outside"),
    "overlapping_domains": ("modes.right.domain", "x1 >= -1", "overlaps"),
    "hole_between_domains": ("modes", "[modes.", "hole"),
    "unbounded_constraints": ("constraints", "[constraints]", "unbounded"),
    "empty_constraints": ("constraints", "[constraints]", "empty"),
    "unknown_handover_phase": ("phases.steer.hands_over_to", "nowhere", "unknown phase"),
    "unknown_mode_in_phase": ("phases.steer.modes[1]", "middle", "unknown mode 'middle'"),
    "equality_constraint": ("modes.right.domain[0]", "x1 == 0", "equalities"),
    "unknown_key": ("phases.steer.stop.max_step", "max_step", "allowed keys are"),
    "toml_syntax_error": ("", "domain", "TOML syntax error"),
    "bad_sliver_ratio": ("phases.steer.synthesis.sliver_ratio", "1.5", "expected a fraction"),
}


def test_every_broken_spec_has_a_case():
    assert {p.stem for p in BROKEN.glob("*.toml")} == set(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_broken_spec_exit_2_one_line(runner, name):
    key, line_text, fragment = CASES[name]
    path = BROKEN / f"{name}.toml"
    res = runner.invoke(main, ["check", str(path)])
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in res.output + res.stderr
    assert res.stdout == ""
    assert str(path) in err
    assert fragment in err
    m = re.search(re.escape(str(path)) + r":(\d+): " + (re.escape(key) + ":" if key else ""), err)
    assert m, err
    line = int(m.group(1))
    assert line_text in path.read_text().splitlines()[line - 1]


@pytest.mark.parametrize("name", sorted(CASES))
def test_broken_spec_library_raises_spec_error(name):
    with pytest.raises(SpecError) as exc:
        pwactl.load_spec(BROKEN / f"{name}.toml")
    assert exc.value.key == CASES[name][0]
    assert isinstance(exc.value, ValueError)


def test_eval_injection_runs_nothing(runner, tmp_path):
    marker = tmp_path / "pwned"
    spec = (BROKEN / "eval_injection.toml").read_text().replace(
        "__import__('os').system('echo pwned')", f"__import__('os').system('touch {marker}')")
    p = tmp_path / "inject.toml"
    p.write_text(spec)
    res = runner.invoke(main, ["check", str(p)])
    assert res.exit_code == 2 and not marker.exists()


def test_missing_file(runner, tmp_path):
    res = runner.invoke(main, ["check", str(tmp_path / "nope.toml")])
    assert res.exit_code == 2
    assert "nope.toml" in res.stderr and len(res.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("spec", ["powertrain", "pwa_sincos", "double_integrator"])
def test_check_bundled_specs(runner, spec):
    res = runner.invoke(main, ["check", str(SPECS / f"{spec}.toml")])
    assert res.exit_code == 0, res.stderr
    out = res.stdout
    assert "eigenvalues" in out and "Chebyshev radius" in out and out.rstrip().endswith("ok")


def test_check_powertrain_summary(runner):
    res = runner.invoke(main, ["check", str(SPECS / "powertrain.toml")])
    out = res.stdout
    assert "phases (2): approach -> contact" in out
    assert "hands over to contact" in out
    assert "x0: omega_m=360, omega_l=30, theta_d=-0.0443" in out
    for mode in ("co-:", "bl:", "co+:"):
        assert mode in out


def test_check_json(runner):
    res = runner.invoke(main, ["check", "--json", str(SPECS / "powertrain.toml")])
    assert res.exit_code == 0
    d = json.loads(res.stdout)
    p = pwactl.load_spec(SPECS / "powertrain.toml")
    assert d["states"] == list(p.states) and d["spec_hash"] == p.spec_hash
    assert [m["name"] for m in d["modes"]] == ["co-", "bl", "co+"]
    import numpy as np
    assert np.allclose(d["modes"][0]["A"], p.modes[0].A)
    ev = np.sort_complex(np.array([complex(*e) for e in d["modes"][0]["eigenvalues"]]))
    assert np.allclose(np.sort_complex(np.linalg.eigvals(p.modes[0].A)), ev)
    assert d["phases"][0]["hands_over_to"] == "contact"
    assert d["phases"][1]["stop"]["until_covers"] == {"phase": "approach"}
    assert d["phases"][0]["target"]["chebyshev_radius"] == pytest.approx(0.0025, rel=1e-6)
    assert np.allclose(d["simulation"]["x0"], p.simulation.x0)


def test_help_and_version(runner):
    res = runner.invoke(main, ["check", "--help"])
    assert res.exit_code == 0 and "--json" in res.stdout
    res = runner.invoke(main, ["--version"])
    assert res.exit_code == 0 and pwactl.__version__ in res.stdout


def test_summary_names_the_uncertainty_and_the_delay(tmp_path):
    from click.testing import CliRunner

    toy = HERE / "specs" / "uncert_toy.toml"
    out = CliRunner().invoke(main, ["check", str(toy)])
    assert out.exit_code == 0, out.output
    assert out.output.count("robust: parameters mass in [0.8, 1.25], k in [1.4, 2.6] "
                            "(4 vertex models per mode at most)") >= 1
    assert "disturbance x2 [-0.01, 0.02]" in out.output and "input delay" not in out.output
    data = json.loads(CliRunner().invoke(main, ["check", "--json", str(toy)]).output)
    assert data["input_delay"] == 0
    assert data["phases"][0]["uncertainty"]["parameters"] == {"mass": [0.8, 1.25], "k": [1.4, 2.6]}
    delayed = tmp_path / "delayed.toml"
    delayed.write_text((SPECS / "double_integrator.toml").read_text().replace(
        "[system]\n", "[system]\ninput_delay = 1\n", 1))
    out = CliRunner().invoke(main, ["check", str(delayed)])
    assert out.exit_code == 0, out.output
    assert "input delay 1 sample(s): the last 1 states are the pending inputs" in out.output
