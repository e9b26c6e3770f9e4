"""The bundled powertrain end to end, as a user runs it: synth -> verify -> simulate.

Reference numbers are computed here independently of the synthesis: the minimum number of
steps of chosen states comes from a mixed-integer program on the discrete PWA model
(`pwactl.sim.openloop`, scipy's HiGHS MILP), and no state may sit in a layer below it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import pwactl
from pwactl.cli import main
from pwactl.sim.openloop import minimum_time_open_loop

SPEC = Path(__file__).resolve().parent.parent / "specs" / "powertrain.toml"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("pt") / "powertrain.h5"
    res = CliRunner().invoke(main, ["synth", str(SPEC), "-o", str(out), "--workers", "2",
                                    "--time-limit", "600"])
    assert res.exit_code == 0, res.output
    assert "hand-over to contact: holds" in res.output
    return out


def _first_layer(layers, x):
    for j, L in enumerate(layers):
        if any(p.polytope.contains_points(x[None, :])[0] for p in L):
            return j
    return None


def test_stop_rules_reached_and_layers_respect_milp_minimum_time(result):
    ctrl = pwactl.load(result)
    pb = ctrl.problem
    ap, co = ctrl.layers["approach"], ctrl.layers["contact"]
    assert ap.stop_reason == "covers" and co.stop_reason == "covers"
    assert ap.handover["holds"] is True
    total = sum(len(law.F) for law in ctrl.laws.values())
    assert total < 10_000  # the paper's tool: about 10 000 regions
    # x0 lies in K_N(approach), in a layer no lower than its MILP minimum time
    x0 = np.asarray(pb.simulation.x0, float)
    j0 = _first_layer(ap.layers, x0)
    assert j0 is not None
    ol = minimum_time_open_loop(pb, x0, ["approach"], max_steps=j0)
    assert ol.phases and ol.phases[0].steps <= j0
    # corners of the approach target (omega_l = 30): in K_N(contact), never below the MILP
    i = pb.parameters["i"]
    alpha = pb.parameters["alpha"]
    for th, wd, tm in [(alpha - 0.005, 0.0, -10.0), (alpha, 0.5, 10.0), (alpha - 0.005, 0.5, 10.0)]:
        x = np.array([i * (30.0 + wd), 30.0, th, tm])
        j = _first_layer(co.layers, x)
        assert j is not None, x
        ol = minimum_time_open_loop(pb, x, ["contact"], max_steps=j)
        assert ol.phases and 1 <= ol.phases[0].steps <= j, (x, j)


def test_verify_passes_and_simulate_reproduces_the_tip_in(result, tmp_path):
    runner = CliRunner()
    report = tmp_path / "verify.json"
    res = runner.invoke(main, ["verify", str(result), "--workers", "2", "--quiet",
                               "--json", str(report)])
    assert res.exit_code == 0, res.output
    checks = json.loads(report.read_text())
    assert checks  # the report lists the checks
    res = runner.invoke(main, ["simulate", str(result), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    reached = out["metrics"]["target_times"]
    # the paper: 0.17 s and 0.32 s; the open-loop optimum is the lower limit
    assert 0.0 < reached["approach"] < reached["contact"] <= 0.45
    labels = [e["to"] for e in out["events"] if e["kind"] == "controller"]
    assert labels[-3:] == ["law:approach", "law:contact", "lq"]


def test_export_c_of_the_powertrain_law_equals_ctrl_evaluate(result, tmp_path):
    """`pwactl export` of both phases compiles warning-free; on 10^4 states per phase (half in
    the box, half inside K_N) the C tree, the C sequential search and ctrl.evaluate agree."""
    from pwactl.export.c_build import CController, build_shared_library, find_c_compiler
    from pwactl.export.c_code import prepare_phase
    from pwactl.export.float32 import float32_u_bound
    from pwactl.law.point_location import locate_sequential
    from pwactl.locate.frame import LocateFrame, problem_scaling

    if find_c_compiler() is None:
        pytest.skip("no C compiler (gcc or cc) on PATH")
    out_dir = tmp_path / "c"
    res = CliRunner().invoke(main, ["export", str(result), "--c", str(out_dir)])
    assert res.exit_code == 0, res.output
    src = out_dir / "pwactl_controller.c"
    stderr = build_shared_library([src], tmp_path / "libpt.so",
                                  extra_flags=("-Werror", "-I", str(out_dir)))
    assert stderr.strip() == ""
    ctrl = pwactl.load(result)
    rng = np.random.default_rng(7)
    for name in ctrl.phase_names:
        law = ctrl.laws[name]
        lib = CController(tmp_path / "libpt.so", ctrl.problem.n, ctrl.problem.m, suffix="_" + name)
        geo = ctrl.law_geometry[name]
        lo, hi = geo["bbox_lo"].min(axis=0), geo["bbox_hi"].max(axis=0)
        pool = rng.uniform(lo, hi, (300_000, lo.size))
        inside = pool[locate_sequential(law.regions, pool) >= 0][:5000]
        X = np.vstack([pool[:5000], inside])
        # point location tests containment in the problem's scaled coordinates
        frame = LocateFrame.of_scaling(problem_scaling(ctrl.problem))
        ref = locate_sequential(frame.stack(law.regions), frame.to_z(X))
        assert (ref >= 0).sum() >= 5000
        ev = ctrl.evaluate(X, phase=name)
        U, region = lib.evaluate(X, "tree")
        _, region_seq = lib.evaluate(X, "sequential")
        np.testing.assert_array_equal(region, region_seq)
        np.testing.assert_array_equal(region, ev.region)
        np.testing.assert_array_equal(region, ref)
        hit = region >= 0
        # the code computes most bounds from successor rows (pwactl.export.bound_refs), with
        # the region's offset lowered by ~1e-15: the input moves by at most the two bounds'
        # difference plus their evaluation errors (the stored rows' coefficients reach 1e8)
        exported = prepare_phase(name, law, problem=ctrl.problem).law
        bound = float32_u_bound(law, X[hit], region[hit], rounded=exported, unit=0.0)
        assert np.all(np.abs(U[hit] - ev.u[hit]) <= bound + 1e-9 * (1 + np.abs(ev.u[hit])))
        assert np.max(np.abs(U[hit] - ev.u[hit])) <= 1e-4  # Nm, of a 350 Nm range


def _band_states(P, frame, rng, per_row=20):
    """States 0.9 CONTAIN_TOL (scaled) outside each facet of ``P``, near that facet's face:
    ``eval`` accepts them in ``P``, so every claim on ``P`` must hold there too."""
    from pwactl.geometry.operations import chebyshev_ball
    from pwactl.geometry.tolerances import CONTAIN_TOL

    Az, bz = frame.rows(P.A, P.b)
    c, r = chebyshev_ball(frame.polytope(P))
    out = []
    for k in range(Az.shape[0]):
        others = np.arange(Az.shape[0]) != k
        for _ in range(per_row):
            d = rng.normal(size=c.size)
            d -= (d @ Az[k]) * Az[k]
            z = c + (bz[k] - Az[k] @ c) * Az[k] + d / np.linalg.norm(d) * r * rng.uniform(0, 3)
            if np.all(Az[others] @ z <= bz[others]):
                out.append(z + 0.9 * CONTAIN_TOL * Az[k])
    return frame.to_x(np.array(out)) if out else np.zeros((0, c.size))


def test_every_state_eval_accepts_keeps_the_layer_claim(result):
    """States just outside a region's rows, within the tolerance ``ctrl.evaluate`` accepts:
    the discrete model under the law's input must reach a lower layer (or the target).
    Independent of verify: the model, the law and evaluate only.  A law stored without the
    inset of ``stored_region`` failed this at 195 of 5 400 such states."""
    from pwactl.locate.frame import LocateFrame, problem_scaling

    ctrl = pwactl.load(result)
    pb = ctrl.problem
    frame = LocateFrame.of_scaling(problem_scaling(pb))
    rng = np.random.default_rng(0)
    for name in ctrl.phase_names:
        law = ctrl.laws[name]
        checked = 0
        for r in range(len(law.F)):
            X = _band_states(law.regions[r], frame, rng)
            if not len(X):
                continue
            ev = ctrl.evaluate(X, phase=name)
            mine = np.flatnonzero(ev.region == r)
            md = pb.modes[int(law.mode[r])]
            succ = X[mine] @ md.A.T + ev.u[mine] @ md.B.T + md.f
            after = ctrl.evaluate(succ, phase=name)
            assert np.all((after.layer >= 0) & (after.layer < law.layer[r])), (name, r)
            checked += mine.size
        assert checked > 1000, (name, checked)


def test_verify_float32_proves_the_single_precision_tables(result):
    """`pwactl verify --float32` proves the law `pwactl export --float32` writes."""
    res = CliRunner().invoke(main, ["verify", str(result), "--workers", "2", "--quiet",
                                    "--float32", "--json", "-"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert report["tables"] == "float32" and report["passed"]
