"""``pwactl inspect``: summary text, plots, bad input."""

import pytest
from click.testing import CliRunner

from pwactl.law.region_law import explicit_law
from pwactl.store import write_result

from test_store import double_integrator_result


@pytest.fixture(scope="module")
def di_path(tmp_path_factory):
    res = double_integrator_result(steps=3)
    path = tmp_path_factory.mktemp("inspect") / "di.h5"
    write_result(path, res, {"regulate": explicit_law(res.problem, res.phases[0])})
    return path


def run(args):
    from pwactl.cli import main

    return CliRunner().invoke(main, args)


def test_summary(di_path):
    out = run(["inspect", str(di_path)])
    assert out.exit_code == 0, out.output
    text = out.output
    assert "phase regulate: 3 steps, stop reason: max_steps" in text
    assert "pieces per layer: 0:1 1:1 2:1 3:1" in text
    assert "regions per layer: 1:" in text and "hand-over: none" in text
    assert text.count("mc:1000:seed=0") == 3


def test_plots(di_path, tmp_path):
    pytest.importorskip("matplotlib")
    out = run(["inspect", str(di_path), "--plot", str(tmp_path / "figs")])
    assert out.exit_code == 0, out.output
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == ["growth_regulate.png", "slice_regulate.png"]
    assert all((tmp_path / "figs" / n).read_bytes()[:4] == b"\x89PNG" for n in names)


@pytest.mark.parametrize("slice_,message", [("p=1", "fix 0 of the states"), ("q=1", "NAME=VALUE"),
                                            ("p=x", "not a number"),
                                            ("p=1,p=2", "p is fixed twice")])
def test_bad_slice(di_path, tmp_path, slice_, message):
    out = run(["inspect", str(di_path), "--plot", str(tmp_path), "--slice", slice_])
    assert out.exit_code == 2 and message in out.output


def test_not_a_result(tmp_path):
    bad = tmp_path / "x.h5"
    bad.write_bytes(b"garbage")
    out = run(["inspect", str(bad)])
    assert out.exit_code == 2 and "not an HDF5 file" in out.output


ONE_D = """
[system]
states = ["x"]
inputs = ["u"]
sample_time = 1
discretization = "discrete"
[modes.only]
A = [[1]]
B = [1]
[constraints]
states = { x = [-5, 5] }
inputs = { u = [-1, 1] }
[phases.reach]
target = ["-0.5 <= x <= 0.5"]
[phases.reach.cost]
Q = 1
R = 1
[phases.reach.stop]
max_steps = 5
"""


@pytest.mark.parametrize("spec", ["one-d", "tests/specs/unreachable_target.toml"])
def test_plot_of_a_1d_result_and_of_a_law_without_regions(tmp_path, spec):
    """Both crashed after writing the growth figure (IndexError, zero-size reduction)."""
    from pathlib import Path

    pytest.importorskip("matplotlib")
    if spec == "one-d":
        path = tmp_path / "oned.toml"
        path.write_text(ONE_D)
    else:
        path = Path(__file__).resolve().parent.parent / spec
    out = tmp_path / "r.h5"
    r = run(["synth", str(path), "-o", str(out), "--workers", "1"])
    assert r.exit_code == 0, r.output
    r = run(["inspect", str(out), "--plot", str(tmp_path / "figs")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "figs" / "slice_reach.png").read_bytes()[:4] == b"\x89PNG"


ROBUST_1D = ONE_D.replace("[modes.only]\nA = [[1]]", "[parameters]\na = 1.0\n[modes.only]\nA = [[\"a\"]]") \
    + """
[uncertainty]
parameters = { a = ["0.9*a", "1.1*a"] }
disturbance = { x = [-0.05, 0.02] }
"""


def test_summary_names_the_uncertainty_and_the_delay(tmp_path):
    """A robust phase shows its parameter box, disturbance and gap; a delayed spec its
    buffer states."""
    spec = tmp_path / "robust.toml"
    spec.write_text(ROBUST_1D)
    out = tmp_path / "r.h5"
    r = run(["synth", str(spec), "-o", str(out), "--workers", "1"])
    assert r.exit_code == 0, r.output
    text = run(["inspect", str(out)]).output
    assert "robust: parameters a in [0.9, 1.1] (2 vertex models per mode at most)" in text
    assert "disturbance x [-0.05, 0.02]" in text and "input delay" not in text

    spec.write_text(ONE_D.replace('discretization = "discrete"',
                                  'discretization = "discrete"\ninput_delay = 2'))
    r = run(["synth", str(spec), "-o", str(out), "--workers", "1"])
    assert r.exit_code == 0, r.output
    text = run(["inspect", str(out)]).output
    assert "input delay: 2 sample(s); the last 2 states are the pending inputs (u_delay1, u_delay2)" in text
    assert "robust:" not in text


def test_slice_without_plot_is_refused_before_any_output(di_path):
    out = run(["inspect", str(di_path), "--slice", "p=1"])
    assert out.exit_code == 2 and "--slice needs --plot DIR" in out.output
    assert "phase regulate" not in out.output


def test_ctrl_c_is_exit_130_not_the_1_of_a_failed_check(di_path, monkeypatch):
    """Ctrl-C during verify, simulate or export printed "Aborted!" and exited 1, which
    verify uses for a failed check (an independent test)."""
    import pwactl.cli.inspect as inspect_cli

    def interrupted(*_):
        raise KeyboardInterrupt

    monkeypatch.setattr(inspect_cli, "summary_lines", interrupted)
    out = run(["inspect", str(di_path)])
    assert out.exit_code == 130 and "interrupted (Ctrl-C)" in out.output
