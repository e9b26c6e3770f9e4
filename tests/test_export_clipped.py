"""Exported C of a clipped law (one region per piece, the QP minimiser clipped to its bounds).

References: ``ctrl.evaluate`` (the same frame and tables: region, layer and input agree at
every state) and, for the input, a per-state clip written here from the stored bound rows
(largest lower bound, smallest upper bound, then the input box), independent of the
vectorised ``pwactl.law.table.clip_to_bounds``.  Specs: ``tests/specs/pwa_sincos_clipped``
(two modes, input box) and ``tests/specs/locate_mixed_clipped`` (a mixed row
``u + 0.2 v <= 0.8``: a bound of the law and a row of the admissible-input projection).
"""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import pwactl
from pwactl.cli import main
from pwactl.export import export_c
from pwactl.export.c_build import CController, build_shared_library, find_c_compiler
from pwactl.export.c_code import prepare_phase
from pwactl.export.float32 import float32_u_bound, round_law_float32
from pwactl.geometry.tolerances import CONTAIN_TOL

needs_cc = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler (gcc or cc) on PATH")
N_STATES = 10_000


@pytest.fixture(scope="module")
def clipped_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("clipped")
    root = Path(__file__).resolve().parent
    out = {"sincos": d / "sincos.h5", "mixed": d / "mixed.h5"}
    pwactl.build(root / "specs" / "pwa_sincos_clipped.toml", out["sincos"], max_steps=5, workers=1)
    pwactl.build(root / "specs" / "locate_mixed_clipped.toml", out["mixed"], max_steps=5, workers=1)
    return out


def reference_u(law, X, region, lo, hi):
    """The clipped law's input at each state, one state at a time: ``F x + G`` raised to
    the largest lower bound row and lowered to the smallest upper one, then clipped to the
    input box ``[lo, hi]`` (no mixed rows)."""
    b = law.bounds
    u = np.full(X.shape[0], np.nan)
    for i in np.flatnonzero(region >= 0):
        r, x = region[i], X[i]
        v = float(law.F[r, 0] @ x + law.G[r, 0])
        rows = range(b.offsets[r], b.offsets[r + 1])
        lower = [b.F[k] @ x + b.G[k] for k in rows if b.side[k] < 0]
        upper = [b.F[k] @ x + b.G[k] for k in rows if b.side[k] > 0]
        v = min(max(v, *lower), *upper) if lower and upper else \
            max(v, *lower) if lower else min(v, *upper) if upper else v
        u[i] = min(max(v, lo), hi)
    return u


def build(tmp_path, ctrl, **kw):
    out = export_c(ctrl.laws, tmp_path / "c", problem=ctrl.problem, **kw)
    stderr = build_shared_library([out.source], tmp_path / "libctl.so",
                                  extra_flags=("-Werror", "-I", str(out.header.parent)))
    assert stderr.strip() == ""
    return out


def states(ctrl, phase, rng):
    geo = ctrl.law_geometry[phase]
    lo, hi = geo["bbox_lo"].min(axis=0), geo["bbox_hi"].max(axis=0)
    return rng.uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), (N_STATES, lo.size))


@needs_cc
@pytest.mark.parametrize("case", ["sincos", "mixed"])
def test_clipped_c_equals_ctrl_evaluate(clipped_files, tmp_path, case):
    ctrl = pwactl.load(clipped_files[case])
    (phase,) = ctrl.phase_names
    law = ctrl.laws[phase]
    assert law.bounds is not None and law.bounds.offsets[-1] > 0
    out = build(tmp_path, ctrl)
    assert out.phases[phase]["bound_rows"] == int(law.bounds.offsets[-1])
    assert out.phases[phase]["table_parts"]["bounds"] > 0
    lib = CController(tmp_path / "libctl.so", ctrl.problem.n, 1)
    X = states(ctrl, phase, np.random.default_rng(0))
    ev = ctrl.evaluate(X, phase=phase)
    hit = ev.region >= 0
    assert 0.2 < hit.mean() < 0.95
    raw = np.einsum("kj,kj->k", law.F[ev.region[hit], 0], X[hit]) + law.G[ev.region[hit], 0]
    clipped = np.abs(raw - ev.u[hit, 0]) > 1e-6
    assert clipped.mean() > 0.1  # the bounds decide u at many states: the check has teeth
    for kind in ("tree", "sequential"):
        U, region = lib.evaluate(X, kind)
        assert np.array_equal(region, ev.region), kind  # same frame, same tables: everywhere
        assert np.max(np.abs(U[hit, 0] - ev.u[hit, 0])) <= 1e-12 * (1 + np.abs(ev.u[hit, 0]).max())
        assert np.all(np.isnan(U[~hit]))
    assert np.array_equal(lib.state_layer(X, region), ev.layer)
    if case == "sincos":  # input box only: the per-state reference applies as it is
        inp = ctrl.phase_tables(phase).inputs
        ref = reference_u(law, X, ev.region, inp.lo[0], inp.hi[0])
        assert np.max(np.abs(U[hit, 0] - ref[hit])) <= 1e-12
    else:  # the mixed row is a bound of the law: the projection never has to move u
        inp = ctrl.phase_tables(phase).inputs
        assert inp.general
        Z = ctrl.frame.to_z(X[hit])
        assert np.all(inp.violation(Z, U[hit]) <= 1e-9)


@needs_cc
def test_clipped_float32_is_the_rounded_law_within_the_bound(clipped_files, tmp_path):
    ctrl = pwactl.load(clipped_files["sincos"])
    (phase,) = ctrl.phase_names
    law = ctrl.laws[phase]
    out = build(tmp_path, ctrl, float32=True)
    assert "static const float" in out.source.read_text()
    parts64 = export_c(ctrl.laws, tmp_path / "c64", problem=ctrl.problem).phases[phase]
    # the explicit bound rows stay double (ill-conditioned rows: pwactl.export.float32) and
    # the others are references in both precisions; the rest shrinks
    assert out.phases[phase]["table_parts"]["bounds"] == parts64["table_parts"]["bounds"]
    assert out.phases[phase]["table_parts"]["location"] < parts64["table_parts"]["location"]
    lib = CController(tmp_path / "libctl.so", ctrl.problem.n, 1)
    X = states(ctrl, phase, np.random.default_rng(1))
    U, region = lib.evaluate(X)
    ev = ctrl.evaluate(X, phase=phase)
    # away from every facet (by more than the rounding of a row test) the regions agree
    Z = ctrl.frame.to_z(X)
    st = ctrl.phase_tables(phase).scaled_regions
    near = np.zeros(X.shape[0], dtype=bool)
    for r in range(len(law)):
        P = st[r]
        near |= np.abs((Z @ P.A.T - P.b).max(axis=1) - CONTAIN_TOL) < 1e-5
    same = ~near & (ev.region >= 0)
    assert same.mean() > 0.3 and np.array_equal(region[same], ev.region[same])
    err = np.abs(U[same, 0] - ev.u[same, 0])
    # exactly the controller of the rounded law: rounded gains, double bound rows (a law
    # without margin keeps them as stored; tests/test_bound_refs.py covers references)
    r32 = prepare_phase(phase, law, float32=True, problem=ctrl.problem).law
    assert np.array_equal(r32.bounds.F, law.bounds.F) and np.array_equal(r32.bounds.G, law.bounds.G)
    assert not np.array_equal(r32.F, law.F)
    assert np.array_equal(round_law_float32(law).F, r32.F)
    bound = float32_u_bound(law, X[same], ev.region[same], rounded=r32)[:, 0]
    assert np.all(err <= bound)
    assert err.max() > 1e-9  # really single precision somewhere
    inp = ctrl.phase_tables(phase).inputs
    ref = reference_u(r32, X, region, inp.lo[0], inp.hi[0])
    hit = region >= 0
    assert np.max(np.abs(U[hit, 0] - ref[hit])) <= 1e-12


def test_cli_eval_uses_the_bounds(clipped_files, tmp_path):
    ctrl = pwactl.load(clipped_files["sincos"])
    (phase,) = ctrl.phase_names
    law = ctrl.laws[phase]
    X = states(ctrl, phase, np.random.default_rng(2))[:400]
    ev = ctrl.evaluate(X, phase=phase)
    inp = ctrl.phase_tables(phase).inputs
    ref = reference_u(law, X, ev.region, inp.lo[0], inp.hi[0])
    hit = ev.region >= 0
    raw = np.einsum("kj,kj->k", law.F[ev.region[hit], 0], X[hit]) + law.G[ev.region[hit], 0]
    assert np.mean(np.abs(raw - ref[hit]) > 1e-6) > 0.1
    pts = tmp_path / "x.csv"
    np.savetxt(pts, X, delimiter=",", header="x1,x2", comments="")
    res = CliRunner().invoke(main, ["eval", str(clipped_files["sincos"]), "--phase", phase,
                                    "--points", str(pts)])
    assert res.exit_code == 0, res.output
    lines = [ln.split(",") for ln in res.output.splitlines() if ln.strip()]
    col = lines[0].index("u")
    u = np.array([float(ln[col]) for ln in lines[1:]])
    assert np.allclose(u[hit], ref[hit], rtol=0, atol=1e-9)


def test_cli_export_reports_the_bounds(clipped_files, tmp_path):
    res = CliRunner().invoke(main, ["export", str(clipped_files["mixed"]), "--c", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    law = pwactl.load(clipped_files["mixed"]).laws["regulate"]
    assert f"{int(law.bounds.offsets[-1])} input bound rows (clipped law)" in res.output
    source = (tmp_path / "o" / "pwactl_controller.c").read_text()
    assert "regulate_bnd_off" in source and "the clipped law" in source
