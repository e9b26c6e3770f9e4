"""pwactl verify on real result files (small specs, few steps), then on copies
damaged with h5py: every damage must be caught by the check that owns it;
untouched files pass; unusable files give ResultFileError / exit 2."""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

import pwactl
from pwactl.cli import main
from pwactl.errors import ResultFileError

SPECS = {"di": ("specs/double_integrator.toml", 3), "sincos": ("specs/pwa_sincos.toml", 3)}


@pytest.fixture(scope="module")
def files(tmp_path_factory, build_result):
    d = tmp_path_factory.mktemp("verify")
    return {k: build_result(spec, steps, d / f"{k}.h5") for k, (spec, steps) in SPECS.items()}


@pytest.fixture
def copy(files, tmp_path):
    def make(name):
        dst = tmp_path / f"{name}-damaged.h5"
        shutil.copy(files[name], dst)
        return dst
    return make


def _law_group(h):
    return h["phases"]["000"]["law"]


def _rewrite_law(path, order):
    """Keep (and reorder) the law's regions ``order`` (a list of region indices)."""
    with h5py.File(path, "r+") as h:
        g = _law_group(h)
        rows, b, off = g["rows"][()], g["b"][()], g["offsets"][()]
        per = {k: g[k][()] for k in g if k not in ("rows", "b", "offsets")}
        new_rows = np.vstack([rows[off[r]:off[r + 1]] for r in order])
        new_b = np.concatenate([b[off[r]:off[r + 1]] for r in order])
        new_off = np.concatenate([[0], np.cumsum([off[r + 1] - off[r] for r in order])])
        for k, v in [("rows", new_rows), ("b", new_b), ("offsets", new_off)] + \
                [(k, v[order]) for k, v in per.items()]:
            del g[k]
            g.create_dataset(k, data=v)


def _failed(rep):
    return {c.name for c in rep.failed}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_untouched_file_passes(files, name):
    rep = pwactl.verify(files[name], samples=25)
    assert rep.passed, rep.table()
    assert {c.name for c in rep.checks} >= {"model", "regions", "containment", "inputs",
                                            "decrease", "coverage", "overlaps", "volume",
                                            "closed_loop", "qp"}
    doc = json.loads(rep.to_json())
    assert doc["passed"] and all(set(c) >= {"name", "phase", "checked", "failures",
                                            "worst_margin", "seconds"} for c in doc["checks"])


def test_shifted_G_fails_decrease(copy):
    path = copy("di")
    with h5py.File(path, "r+") as h:
        G = _law_group(h)["G"]
        layer = _law_group(h)["layer"][()]
        r = int(np.flatnonzero(layer == 2)[0])
        g = G[()]
        g[r] += 0.75
        G[...] = g
    rep = pwactl.verify(path)
    assert "decrease" in _failed(rep)
    assert r in [f.region for f in rep.check("decrease").failures]


def test_swapped_laws_fail(copy):
    path = copy("sincos")
    with h5py.File(path, "r+") as h:
        g = _law_group(h)
        layer = g["layer"][()]
        F, G = g["F"][()], g["G"][()]
        # two regions of layer 3 with different laws
        cand = np.flatnonzero(layer == 3)
        a = int(cand[0])
        b = int(next(c for c in cand[1:] if not (np.allclose(F[c], F[a]) and np.allclose(G[c], G[a]))))
        F[[a, b]], G[[a, b]] = F[[b, a]], G[[b, a]]
        g["F"][...], g["G"][...] = F, G
    rep = pwactl.verify(path, samples=40)
    failed = _failed(rep)
    assert "decrease" in failed or "inputs" in failed, rep.table()
    named = {f.region for c in rep.failed for f in c.failures}
    assert named & {a, b}


def test_deleted_region_fails_coverage(copy):
    path = copy("sincos")
    with h5py.File(path, "r") as h:
        R = _law_group(h)["layer"].shape[0]
    _rewrite_law(path, [r for r in range(R) if r != R - 1])
    rep = pwactl.verify(path)
    assert _failed(rep) == {"coverage"}, rep.table()
    f = rep.check("coverage").failures[0]
    stored = pwactl.store.reader.read_result(path)
    law = stored.laws["steer"]
    w = np.array(f.witness)
    j = f.other
    # independent point test: the witness is in the piece, not in the target, and in no
    # remaining region of layer <= j
    assert stored.layers["steer"].layers[j][f.region].polytope.contains_point(w)
    assert not stored.problem.phases[0].target.contains_point(w, 0.0)
    assert not any(P.contains_point(w, 0.0) for P, lj in zip(law.regions, law.layer) if lj <= j)


def test_shrunk_target_fails(copy):
    path = copy("di")
    with h5py.File(path, "r+") as h:
        tb = h["model"]["phases"]["000"]["target_b"]
        tb[...] = tb[()] - 0.3
    rep = pwactl.verify(path)
    assert {"decrease", "model"} <= _failed(rep)
    assert "target differs" in rep.check("model").failures[0].message


def test_flipped_layer_order_fails_overlaps(copy):
    path = copy("sincos")
    with h5py.File(path, "r") as h:
        R = _law_group(h)["layer"].shape[0]
    _rewrite_law(path, list(range(R))[::-1])
    rep = pwactl.verify(path)
    assert _failed(rep) == {"overlaps"}, rep.table()
    law = pwactl.store.reader.read_result(path).laws["steer"]
    for f in rep.check("overlaps").failures:
        assert f.region < f.other and law.layer[f.region] > law.layer[f.other]
        assert law.regions[f.region].contains_point(f.witness)
        assert law.regions[f.other].contains_point(f.witness)


def test_truncated_file_is_unusable(files, tmp_path):
    path = tmp_path / "trunc.h5"
    data = files["di"].read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ResultFileError):
        pwactl.verify(path)


def test_cli_exit_codes(files, copy, tmp_path):
    from pwactl.cli import main

    runner = CliRunner()
    out = tmp_path / "report.json"
    res = runner.invoke(main, ["verify", str(files["di"]), "--json", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    assert "decrease" in res.output and "PASS" in res.output
    assert json.loads(out.read_text())["passed"] is True

    path = copy("di")
    with h5py.File(path, "r+") as h:
        tb = h["model"]["phases"]["000"]["target_b"]
        tb[...] = tb[()] - 0.3
    res = runner.invoke(main, ["verify", str(path), "--quiet"])
    assert res.exit_code == 1 and "FAIL" in res.output and "witness" in res.output

    bad = tmp_path / "trunc.h5"
    bad.write_bytes(files["di"].read_bytes()[:1000])
    res = runner.invoke(main, ["verify", str(bad)])
    assert res.exit_code == 2


def _synth(tmp_path, spec, margin):
    text = (Path(__file__).resolve().parent.parent / spec).read_text()
    if "[phases.regulate.synthesis]" not in text and "margin" not in text:
        text += f"\n[phases.regulate.synthesis]\nmargin = {margin!r}\n"
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    out = tmp_path / "out.h5"
    r = CliRunner().invoke(main, ["synth", str(spec), "-o", str(out), "--workers", "1",
                                  "--max-steps", "6"])
    assert r.exit_code == 0, r.output
    return out


@pytest.mark.parametrize("spec, margin, passes", [
    ("specs/double_integrator.toml", 0.0, False), ("specs/double_integrator.toml", 1e-4, True),
    ("tests/specs/pwa3_saturating.toml", 1e-4, True)])
def test_verify_float32_needs_room_for_the_rounding(tmp_path, spec, margin, passes):
    """Without a margin the law steers onto region rows, which the float32 tables move inward:
    an independent test saw the float32 C stall there while `verify --float32` passed.  Now
    float32_margin fails that file; with a margin every check passes, `inputs` included (the
    rounded gains of saturating regions once left the input bounds by 3e-7)."""
    out = _synth(tmp_path, spec, margin)
    r = CliRunner().invoke(main, ["verify", str(out), "--float32", "--json", "-", "--quiet"])
    report = json.loads(r.output)
    checks = {(c["name"], c["phase"]): c for c in report["checks"]}
    (room,) = [c for k, c in checks.items() if k[0] == "float32_margin"]
    assert room["passed"] is passes and r.exit_code == (0 if passes else 1), r.output
    assert room["notes"]["largest_inward_move"] > 0
    assert all(c["passed"] for k, c in checks.items() if k[0] != "float32_margin")
    double = CliRunner().invoke(main, ["verify", str(out), "--quiet"])
    assert double.exit_code == 0  # the stored double law is sound either way


def test_verify_float32_passes_a_phase_without_regions(tmp_path):
    """An empty law has no row to move: float32_margin failed it for want of a margin, and
    export --float32 warned about it."""
    spec = Path(__file__).resolve().parent / "specs" / "unreachable_target.toml"
    out = tmp_path / "empty.h5"
    r = CliRunner().invoke(main, ["synth", str(spec), "-o", str(out), "--workers", "1"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["verify", str(out), "--float32", "--json", "-", "--quiet"])
    assert r.exit_code == 0, r.output
    (room,) = [c for c in json.loads(r.output)["checks"] if c["name"] == "float32_margin"]
    assert room["passed"] and room["notes"]["largest_inward_move"] == 0
    r = CliRunner().invoke(main, ["export", str(out), "--c", str(tmp_path / "c"), "--float32"])
    assert r.exit_code == 0 and "no margin" not in r.output
