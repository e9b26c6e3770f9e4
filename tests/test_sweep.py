"""``pwactl simulate --sweep`` / ``--sweep-grid`` end to end on a cheap tip-in spec.

The spec is a two-inertia system with a gap (modes ``bl`` and ``co+``, one phase into
contact) with a back-up LQ, so all three strategies run.  The references are computed
here, not read from pwactl: the case list from the ``[simulation.sweep]`` table written
below, the target membership of a trace written out from the target's inequalities, and
the jerk at contact from the load equation ``J_l w_l' = k (th - alpha) - b_l w_l`` (its
derivative at ``th = alpha``: ``(k/J_l) (w_m - w_l) + b_l^2 w_l / J_l^2``).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import pwactl
from pwactl.cli import main
from problems import zoh_double_integrator_spec

PNG = b"\x89PNG\r\n\x1a\n"
J_M, J_L, B_L, K, ALPHA, TS, W0 = 1.0, 4.0, 0.5, 40.0, 0.05, 0.05, 2.0
W_MAX = 6.0  # the speed bound of [constraints]

TIP_IN = f"""
name = "mini_tip_in"
[parameters]
J_m = {J_M}
J_l = {J_L}
b_l = {B_L}
k = {K}
alpha = {ALPHA}
Ts = {TS}
w0 = {W0}
a_req = 0.5

[system]
states = ["w_m", "w_l", "th"]
inputs = ["u"]
sample_time = "Ts"
discretization = "zoh"

[modes.bl]
A = [[0, 0, 0], [0, "-b_l/J_l", 0], [1, -1, 0]]
B = ["1/J_m", 0, 0]
domain = ["th <= alpha"]

[modes."co+"]
A = [[0, 0, "-k/J_m"], [0, "-b_l/J_l", "k/J_l"], [1, -1, 0]]
B = ["1/J_m", 0, 0]
f = ["k*alpha/J_m", "-k*alpha/J_l", 0]
domain = ["th >= alpha"]

[constraints]
states = {{ w_m = [0, {W_MAX}], w_l = [0, {W_MAX}], th = [-0.1, 0.2] }}
inputs = {{ u = [-3, 3] }}

[phases.contact]
target = ["alpha + 0.005 <= th <= alpha + 0.05", "-0.2 <= w_m - w_l <= 0.2"]

[phases.contact.cost]
Q = {{ th = 100, "w_m - w_l" = 10, w_l = 0 }}
R = 0.1
x_ref = ["w0", "w0", "alpha + 0.02"]
u_ref = [0]

[phases.contact.stop]
max_steps = 5
until_converged = true

[simulation]
duration = 1.5
[simulation.initial_state]
kind = "given"
x0 = ["w0", "w0", "-alpha"]
u0 = [0]
[simulation.setpoints]
a_request = "a_req"
[simulation.lq]
mode = "co+"
Q = {{ "w_m - w_l" = 1.0 }}
R = 0.01
Qi = 10.0
[simulation.options]
existing_strategy_torque = 0.5
existing_strategy_hold_time = 0.2
metrics = "tip_in"
[simulation.options.tip_in]
motor_speed = "w_m"
load_speed = "w_l"
displacement = "th"
gap = "alpha"
gear_ratio = 1
contact_mode = "co+"
load_inertia = "J_l"
load_damping = "b_l"
"""

SWEEP = """
[simulation.sweep]
parameters = ["k", "J_l"]
relative = 0.2
input_delay = 1
factors = { w0 = [0.5, 1.5] }
grid = { points = 3 }
"""
CASES = ["nominal", "k -20%", "k +20%", "J_l -20%", "J_l +20%", "input delay 1 sample",
         "w0 = 1", "w0 = 3"]
CASE_PARAMS = {"k -20%": {"k": 0.8 * K}, "k +20%": {"k": 1.2 * K}, "J_l -20%": {"J_l": 0.8 * J_L},
               "J_l +20%": {"J_l": 1.2 * J_L}}
STRATEGIES = ["supervisor", "lq", "existing"]

# A ZOH double integrator with [simulation] and neither an LQ nor a [simulation.sweep].
PLAIN = zoh_double_integrator_spec("plain", 4, """[simulation]
duration = 4.0
[simulation.initial_state]
kind = "given"
x0 = [1.5, 0]
""")


def _synth(runner, d, name, text):
    spec = d / f"{name}.toml"
    spec.write_text(text)
    out = d / f"{name}.h5"
    res = runner.invoke(main, ["synth", str(spec), "-o", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def tip_in(tmp_path_factory):
    from click.testing import CliRunner
    return _synth(CliRunner(), tmp_path_factory.mktemp("sweep"), "tip_in", TIP_IN + SWEEP)


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    from click.testing import CliRunner
    return _synth(CliRunner(), tmp_path_factory.mktemp("plain"), "plain", PLAIN)


@pytest.fixture(scope="module")
def sweep_rows(tip_in):
    from click.testing import CliRunner
    return _json(CliRunner(), tip_in, "--sweep")["cases"]


def _json(runner, *args):
    res = runner.invoke(main, ["simulate", *map(str, args), "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.output)


def _in_target(x):
    w_m, w_l, th = x
    return ALPHA + 0.005 <= th <= ALPHA + 0.05 and -0.2 <= w_m - w_l <= 0.2 \
        and 0 <= w_m <= W_MAX and 0 <= w_l <= W_MAX and -0.1 <= th <= 0.2


def test_sweep_runs_the_three_strategies_on_every_case(runner, tip_in, sweep_rows, tmp_path):
    png, table = tmp_path / "sweep.png", tmp_path / "sweep.csv"
    out = _json(runner, tip_in, "--sweep", "--plot", png, "--csv", table, "--workers", 2)
    rows = out["cases"]
    assert rows == sweep_rows  # two workers: the same rows as one
    assert [(r["case"], r["strategy"]) for r in rows] == \
        [(c, s) for c in CASES for s in STRATEGIES]
    for r in rows:
        assert r["error"] is None
        assert r["success"] == (r["target_time"] is not None)
        assert r["plant_target_time"] == r["target_time"]  # this target has no k, J_l, w0
        assert r["input_delay"] == (1 if r["case"] == "input delay 1 sample" else 0)
    for s in STRATEGIES:
        mine = [r for r in rows if r["strategy"] == s]
        assert out["summary"][s] == {"reached": sum(r["success"] for r in mine),
                                     "cases": len(CASES)}
    # the explicit law reaches the target on the nominal plant, and faster than LQ alone
    nominal = {r["strategy"]: r for r in rows if r["case"] == "nominal"}
    assert nominal["supervisor"]["success"]
    assert nominal["lq"]["target_time"] is None or \
        nominal["supervisor"]["target_time"] < nominal["lq"]["target_time"]
    with open(table, newline="") as fh:
        got = list(csv.DictReader(fh))
    assert [(g["case"], g["strategy"], g["success"]) for g in got] == \
        [(r["case"], r["strategy"], str(r["success"])) for r in rows]
    assert png.read_bytes()[:8] == PNG

    text = runner.invoke(main, ["simulate", str(tip_in), "--sweep"])
    assert text.exit_code == 0, text.output
    n = {s: out["summary"][s]["reached"] for s in STRATEGIES}
    lines = text.output.strip().splitlines()
    assert lines[0].split()[-2:] == ["plant", "tgt"]  # the case's own target, last column
    first = lines[1].split()  # nominal, explicit law: its plant is the spec's
    assert first[-1] == f"{nominal['supervisor']['plant_target_time']:.4g}"
    assert text.output.strip().splitlines()[-1] == (
        f"explicit law: {n['supervisor']}/8 cases reach the target; LQ: {n['lq']}/8; "
        f"existing: {n['existing']}/8")


def test_each_case_runs_on_its_own_plant(sweep_rows):
    """The jerk at contact follows the load equation with the case's k and J_l."""
    rows = sweep_rows
    jerks = {}
    for r in rows:
        if r["contact_time"] is None:
            continue
        p = {"k": K, "J_l": J_L, **CASE_PARAMS.get(r["case"], {})}
        spring = p["k"] / p["J_l"] * r["relative_speed_at_contact"]
        damping = B_L ** 2 * W_MAX / p["J_l"] ** 2  # bound of b_l^2 w_l / J_l^2, 0 <= w_l <= 6
        assert -1e-6 <= r["jerk_at_contact"] - spring <= damping + 1e-6, r
        jerks[(r["case"], r["strategy"])] = r["jerk_at_contact"]
    assert jerks[("k -20%", "lq")] < jerks[("nominal", "lq")] < jerks[("k +20%", "lq")]


def test_reached_means_a_sample_in_the_last_target(runner, tip_in, sweep_rows, tmp_path):
    """The sweep's nominal rows against their own traces, checked by the inequalities."""
    rows = sweep_rows
    for strategy in ("lq", "supervisor"):
        row = next(r for r in rows if r["case"] == "nominal" and r["strategy"] == strategy)
        trace = tmp_path / f"{strategy}.csv"
        res = runner.invoke(main, ["simulate", str(tip_in), "--strategy", strategy,
                                   "--no-open-loop", "--csv", str(trace)])
        assert res.exit_code == 0, res.output
        with open(trace, newline="") as fh:
            pts = [(float(r["t"]), [float(r[k]) for k in ("w_m", "w_l", "th")])
                   for r in csv.DictReader(fh)]
        at_samples = [(t, x) for t, x in pts if abs(t / TS - round(t / TS)) < 1e-6]
        first = next((t for t, x in at_samples if _in_target(x)), None)
        if first is None:
            assert not row["success"]
        else:
            assert row["success"] and row["target_time"] == pytest.approx(first, abs=1e-9)


def test_grid_has_the_requested_size_and_plot(runner, tip_in, sweep_rows, tmp_path):
    png = tmp_path / "grid.png"
    out = _json(runner, tip_in, "--sweep-grid", "--sweep-grid-points", 3, "--plot", png)
    assert out["parameters"] == ["k", "J_l"] and out["strategies"] == STRATEGIES
    assert out["factors"] == pytest.approx([0.7, 1.0, 1.3])
    assert out["values"]["k"] == pytest.approx([0.7 * K, K, 1.3 * K])
    assert out["values"]["J_l"] == pytest.approx([0.7 * J_L, J_L, 1.3 * J_L])
    pts = out["points"]
    assert len(pts) == 9 * 3
    assert [(tuple(r["index"]), r["strategy"]) for r in pts] == \
        [((i, j), s) for i in range(3) for j in range(3) for s in STRATEGIES]
    for r in pts:
        i, j = r["index"]
        assert r["overrides"] == pytest.approx({"k": out["values"]["k"][i],
                                                "J_l": out["values"]["J_l"][j]})
    # the grid's centre is the nominal plant: the same rows as the sweep's nominal case
    nominal = [r for r in sweep_rows if r["case"] == "nominal"]
    centre = [r for r in pts if r["index"] == [1, 1]]
    for a, b in zip(nominal, centre):
        assert (a["success"], a["target_time"], a["contact_time"]) == \
            (b["success"], b["target_time"], b["contact_time"])
    for s in STRATEGIES:
        assert out["summary"][s]["reached"] == sum(r["success"] for r in pts
                                                   if r["strategy"] == s)
    assert png.read_bytes()[:8] == PNG
    text = runner.invoke(main, ["simulate", str(tip_in), "--sweep-grid",
                                "--sweep-grid-points", "2"])
    assert text.exit_code == 0, text.output
    assert text.output.count("grid points reach the target") == 3


def test_grid_from_the_library_on_two_workers_is_the_serial_one(tip_in):
    ctrl = pwactl.load(tip_in)
    serial = pwactl.sim.run_sweep_grid(ctrl.problem, ctrl, points=2, strategies=("supervisor",))
    par = pwactl.sim.run_sweep_grid(ctrl.problem, ctrl, points=2, strategies=("supervisor",),
                                    workers=2)
    assert serial.success["supervisor"].shape == (2, 2)
    assert serial.rows == par.rows
    assert np.array_equal(serial.success["supervisor"], par.success["supervisor"])


def test_spec_without_a_sweep_table(runner, plain):
    out = _json(runner, plain, "--sweep")
    assert [(r["case"], r["strategy"]) for r in out["cases"]] == \
        [("nominal", "supervisor"), ("input delay 1 sample", "supervisor")]
    text = runner.invoke(main, ["simulate", str(plain), "--sweep"])
    assert text.exit_code == 0 and "no [simulation.sweep] table" in text.output
    res = runner.invoke(main, ["simulate", str(plain), "--sweep-grid"])
    assert res.exit_code == 2
    assert "needs two parameters" in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1


@pytest.mark.parametrize("args, message", [
    (["--sweep-grid", "--sweep-grid-points", "1"], "--sweep-grid-points"),
    (["--sweep", "--workers", "0"], "--workers"),
    (["--sweep", "--sweep-grid"], "not both"),
    (["--sweep", "--sweep-grid-points", "3"], "needs --sweep-grid"),
    (["--sweep", "--t-end", "-1"], "'--t-end': expected a positive duration"),
    (["--sweep", "--x0", "1,2"], "x0: expected 3 finite values"),
])
def test_bad_sweep_options_exit_2(runner, tip_in, args, message):
    res = runner.invoke(main, ["simulate", str(tip_in), *args])
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output


@pytest.mark.parametrize("table, key, message", [
    ('parameters = ["kk"]', "simulation.sweep.parameters[0]", "unknown parameter 'kk'"),
    ("relative = 1.5", "simulation.sweep.relative", "expected a relative perturbation"),
    ("input_delay = -1", "simulation.sweep.input_delay", "expected an integer >= 0"),
    ("factors = { nope = [1] }", "simulation.sweep.factors.nope", "unknown parameter"),
    ("factors = { k = 2 }", "simulation.sweep.factors.k", "expected a non-empty list"),
    ('grid = { parameters = ["k"] }', "simulation.sweep.grid.parameters",
     "expected two parameter names"),
    ('grid = { parameters = ["k", "J_l"], points = 1 }', "simulation.sweep.grid.points",
     "expected an integer >= 2"),
    ("grid = { points = 3 }", "simulation.sweep.grid", "missing required key 'parameters'"),
    ("colour = 1", "simulation.sweep.colour", "unknown key"),
])
def test_bad_sweep_tables_name_the_key(runner, tmp_path, table, key, message):
    spec = tmp_path / "bad.toml"
    spec.write_text(TIP_IN + "\n[simulation.sweep]\n" + table + "\n")
    res = runner.invoke(main, ["check", str(spec)])
    assert res.exit_code == 2, res.output
    line = res.output.strip()
    assert len(line.splitlines()) == 1 and "Traceback" not in line
    assert f"{key}: " in line and message in line and str(spec) in line


def test_sweep_key_in_options_is_refused(runner, tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text(TIP_IN.replace("metrics = \"tip_in\"\n", "metrics = \"tip_in\"\nsweep = 1\n"))
    res = runner.invoke(main, ["check", str(spec)])
    assert res.exit_code == 2 and "simulation.options.sweep" in res.output


def test_a_sweep_of_a_spec_with_an_inline_parameters_table(tmp_path):
    """The perturbed plant is compiled from the parsed spec: an inline `parameters = {...}`
    (which the old line-by-line rewrite of the text could not edit) sweeps like a table."""
    from pathlib import Path

    from click.testing import CliRunner

    text = (Path(__file__).resolve().parent.parent / "specs" / "double_integrator.toml").read_text()
    text = text.replace("[system]", "parameters = { g = 1.0, h = 0.5 }\n\n[system]", 1)
    text = text.replace("B = [[0.5], [1]]", 'B = [["h"], ["g"]]')
    text += "\n[simulation.sweep]\nparameters = [\"g\"]\nrelative = 0.1\ninput_delay = 0\n"
    spec, out = tmp_path / "inline.toml", tmp_path / "inline.h5"
    spec.write_text(text)
    r = CliRunner().invoke(main, ["synth", str(spec), "-o", str(out), "--workers", "1",
                                  "--max-steps", "4"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["simulate", str(out), "--sweep", "--json"])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.output)["cases"]
    assert [row["case"] for row in rows] == ["nominal", "g -10%", "g +10%"]
    assert all(row["error"] is None for row in rows)
    assert rows[1]["overrides"] == {"g": pytest.approx(0.9)}


@pytest.mark.parametrize("variant", ["u0", "delay-aware"])
def test_a_sweep_case_on_the_nominal_plant_is_a_plain_simulate(tmp_path, variant):
    """The sweep passed the spec's x0 as a new one and dropped what it starts with: its
    u0 (a delayed plant's inputs before t = 0, the LQ's first input) and, for a
    delay-aware spec, the buffer the spec compiles (the centre of U here).  Its nominal
    and delay rows then differed from `pwactl simulate` (an independent test)."""
    from click.testing import CliRunner

    import pwactl
    from pwactl.sim.run import simulate_problem
    from pwactl.sim.sweep import run_cases

    if variant == "u0":
        text = TIP_IN.replace("u0 = [0]", "u0 = [0.3]")
    else:
        text = TIP_IN.replace('discretization = "zoh"', 'discretization = "zoh"\ninput_delay = 1') \
            .replace("u0 = [0]\n", "").replace("inputs = { u = [-3, 3] }", "inputs = { u = [-2, 3] }")
    h5 = _synth(CliRunner(), tmp_path, variant, text)
    ctrl = pwactl.load(h5)
    problem, last = ctrl.problem, ctrl.problem.phases[-1].name
    cases = [("nominal", {}, None), ("late", {}, problem.input_delay + 1)]
    rows = run_cases(problem, ctrl, cases, strategies=STRATEGIES)
    assert len(rows) == 2 * len(STRATEGIES)
    for row in rows:
        plain = simulate_problem(problem, ctrl, strategy=row["strategy"], open_loop=False,
                                 input_delay=None if row["case"] == "nominal" else row["input_delay"])
        assert row["target_time_in_order"] == plain.metrics["target_times"][last], row
        assert all(row[k] == plain.metrics[k] for k in ("contact_time", "peak_shaft_torque",
                                                         "acceleration_overshoot")), row
