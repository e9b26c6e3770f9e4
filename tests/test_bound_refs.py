"""A clipped law's bounds exported as references to successor rows (pwactl.export.bound_refs).

Oracles written here, not the module's formulas: the successor of a sampled (state, input)
is computed from the problem's discrete model in user units, and a referenced bound must
be the input at which that successor meets its row.  The exported bounds (double, and
recomputed from rounded rows for ``--float32``) must admit every input the stored bounds
admit, and the rounded law's successors must stay in their successor regions.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from click.testing import CliRunner

import pwactl
from pwactl.cli import main
from pwactl.export import export_c
from pwactl.export.c_build import CController, build_shared_library, find_c_compiler
from pwactl.export.bound_refs import bounds_from_rows, reference_bounds
from pwactl.export.c_code import prepare_phase
from pwactl.export.float32 import float32_u_bound, rounded_law
from pwactl.geometry.tolerances import CONTAIN_TOL, REF_TOL
from pwactl.law.table import law_inputs
from pwactl.locate.frame import LocateFrame, problem_scaling

ROOT = Path(__file__).resolve().parent


def _result(d, margin):
    """The clipped 2-D benchmark, its pieces moved in by ``margin`` (scaled units)."""
    text = (ROOT / "specs" / "pwa_sincos_clipped.toml").read_text()
    assert 'law = "clipped"' in text
    spec = d / f"sincos_{margin:g}.toml"
    spec.write_text(text.replace('law = "clipped"', f'law = "clipped"\nmargin = {margin!r}', 1))
    out = d / f"sincos_{margin:g}.h5"
    pwactl.build(spec, out, max_steps=5, workers=1)
    ctrl = pwactl.load(out)
    ctrl.source_path = out
    return ctrl


@pytest.fixture(scope="module")
def sincos(tmp_path_factory):
    ctrl = _result(tmp_path_factory.mktemp("refs"), 1e-6)
    (phase,) = ctrl.phase_names
    frame = LocateFrame.of_scaling(problem_scaling(ctrl.problem))
    law = ctrl.laws[phase]
    law_z = replace(law, regions=frame.stack(law.regions))
    return ctrl, phase, frame, law, law_z


def _interval(bounds, r, x):
    a, b = bounds.offsets[r], bounds.offsets[r + 1]
    v = bounds.F[a:b] @ x + bounds.G[a:b]
    s = bounds.side[a:b]
    lo = v[s < 0].max() if np.any(s < 0) else -np.inf
    hi = v[s > 0].min() if np.any(s > 0) else np.inf
    return lo, hi


def _inside(ctrl, phase, n, seed):
    geo = ctrl.law_geometry[phase]
    lo, hi = geo["bbox_lo"].min(axis=0), geo["bbox_hi"].max(axis=0)
    X = np.random.default_rng(seed).uniform(lo, hi, (20 * n, lo.size))
    ev = ctrl.evaluate(X, phase=phase)
    keep = ev.region >= 0
    return X[keep][:n], ev.region[keep][:n]


def test_a_referenced_bound_is_where_the_successor_meets_its_row(sincos):
    ctrl, phase, frame, law, law_z = sincos
    refs = reference_bounds(law_z, ctrl.problem, frame)
    B = law.bounds
    region_of = np.repeat(np.arange(len(law)), np.diff(B.offsets))
    beyond_1 = law.layer[region_of] >= 2
    assert refs is not None and np.all(refs.row[~beyond_1] == -1)  # layer 1: the target's rows
    assert refs.count >= 0.8 * beyond_1.sum()
    st = law_z.regions
    rng = np.random.default_rng(0)
    for k in np.flatnonzero(refs.row >= 0):
        r = region_of[k]
        md = ctrl.problem.modes[int(law.mode[r])]
        a, b = st.rows[refs.row[k]], st.b[refs.row[k]] - refs.offset[r]
        X = rng.uniform(-8, 8, (20, 2))
        u_b = X @ B.F[k] + B.G[k]
        # at the bound the successor is on the row (its test a'z+ - b is 0), and it moves
        # to the row's inner side when u moves away from the bound into the interval
        for du, sign in ((0.0, 0), (-B.side[k] * 0.1, -1)):
            Xp = X @ md.A.T + np.outer(u_b + du, md.B.reshape(-1)) + md.f.reshape(-1)
            test = frame.to_z(Xp) @ a - b
            if sign == 0:
                assert np.all(np.abs(test) <= 10 * REF_TOL)
            else:
                assert np.all(test < 0)


@pytest.mark.parametrize("float32", [False, True])
def test_the_exported_intervals_hold_the_stored_ones(sincos, float32):
    ctrl, phase, frame, law, law_z = sincos
    refs = reference_bounds(law_z, ctrl.problem, frame)
    if float32:
        exported, refs_out = rounded_law(law_z, refs, frame)
    else:
        bounds, refs_out = bounds_from_rows(law_z, refs, frame)
        exported = replace(law_z, bounds=bounds)
    assert refs_out.count > 0
    changed = 0
    X, region = _inside(ctrl, phase, 3000, 1)
    for x, r in zip(X, region):
        lo, hi = _interval(law.bounds, r, x)
        lo2, hi2 = _interval(exported.bounds, r, x)
        assert lo2 <= lo + (1e-12 * (1 + abs(lo)) if np.isfinite(lo) else 0.0)
        assert hi2 >= hi - (1e-12 * (1 + abs(hi)) if np.isfinite(hi) else 0.0)
        changed += (lo2 != lo) or (hi2 != hi)
    assert changed > 0  # the references really gave other numbers


def test_the_float32_law_keeps_successors_in_their_regions(sincos):
    ctrl, phase, frame, law, law_z = sincos
    r32 = prepare_phase(phase, law, float32=True, problem=ctrl.problem).law
    run = replace(law, F=r32.F, G=r32.G, bounds=r32.bounds)  # regions in x, as evaluated
    X, region = _inside(ctrl, phase, 4000, 2)
    beyond_1 = law.layer[region] >= 2
    X, region = X[beyond_1], region[beyond_1]
    inp = ctrl.phase_tables(phase).inputs
    u = np.clip(law_inputs(run, region, X)[:, 0], inp.lo[0], inp.hi[0])
    key = {(int(l), int(p)): i for i, (l, p) in enumerate(zip(law.layer, law.piece))}
    st = law_z.regions
    for x, r, v in zip(X, region, u):
        md = ctrl.problem.modes[int(law.mode[r])]
        zp = frame.to_z((md.A @ x + md.B.reshape(-1) * v + md.f.reshape(-1))[None])[0]
        s = key[(int(law.layer[r]) - 1, int(law.successor[r]))]
        j0, j1 = st.offsets[s], st.offsets[s + 1]
        assert np.max(st.rows[j0:j1] @ zp - st.b[j0:j1]) <= CONTAIN_TOL


def test_references_shrink_the_bound_tables(sincos, tmp_path):
    ctrl, phase, frame, law, law_z = sincos
    K, n = int(law.bounds.offsets[-1]), ctrl.problem.n
    parts = export_c(ctrl.laws, tmp_path, problem=ctrl.problem).phases[phase]["table_parts"]
    bare = export_c(ctrl.laws, tmp_path / "bare", problem=None).phases[phase]["table_parts"]
    assert bare["bounds"] >= K * (n + 1) * 8  # every bound a stored row
    # a reference (2 bytes) and its reciprocal (8) against n + 1 doubles, plus per region
    # an offset and per mode its dynamics: smaller even on this small law
    assert parts["bounds"] < 0.85 * bare["bounds"]


def test_a_robust_phase_keeps_its_bounds_explicit(sincos):
    ctrl, phase, frame, law, law_z = sincos
    toy = pwactl.load_spec(ROOT / "specs" / "uncert_toy.toml")
    unc = next(p.uncertainty for p in toy.phases if p.uncertainty is not None)
    problem = replace(ctrl.problem, phases=[replace(p, uncertainty=unc) for p in ctrl.problem.phases])
    assert reference_bounds(law_z, problem, frame) is None


def test_a_law_without_margin_keeps_its_bounds_explicit(tmp_path):
    """Its successors land on the accepted sets' boundaries: no room for a recomputed bound."""
    ctrl = _result(tmp_path, 0.0)
    (phase,) = ctrl.phase_names
    law = ctrl.laws[phase]
    frame = LocateFrame.of_scaling(problem_scaling(ctrl.problem))
    law_z = replace(law, regions=frame.stack(law.regions))
    refs = reference_bounds(law_z, ctrl.problem, frame)
    assert refs is not None and refs.count > 0  # the rows are found ...
    for float32 in (False, True):
        p = prepare_phase(phase, law, float32=float32, problem=ctrl.problem)
        assert p.bound_refs is None or p.bound_refs.count == 0  # ... but not used
        assert np.array_equal(p.law.bounds.G, law.bounds.G)


needs_cc = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler (gcc or cc) on PATH")


@needs_cc
def test_the_c_code_computes_the_exported_bounds(sincos, tmp_path):
    ctrl, phase, frame, law, law_z = sincos
    X, region = _inside(ctrl, phase, 4000, 3)
    ev = ctrl.evaluate(X, phase=phase)
    inp = ctrl.phase_tables(phase).inputs
    U = {}
    for float32 in (False, True):
        d = tmp_path / ("f32" if float32 else "f64")
        out = export_c(ctrl.laws, d, problem=ctrl.problem, float32=float32)
        build_shared_library([out.source], d / "lib.so", extra_flags=("-Werror", "-I", str(d)))
        U[float32], reg = CController(d / "lib.so", ctrl.problem.n, 1).evaluate(X)
        assert np.array_equal(reg, region)
        exported = prepare_phase(phase, law, float32=float32, problem=ctrl.problem).law
        assert exported.bounds is not law.bounds
        run = replace(law, F=exported.F, G=exported.G, bounds=exported.bounds)
        ref = np.clip(law_inputs(run, region, X)[:, 0], inp.lo[0], inp.hi[0])
        assert np.max(np.abs(U[float32][:, 0] - ref)) <= 1e-12
        if float32:
            bound = float32_u_bound(law, X, region, rounded=exported)[:, 0]
            # the bound is tight here (the recomputed bounds' difference), and the C's
            # on-line bound agrees with the rounded law's explicit one to ~1e-16
            assert np.all(np.abs(U[True][:, 0] - ev.u[:, 0]) <= bound + 1e-12)
    assert np.max(np.abs(U[False][:, 0] - ev.u[:, 0])) <= 1e-9


def test_verify_float32_proves_the_law_with_references(sincos):
    ctrl, phase, frame, law, law_z = sincos
    res = CliRunner().invoke(main, ["verify", str(ctrl.source_path), "--float32", "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "PASS" in res.output
