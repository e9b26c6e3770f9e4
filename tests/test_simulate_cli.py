"""``pwactl simulate`` on every bundled spec and on a ``zoh`` spec without ``[simulation]``.

Each spec is synthesized through the CLI (few steps where that keeps the test short) and
simulated through the CLI.  The references are computed here: the discrete map stepped by
hand with the law's inputs from ``ctrl.evaluate`` (clipped to the spec's bounds by hand),
the ZOH of the continuous double integrator written out, the powertrain's load equation
written out, and the MILP minimum time (``minimum_time_open_loop``) for states outside K_N.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import pwactl
from pwactl.cli import main
from pwactl.sim.openloop import minimum_time_open_loop
from problems import zoh_double_integrator_spec

SPECS = Path(__file__).resolve().parent.parent / "specs"
PNG = b"\x89PNG\r\n\x1a\n"

# The continuous double integrator, ZOH-discretized, with no [simulation] section.
ZOH_SPEC = zoh_double_integrator_spec("zoh_double_integrator", 6)


def run(*args):
    res = CliRunner().invoke(main, [str(a) for a in args])
    return res


def synth(spec, out, *extra):
    res = run("synth", spec, "-o", out, "--workers", "1", *extra)
    assert res.exit_code == 0, res.output
    return out


def simulate_json(path, *extra):
    res = run("simulate", path, "--json", "--no-open-loop", *extra)
    assert res.exit_code == 0, res.output
    return json.loads(res.output)


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def hand_rollout(ctrl, phase, x0, step, in_target, u_lo, u_hi, max_steps):
    """States and inputs of the law stepped by hand until the target or leaving K_N."""
    xs, us = [np.asarray(x0, float)], []
    for _ in range(max_steps):
        x = xs[-1]
        if in_target(x):
            return xs, us, "targets reached"
        ev = ctrl.evaluate(x, phase=phase)
        if ev.region < 0:
            return xs, us, "outside K_N"
        u = np.clip(np.asarray(ev.u, float).reshape(-1), u_lo, u_hi)
        us.append(u)
        xs.append(step(x, u))
    return xs, us, "duration"


# -- pwa_sincos (discrete, two modes, no back-up) ---------------------------------------------
RHO, ANGLE = 0.8, math.pi / 3


def sincos_step(x, u):
    a = ANGLE if x[0] >= 0 else -ANGLE  # x1 = 0 exactly does not occur on these runs
    R = RHO * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return R @ x + np.array([0.0, 1.0]) * u[0]


def box_target(half):
    return lambda x: bool(np.all(np.abs(x) <= half + 1e-9))


@pytest.fixture(scope="module")
def sincos(tmp_path_factory):
    return synth(SPECS / "pwa_sincos.toml", tmp_path_factory.mktemp("sincos") / "s.h5",
                 "--max-steps", "4")


def test_sincos_outside_k_n_ends_at_once_with_an_end_event(sincos):
    """The spec's x0 = (-8, 8) needs 5 steps (MILP), more than the 4 synthesized."""
    ctrl = pwactl.load(sincos)
    x0 = np.asarray(ctrl.problem.simulation.x0, float)
    assert not minimum_time_open_loop(ctrl.problem, x0, ["steer"], max_steps=4).phases
    assert minimum_time_open_loop(ctrl.problem, x0, ["steer"], max_steps=5).phases[0].steps == 5
    out = simulate_json(sincos)
    assert out["plant"] == "discrete"
    assert out["events"] == [{"kind": "end", "t": 0.0, "reason": "outside K_N", "phase": "steer",
                              "x": [-8.0, 8.0]}]
    assert out["metrics"]["samples"] == 0 and out["metrics"]["target_times"] == {"steer": None}
    res = run("simulate", sincos, "--no-open-loop")
    assert res.exit_code == 0 and "end: outside K_N of steer" in res.output


def test_sincos_trace_equals_the_map_stepped_by_hand(sincos, tmp_path):
    ctrl = pwactl.load(sincos)
    # a state of the highest layer, found on a grid
    g = np.linspace(-6.0, 6.0, 49)
    X = np.array([[a, b] for a in g for b in g if a != 0.0])
    ev = ctrl.evaluate(X, phase="steer")
    x0 = X[np.flatnonzero(ev.layer == ev.layer.max())[0]]
    layer0 = int(ev.layer.max())
    assert layer0 >= 3
    xs, us, why = hand_rollout(ctrl, "steer", x0, sincos_step, box_target(1.0), -1.0, 1.0, 20)
    assert why == "targets reached" and len(us) <= layer0  # minimum time: at most the layer
    csv_path, png = tmp_path / "s.csv", tmp_path / "s.png"
    res = run("simulate", sincos, "--x0", ",".join(repr(float(v)) for v in x0), "--t-end", 20,
              "--csv", csv_path, "--plot", png, "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    head, rows = read_csv(csv_path)
    assert head == ["t", "x1", "x2", "u", "controller", "phase", "mode"]
    assert len(rows) == len(xs)
    got_x = np.array([[float(r[1]), float(r[2])] for r in rows])
    np.testing.assert_allclose(got_x, np.array(xs), rtol=0, atol=1e-9)
    np.testing.assert_allclose([float(r[3]) for r in rows[:-1]], np.array(us)[:, 0], atol=1e-9)
    assert rows[-1][3] == "" and rows[-1][5] == "done"
    assert {r[6] for r in rows[:-1]} <= {"left", "right"}
    assert [r[6] for r in rows[:-1]] == ["right" if x[0] >= 0 else "left" for x in xs[:-1]]
    t_done = float(len(us))  # Ts = 1 s
    assert out["metrics"]["target_times"] == {"steer": t_done}
    assert out["events"][-1] == {"kind": "end", "t": t_done, "reason": "targets reached"}
    assert out["metrics"]["max_input_violation"] <= 1e-9
    n_switches = sum((a[0] >= 0) != (b[0] >= 0) for a, b in zip(xs[:-2], xs[1:-1]))
    assert out["metrics"]["mode_switches"] == n_switches
    # the open-loop MILP minimum time is the lower limit, and the law reaches it
    assert out["open_loop"]["steps"]["steer"] == len(us)
    assert png.read_bytes()[:8] == PNG


# -- double_integrator (discrete, one mode, the spec's scenario) ----------------------------
def test_double_integrator_spec_scenario(tmp_path):
    path = synth(SPECS / "double_integrator.toml", tmp_path / "di.h5")
    ctrl = pwactl.load(path)
    A, B = np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([0.5, 1.0])
    x0 = np.asarray(ctrl.problem.simulation.x0, float)
    xs, us, why = hand_rollout(ctrl, "regulate", x0, lambda x, u: A @ x + B * u[0],
                               box_target(1.0), -1.0, 1.0, 15)
    assert why == "targets reached"
    csv_path, png = tmp_path / "di.csv", tmp_path / "di.png"
    res = run("simulate", path, "--csv", csv_path, "--plot", png, "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["metrics"]["target_times"]["regulate"] == float(len(us))
    assert out["open_loop"]["steps"]["regulate"] == len(us)
    head, rows = read_csv(csv_path)
    assert head[:4] == ["t", "p", "v", "u"]
    np.testing.assert_allclose([[float(r[1]), float(r[2])] for r in rows], np.array(xs),
                               atol=1e-9)
    assert png.read_bytes()[:8] == PNG
    res = run("simulate", path, "--strategy", "lq")
    assert res.exit_code == 2 and "simulation.lq" in res.output and "Traceback" not in res.output


# -- a zoh spec without [simulation] ----------------------------------------------------------
@pytest.fixture(scope="module")
def zoh(tmp_path_factory):
    d = tmp_path_factory.mktemp("zoh")
    spec = d / "zoh.toml"
    spec.write_text(ZOH_SPEC)
    return synth(spec, d / "zoh.h5")


def test_zoh_spec_without_simulation_needs_x0_and_t_end(zoh):
    res = run("simulate", zoh)
    assert res.exit_code == 2
    assert "no [simulation] section" in res.output and "--x0" in res.output
    assert "Traceback" not in res.output


def test_zoh_continuous_plant_follows_the_zoh_map(zoh, tmp_path):
    ctrl = pwactl.load(zoh)
    T = 0.5
    A, B = np.array([[1.0, T], [0.0, 1.0]]), np.array([T * T / 2, T])  # ZOH by hand
    x0 = np.array([2.0, 0.0])
    assert ctrl.evaluate(x0, phase="park").region >= 0
    csv_path, png = tmp_path / "z.csv", tmp_path / "z.png"
    res = run("simulate", zoh, "--x0", "2,0", "--t-end", 10, "--csv", csv_path,
              "--plot", png, "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["plant"] == "continuous"
    # every sample: the integrated state equals the ZOH map of the law's input at the
    # previous sampled state (one step at a time: no drift across steps)
    head, rows = read_csv(csv_path)
    assert head[:4] == ["t", "p", "v", "u"] and head[-3:] == ["controller", "phase", "mode"]
    t = np.array([float(r[0]) for r in rows])
    X = np.array([[float(r[1]), float(r[2])] for r in rows])
    U = np.array([float(r[3]) for r in rows])
    samples = [int(np.flatnonzero(np.isclose(t, k * T, atol=1e-12))[-1])
               for k in range(int(round(t[-1] / T)) + 1)]
    # the law is re-evaluated at the run's exact sampled states: the CSV's 10 digits can move
    # a state the law put on a region boundary out of that region
    exact = pwactl.simulate(zoh, x0=[2.0, 0.0], t_end=10, open_loop=False).trace.sample_x
    np.testing.assert_allclose(X[samples], exact[:len(samples)], rtol=1e-9, atol=1e-9)
    xs = exact[:len(samples)]
    for k in range(len(samples) - 1):
        u = np.clip(ctrl.evaluate(xs[k], phase="park").u[0], -1, 1)
        assert U[samples[k + 1]] == pytest.approx(u, abs=1e-6)  # CSV: 10 digits
        np.testing.assert_allclose(xs[k + 1], A @ xs[k] + B * u, atol=1e-7)
    k_done = next(k for k, x in enumerate(xs) if box_target(0.5)(x))
    assert out["metrics"]["target_times"]["park"] == pytest.approx(k_done * T)
    assert out["events"][-1]["reason"] == "targets reached"
    assert len(samples) - 1 == k_done
    assert png.read_bytes()[:8] == PNG


def test_zoh_state_that_must_leave_x_is_outside_k_n(zoh):
    """p = 4, v = 2 with |u| <= 1: p passes 4 + 2 > 4 whatever the input, so no law holds it."""
    out = simulate_json(zoh, "--x0", "4,2", "--t-end", 5)
    end = out["events"][-1]
    assert end == {"kind": "end", "t": 0.0, "reason": "outside K_N", "phase": "park",
                   "x": [4.0, 2.0]}


# -- the powertrain (zoh, back-up LQ, tip-in figure and metrics) ----------------------------
@pytest.fixture(scope="module")
def powertrain(tmp_path_factory):
    d = tmp_path_factory.mktemp("pt")
    return synth(SPECS / "powertrain.toml", d / "pt.h5", "--max-steps", "3")


def test_powertrain_backup_lq_csv_and_tip_in_figure(powertrain, tmp_path):
    ctrl = pwactl.load(powertrain)
    pb = ctrl.problem
    x0 = np.asarray(pb.simulation.x0, float)
    assert not minimum_time_open_loop(pb, x0, ["approach"], max_steps=3).phases
    csv_path, png = tmp_path / "pt.csv", tmp_path / "pt.png"
    res = run("simulate", powertrain, "--csv", csv_path, "--plot", png, "--json",
              "--no-open-loop")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["plant"] == "continuous"
    first = next(e for e in out["events"] if e["kind"] == "controller")
    assert first["to"] == "backup:approach"  # x0 is not in the 3-step K_N: the LQ starts
    assert out["events"][-1] == {"kind": "end", "t": pytest.approx(0.6), "reason": "duration"}
    assert {"traverse_time", "contact_time", "peak_shaft_torque"} <= set(out["metrics"])
    assert set(out["baselines"]) == {"lq", "existing"}
    head, rows = read_csv(csv_path)
    assert head == ["t", "omega_m", "omega_l", "theta_d", "T_m", "u", "acceleration",
                    "controller", "phase", "mode"]
    # the acceleration column from the load equation by hand: J_l w_l' = T_s - b_l w_l - T_l
    p = pb.parameters
    for r in rows[:: max(1, len(rows) // 50)]:
        wl, th, mode = float(r[2]), float(r[3]), r[9]
        shaft = {"co-": p["k"] * (th + p["alpha"]), "bl": 0.0,
                 "co+": p["k"] * (th - p["alpha"])}[mode]
        acc = p["r"] * (shaft - p["b_l"] * wl - p["T_l"]) / p["J_l"]
        assert float(r[6]) == pytest.approx(acc, rel=1e-6, abs=1e-9)
    assert png.read_bytes()[:8] == PNG


def test_powertrain_sweep_still_runs(powertrain, tmp_path):
    png = tmp_path / "sweep.png"
    res = run("simulate", powertrain, "--sweep", "--json", "--plot", png)
    assert res.exit_code == 0, res.output
    cases = json.loads(res.output)["cases"]
    labels = [c["case"] for c in cases]
    assert labels[0] == "nominal" and "input delay 1 sample" in labels
    assert {"k -20%", "J_l +20%", "alpha -20%"} <= set(labels)
    nominal = simulate_json(powertrain)["metrics"]
    assert cases[0]["contact_time"] == nominal["contact_time"]
    assert cases[0]["target_time_in_order"] == nominal["target_times"]["contact"]
    assert png.read_bytes()[:8] == PNG


def test_outputs_a_failing_option_would_cost_are_kept(zoh, tmp_path):
    """A figure type matplotlib cannot write is refused before the CSV is written (it once
    replaced the old CSV, then failed); a missing directory of an output is made; a
    directory given as the output file is refused in one line."""
    old = tmp_path / "trace.csv"
    old.write_text("old\n")
    res = run("simulate", zoh, "--x0", "2,0", "--t-end", 2, "--csv", old,
              "--plot", tmp_path / "fig.xyz")
    assert res.exit_code == 2 and "--plot" in res.output and ".png" in res.output, res.output
    assert old.read_text() == "old\n"
    deep = tmp_path / "new" / "dir" / "trace.csv"
    res = run("simulate", zoh, "--x0", "2,0", "--t-end", 2, "--csv", deep)
    assert res.exit_code == 0, res.output
    assert read_csv(deep)[0][:4] == ["t", "p", "v", "u"]
    res = run("inspect", zoh, "--plot", old)
    assert res.exit_code == 2 and "is a file" in res.output
    assert old.read_text() == "old\n"


@pytest.mark.parametrize("args, says", [
    (("--x0", ""), "--x0: expected 2 finite values"),
    (("--x0", "1,2,3"), "--x0: expected 2 finite values"),
    (("--x0", "1,nan"), "--x0: expected 2 finite"),
    (("--x0", "2,0", "--t-end", "-1"), "--t-end"),
    (("--x0", "2,0", "--t-end", "nan"), "--t-end"),
    (("--x0", "2,,0"), "--x0: expected comma-separated numbers"),
])
def test_bad_x0_and_t_end_name_the_option(zoh, args, says):
    """An empty --x0 once ran from the spec's x0; a wrong one said "x0:" (not the option)."""
    res = run("simulate", zoh, *args)
    assert res.exit_code == 2 and says in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1 and "Traceback" not in res.output


def test_a_held_input_outside_u_is_refused_by_check(tmp_path):
    text = (SPECS / "double_integrator.toml").read_text().replace(
        "x0 = [4.5, 0]", "x0 = [4.5, 0]\nu0 = [7]")
    spec = tmp_path / "di.toml"
    spec.write_text(text)
    res = run("check", spec)
    assert res.exit_code == 2 and "simulation.initial_state.u0" in res.output, res.output


def test_an_output_that_cannot_be_written_stops_the_run_before_any_is(zoh, tmp_path):
    """`--csv keep.csv --plot afile/x.png` replaced keep.csv, then failed on the plot."""
    pytest.importorskip("matplotlib")
    keep, blocker = tmp_path / "keep.csv", tmp_path / "afile"
    keep.write_text("old\n")
    blocker.write_text("in the way")
    res = run("simulate", zoh, "--x0", "2,0", "--t-end", 2, "--csv", keep,
              "--plot", blocker / "x.png")
    assert res.exit_code == 2 and "afile is a file, not a directory" in res.output, res.output
    assert keep.read_text() == "old\n"
