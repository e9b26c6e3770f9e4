"""A delay-aware result end to end: synth, verify, simulate, eval, export, sweep.

The spec is the ZOH double integrator (tests/problems.py) with ``[system] input_delay = 1``,
and the same map written as a ``discrete`` spec.  References are computed here: the minimum
number of steps of the delayed system ``x+ = A x + B u_{k-1}`` by an LP feasibility test per
horizon (scipy's HiGHS, written out below, sharing no synthesis code), the delay line
written out by hand, and the delay-free spec compiled on its own.
"""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.optimize import linprog

import pwactl
from pwactl.cli import main
from problems import zoh_double_integrator_spec

TS = 0.5
A = np.array([[1.0, TS], [0.0, 1.0]])    # the ZOH of p' = v, v' = u over 0.5 s
B = np.array([0.125, 0.5])
X_HI = np.array([4.0, 2.0])
T_HI = np.array([0.5, 0.5])
U_HI = 1.0
MAX_STEPS = 14

SIM = """
[phases.park.synthesis]
law = "clipped"
[simulation]
duration = 8.0
[simulation.initial_state]
kind = "given"
x0 = [3.0, 0.0]
u0 = [0.0]
"""

LQ = """
[simulation.lq]
Q = [1, 1]
R = 1
Qi = 1
mode = "free"
[simulation.setpoints]
a_request = 0.0
[simulation.options]
acceleration_state = "v"
existing_strategy_torque = 0.5
existing_strategy_hold_time = 1.0
"""


def spec_text(delay, discrete=False, extra=SIM):
    text = zoh_double_integrator_spec("di_delay", MAX_STEPS, extra)
    text = text.replace('discretization = "zoh"\n',
                        f'discretization = "zoh"\ninput_delay = {delay}\n')
    if discrete:
        text = (text.replace('discretization = "zoh"', 'discretization = "discrete"')
                .replace("A = [[0, 1], [0, 0]]", "A = [[1, 0.5], [0, 1]]")
                .replace("B = [0, 1]", "B = [0.125, 0.5]"))
    return text


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """``{"zoh": (spec, h5), "discrete": (spec, h5)}``, each synthesized through the CLI."""
    d = tmp_path_factory.mktemp("delay")
    out = {}
    for kind in ("zoh", "discrete"):
        spec = d / f"{kind}.toml"
        spec.write_text(spec_text(1, discrete=kind == "discrete"))
        h5 = d / f"{kind}.h5"
        res = run("synth", spec, "-o", h5, "--workers", "1")
        assert res.exit_code == 0, res.output
        out[kind] = (spec, h5)
    return out


# -- the oracle ---------------------------------------------------------------------------
def min_steps_delayed(x0, b0, max_steps=MAX_STEPS + 2):
    """Least N with inputs u_0..u_{N-1} in U steering ``x+ = A x + B u_{k-1}`` (u_{-1} = b0)
    from x0 into the target with every x_k in X; None when no N <= max_steps does."""
    x0 = np.asarray(x0, float)
    if np.all(np.abs(x0) <= T_HI + 1e-12):
        return 0
    for N in range(1, max_steps + 1):
        # x_k = A^k x0 + A^(k-1) B b0 + sum_{j<k-1} A^(k-2-j) B u_j  (u_{N-1} never acts)
        rows, rhs = [], []
        for k in range(1, N + 1):
            free = np.linalg.matrix_power(A, k) @ x0 + np.linalg.matrix_power(A, k - 1) @ B * b0
            G = np.zeros((2, N))
            for j in range(k - 1):
                G[:, j] = np.linalg.matrix_power(A, k - 2 - j) @ B
            bound = T_HI if k == N else X_HI
            rows += [G, -G]
            rhs += [bound - free, bound + free]
        res = linprog(np.zeros(N), A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
                      bounds=[(-U_HI, U_HI)] * N, method="highs")
        assert res.status in (0, 2), res.message
        if res.status == 0:
            return N
    return None


def test_oracle_is_one_plus_the_delay_free_minimum():
    """The delayed minimum from (x, b) is 1 + the delay-free one from A x + B b (x outside
    the target): the oracle checked against the system's own structure."""
    def free(x):
        for N in range(0, 20):
            if N == 0:
                if np.all(np.abs(x) <= T_HI + 1e-12):
                    return 0
                continue
            G = np.zeros((2 * N, N))
            f = np.zeros(2 * N)
            for k in range(1, N + 1):
                f[2 * k - 2:2 * k] = np.linalg.matrix_power(A, k) @ x
                for j in range(k):
                    G[2 * k - 2:2 * k, j] = np.linalg.matrix_power(A, k - 1 - j) @ B
            hi = np.concatenate([T_HI if k == N else X_HI for k in range(1, N + 1)])
            res = linprog(np.zeros(N), A_ub=np.vstack([G, -G]),
                          b_ub=np.concatenate([hi - f, hi + f]), bounds=[(-1, 1)] * N)
            if res.status == 0:
                return N
        return None

    rng = np.random.default_rng(3)
    for x, b in zip(rng.uniform(-1, 1, (25, 2)) * [3.5, 1.8], rng.uniform(-1, 1, 25)):
        x1 = A @ x + B * b
        if np.any(np.abs(x1) > X_HI) or np.all(np.abs(x) <= T_HI):
            continue
        want = free(x1)
        assert min_steps_delayed(x, b, 20) == (None if want is None else 1 + want)


# -- synth, verify, the law's layers -----------------------------------------------------
@pytest.mark.parametrize("kind", ["zoh", "discrete"])
def test_verify_passes_and_layers_are_the_delayed_minimum(results, kind):
    _, h5 = results[kind]
    res = run("verify", h5)
    assert res.exit_code == 0, res.output
    ctrl = pwactl.load(h5)
    assert ctrl.problem.states == ("p", "v", "u_delay1") and ctrl.problem.n_plant == 2
    rng = np.random.default_rng(11)
    Z = np.column_stack([rng.uniform(-X_HI, X_HI, (60, 2)), rng.uniform(-1, 1, 60)])
    ev = ctrl.evaluate(Z)
    inside = 0
    for z, layer in zip(Z, ev.layer):
        want = min_steps_delayed(z[:2], z[2])
        if layer >= 0:
            inside += 1
            assert layer == want, z
        else:  # converged layers: K_N is every state that can reach the target
            assert want is None, z
    assert inside > 20


@pytest.mark.parametrize("delay, verdict", [(0, 1), (2, 1), (3, 2), (-1, 2), (None, 1)])
def test_verify_checks_the_stored_delay(results, tmp_path, delay, verdict):
    """An independent test edited /model's input_delay: verify passed every value, and the
    reader took 5 (a plant of -2 states)."""
    import shutil

    import h5py

    h5 = tmp_path / "edited.h5"
    shutil.copy(results["discrete"][1], h5)
    with h5py.File(h5, "r+") as f:
        if delay is None:
            del f["model"].attrs["input_delay"]
        else:
            f["model"].attrs["input_delay"] = np.int64(delay)
    res = run("verify", h5)
    assert res.exit_code == verdict, res.output
    if verdict == 1:
        assert f"system.input_delay: stored {delay or 0} vs spec 1" in res.output
    else:
        assert "does not fit 3 states and 1 inputs" in res.output and "Traceback" not in res.output


# -- simulate -----------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["zoh", "discrete"])
def test_simulate_reaches_the_target_in_the_minimum_time(results, kind):
    spec, h5 = results[kind]
    res = run("simulate", h5, "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    steps = min_steps_delayed([3.0, 0.0], 0.0)
    assert out["plant"] == ("continuous" if kind == "zoh" else "discrete")
    assert out["input_delay"] == 1 and out["controller_input_delay"] == 1
    assert out["buffer0"] == {"u_delay1": 0.0} and out["x0"] == [3.0, 0.0]
    assert out["metrics"]["target_times"]["park"] == pytest.approx(steps * TS)
    assert out["open_loop"]["steps"]["park"] == steps
    assert out["events"][-1]["reason"] == "targets reached"


@pytest.mark.parametrize("kind", ["zoh", "discrete"])
def test_the_plant_applies_each_command_one_sample_late(results, kind):
    """Applied input k = commanded input k - 1 (u0 before t = 0); the controller sees
    (x_k, u_{k-1}); the plant's samples are the delayed map's (ZOH exact here)."""
    _, h5 = results[kind]
    sim = pwactl.simulate(h5, open_loop=False)
    tr, ctrl = sim.trace, pwactl.load(h5)
    assert sim.problem.states == ("p", "v") and sim.controller_problem.n == 3
    x, before = np.array([3.0, 0.0]), 0.0
    for k in range(tr.sample_u.shape[0]):
        z = tr.sample_controller_x[k]
        assert np.allclose(z, [*x, before], atol=1e-9)
        assert tr.sample_u[k, 0] == pytest.approx(before, abs=1e-12)
        x = A @ x + B * before
        assert np.allclose(tr.sample_x[k + 1], x, atol=1e-7)
        before = ctrl.evaluate(z[None, :]).u[0, 0]   # the law's command, applied next


def test_plant_delay_override_and_full_x0(results):
    _, h5 = results["zoh"]
    for D in (0, 2):
        tr = pwactl.simulate(h5, input_delay=D, open_loop=False).trace
        cmd = tr.sample_controller_x[1:, 2]     # u_{k} commanded at sample k
        applied = tr.sample_u[:, 0]
        assert np.allclose(applied[D:], cmd[:applied.size - D], atol=1e-12)
        assert np.all(applied[:D] == 0.0)       # u0 before t = 0
    # x0 with the buffer: the first sample applies it
    res = run("simulate", h5, "--x0", "3,0,0.5", "--json", "--no-open-loop")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["buffer0"] == {"u_delay1": 0.5}
    assert out["metrics"]["target_times"]["park"] == pytest.approx(
        min_steps_delayed([3.0, 0.0], 0.5) * TS)
    bad = run("simulate", h5, "--x0", "3,0,0.5,1")
    assert bad.exit_code == 2 and "x0: expected 2 finite values" in bad.output
    assert "Traceback" not in bad.output


def test_csv_and_plot_are_over_the_plant_states(results, tmp_path):
    _, h5 = results["discrete"]
    res = run("simulate", h5, "--csv", tmp_path / "t.csv", "--plot", tmp_path / "t.png",
              "--no-open-loop")
    assert res.exit_code == 0, res.output
    with open(tmp_path / "t.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "p", "v", "u", "controller", "phase", "mode"]
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"


def test_lq_and_existing_see_the_plant_state_only(tmp_path):
    """LQ alone and the existing strategy on the delay-aware problem equal the same
    strategies on the delay-free problem run with one sample of plant delay."""
    p1, p0 = tmp_path / "d1.toml", tmp_path / "d0.toml"
    p1.write_text(spec_text(1, extra=SIM + LQ))
    p0.write_text(spec_text(0, extra=SIM + LQ))
    delayed, free = pwactl.load_spec(p1), pwactl.load_spec(p0)
    for strategy in ("lq", "existing"):
        a = pwactl.sim.simulate_problem(delayed, strategy=strategy, open_loop=False)
        b = pwactl.sim.simulate_problem(free, strategy=strategy, input_delay=1, open_loop=False)
        assert a.scenario.input_delay == b.scenario.input_delay == 1
        assert np.array_equal(a.trace.sample_x, b.trace.sample_x)
        assert np.array_equal(a.trace.sample_u, b.trace.sample_u)
        assert a.trace.sample_u.shape[0] == 16


def test_delay_free_plant_equals_the_spec_compiled_without_delay(results, tmp_path):
    from pwactl.sim.recompile import delay_free

    spec, h5 = results["zoh"]
    stored = pwactl.load(h5).problem
    plant = delay_free(stored)
    p0 = tmp_path / "free.toml"
    p0.write_text(spec.read_text().replace("input_delay = 1\n", ""))
    want = pwactl.load_spec(p0)
    assert plant.input_delay == 0 and plant.states == want.states == ("p", "v")
    assert plant.source == stored.source
    for md, wd in zip(plant.modes, want.modes):
        for key in ("A", "B", "f", "Ac", "Bc", "fc"):
            assert np.array_equal(getattr(md, key), getattr(wd, key)), key
        assert np.array_equal(md.domain.A, wd.domain.A)
    assert np.array_equal(plant.simulation.x0, want.simulation.x0)
    assert delay_free(stored) is plant      # compiled once per problem


# -- eval, ctrl.evaluate, the C export ------------------------------------------------------
def test_eval_takes_the_buffer_states(results):
    _, h5 = results["zoh"]
    ctrl = pwactl.load(h5)
    Z = np.array([[3.0, 0.0, 0.0], [3.0, 0.0, 0.5], [1.0, -0.5, -1.0]])
    text = "u_delay1,p,v\n" + "".join(f"{z[2]},{z[0]},{z[1]}\n" for z in Z)
    res = CliRunner().invoke(main, ["eval", str(h5), "--points", "-"], input=text)
    assert res.exit_code == 0, res.output
    rows = list(csv.DictReader(io.StringIO(res.output)))
    ev = ctrl.evaluate(Z)
    for row, u, layer in zip(rows, ev.u[:, 0], ev.layer):
        assert float(row["u"]) == pytest.approx(u) and int(row["layer"]) == layer
    assert [int(r["layer"]) for r in rows[:2]] == [min_steps_delayed([3, 0], b) for b in (0, .5)]
    bad = CliRunner().invoke(main, ["eval", str(h5), "--points", "-"], input="p,v\n1,0\n")
    assert bad.exit_code == 2 and "u_delay1" in bad.output


def test_c_export_takes_the_buffer_states(results, tmp_path):
    from pwactl.export.c_build import CController, build_shared_library, find_c_compiler

    if find_c_compiler() is None:
        pytest.skip("no C compiler (gcc or cc) on PATH")
    _, h5 = results["zoh"]
    res = run("export", h5, "--c", tmp_path / "c")
    assert res.exit_code == 0, res.output
    build_shared_library([tmp_path / "c" / "pwactl_controller.c"], tmp_path / "lib.so",
                         extra_flags=("-I", str(tmp_path / "c")))
    lib = CController(tmp_path / "lib.so", 3, 1)
    ctrl = pwactl.load(h5)
    rng = np.random.default_rng(5)
    Z = np.column_stack([rng.uniform(-X_HI, X_HI, (400, 2)), rng.uniform(-1, 1, 400)])
    U, region = lib.evaluate(Z, "tree")
    ev = ctrl.evaluate(Z)
    assert np.array_equal(region, ev.region)
    hit = region >= 0
    assert hit.sum() > 50 and np.max(np.abs(U[hit] - ev.u[hit])) <= 1e-9


# -- sweep ---------------------------------------------------------------------------------
def test_sweep_runs_the_designed_delay_and_adds_the_extra_one(results):
    from pwactl.sim import run_sweep
    from pwactl.sim.sweep import default_cases

    _, h5 = results["zoh"]
    ctrl = pwactl.load(h5)
    cases = default_cases(ctrl.problem)
    assert [(c[0], c[2]) for c in cases] == [("nominal", None), ("input delay +1 sample", 2)]
    rows = run_sweep(ctrl.problem, ctrl)
    assert [(r["case"], r["input_delay"]) for r in rows] == \
        [("nominal", 1), ("input delay +1 sample", 2)]
    nominal = pwactl.simulate(h5, open_loop=False)
    assert rows[0]["success"] and rows[0]["target_time"] == \
        nominal.metrics["target_times"]["park"]
    res = run("simulate", h5, "--sweep")
    assert res.exit_code == 0 and "input delay +1 sample" in res.output
    bad = run("simulate", h5, "--sweep", "--input-delay", "2")
    assert bad.exit_code == 2 and "--input-delay" in bad.output


def test_sweep_case_runs_the_perturbed_delay_free_plant_late(tmp_path):
    """A parameter case of a delay-aware result: the plant is the spec recompiled with the
    override and no delay, and its samples follow x+ = A x + B' u_{k-1} (B' perturbed)."""
    from pwactl.sim.recompile import plant_problem
    from pwactl.sim.sweep import run_cases

    text = spec_text(1).replace("B = [0, 1]", 'B = [0, "gain"]')
    text = text.replace("[system]", "[parameters]\ngain = 1.0\n[system]", 1) \
        + '[simulation.sweep]\nparameters = ["gain"]\n'
    spec, h5 = tmp_path / "g.toml", tmp_path / "g.h5"
    spec.write_text(text)
    res = run("synth", spec, "-o", h5, "--workers", "1")
    assert res.exit_code == 0, res.output
    ctrl = pwactl.load(h5)
    plant = plant_problem(ctrl.problem, {"gain": 0.8})
    assert plant.input_delay == 0 and plant.n == 2 and plant.parameters["gain"] == 0.8
    rows = run_cases(ctrl.problem, ctrl, [("gain -20%", {"gain": 0.8}, None)])
    assert rows[0]["input_delay"] == 1 and rows[0]["error"] is None
    tr = pwactl.sim.simulate_problem(ctrl.problem, ctrl, plant_problem=plant,
                                     open_loop=False).trace
    x = np.array([3.0, 0.0])
    for k in range(tr.sample_u.shape[0]):
        assert tr.sample_u[k, 0] == pytest.approx(tr.sample_controller_x[k, 2], abs=1e-12)
        x = A @ x + 0.8 * B * tr.sample_u[k, 0]
        assert np.allclose(tr.sample_x[k + 1], x, atol=1e-7)
    assert rows[0]["success"] == (rows[0]["target_time"] is not None)


def test_sweep_nominal_case_starts_from_the_specs_buffer(tmp_path):
    """The sweep passed the plant's x0 alone, which dropped u0 from the delay buffer: its
    nominal case ran from another state than a plain simulate (found by an independent test
    session).  Now both start with the buffer holding u0."""
    from pwactl.sim import run_sweep

    spec = tmp_path / "u0.toml"
    spec.write_text(spec_text(1, discrete=True, extra=SIM.replace("u0 = [0.0]", "u0 = [0.7]")))
    h5 = tmp_path / "u0.h5"
    res = run("synth", spec, "-o", h5, "--workers", "1")
    assert res.exit_code == 0, res.output
    ctrl = pwactl.load(h5)
    plain = pwactl.simulate(h5, open_loop=False)
    assert np.allclose(plain.scenario.buffer0, [0.7])
    rows = run_sweep(ctrl.problem, ctrl)
    assert rows[0]["case"] == "nominal"
    assert rows[0]["target_time"] == plain.metrics["target_times"]["park"]
