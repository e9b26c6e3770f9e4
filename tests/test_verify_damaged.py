"""pwactl verify ends on damaged files: the command exits 1 and names the failed check,
each failing check stops at its first certified failure (with its witness), and the
work stays bounded (LP counts against the good file's, the covering searches' cap)."""

import json
import shutil

import h5py
import numpy as np
import pytest

import pwactl
from pwactl.cli import main
from pwactl.geometry.lp import lp_counts, reset_lp_counts

SPECS = {"di": ("specs/double_integrator.toml", 3), "sincos": ("specs/pwa_sincos.toml", 4)}


@pytest.fixture(scope="module")
def files(tmp_path_factory, build_result):
    d = tmp_path_factory.mktemp("damaged")
    return {k: build_result(spec, steps, d / f"{k}.h5") for k, (spec, steps) in SPECS.items()}


def _law(h):
    return h["phases"]["000"]["law"]


def _reverse_layers(h):
    d = _law(h)["layer"]
    L = d[()]
    d[...] = L.max() + L.min() - L


def _shift_G(h):
    g = _law(h)["G"]
    G = g[()]
    G[int(np.flatnonzero(_law(h)["layer"][()] == 2)[0])] += 0.75
    g[...] = G


def _shrink_target(h):
    tb = h["model"]["phases"]["000"]["target_b"]
    tb[...] = tb[()] - 0.3


def _drop_last_region(h):
    g = _law(h)
    keep = g["offsets"][-2]
    rows, b = g["rows"][:keep], g["b"][:keep]
    per = {k: g[k][:-1] for k in g if k not in ("rows", "b")}
    for k, v in [("rows", rows), ("b", b)] + list(per.items()):
        del g[k]
        g.create_dataset(k, data=v)


# damage -> (file, the check that must fail)
DAMAGES = {
    "reversed_layers": (_reverse_layers, "sincos", "decrease"),
    "shifted_G": (_shift_G, "di", "decrease"),
    "shrunk_target": (_shrink_target, "di", "model"),
    "dropped_region": (_drop_last_region, "sincos", "coverage"),
}


def _damaged(files, tmp_path, kind):
    damage, name, _check = DAMAGES[kind]
    path = tmp_path / f"{name}-{kind}.h5"
    shutil.copy(files[name], path)
    with h5py.File(path, "r+") as h:
        damage(h)
    return path


@pytest.mark.parametrize("kind", sorted(DAMAGES))
def test_cli_exits_1_and_names_the_failed_check(files, tmp_path, runner, kind):
    path = _damaged(files, tmp_path, kind)
    out = tmp_path / "report.json"
    res = runner.invoke(main, ["verify", str(path), "--quiet", "--json", str(out)])
    assert res.exit_code == 1, res.output
    check = DAMAGES[kind][2]
    doc = json.loads(out.read_text())
    failed = [c for c in doc["checks"] if not c["passed"]]
    assert check in {c["name"] for c in failed}
    assert f"{check} [" in res.output.splitlines()[-1].split("failed: ")[1]
    for c in failed:  # each failing check stopped at its first certified failure
        assert c["failures"] == 1 and c["checked"] <= c["items"]
        assert c["checked"] == c["items"] or f"{c['checked']} of {c['items']} items" in res.output
    # the witness of a geometric failure is printed (the model check compares arrays: none)
    assert "witness [" in res.output or {c["name"] for c in failed} == {"model"}


def _lps(path, **kw):
    reset_lp_counts()
    rep = pwactl.verify(path, **kw)
    return rep, sum(lp_counts().values())


def test_reversed_layers_work_is_bounded(files, tmp_path):
    good, good_lps = _lps(files["sincos"])
    assert good.passed, good.table()
    path = _damaged(files, tmp_path, "reversed_layers")
    bad, bad_lps = _lps(path)
    assert not bad.passed and any(c.cut_short for c in bad.failed)
    every, every_lps = _lps(path, max_failures=None)
    assert len([f for c in every.failed for f in c.failures]) > len(bad.failed)
    # 0 means every item, as the CLI's --max-failures 0 (the library raised ValueError)
    zero, _ = _lps(path, max_failures=0)
    assert [len(c.failures) for c in zero.failed] == [len(c.failures) for c in every.failed]
    # stopping at the first failure saves work; the damaged file costs a small multiple of
    # the good one's LPs (measured 3.7x here: relabelled pieces and regions that still map
    # into lower labels need real covering proofs where the good file takes shortcuts), not
    # the combinatorial blow-up of unbounded covering recursions (> 10x the good file's
    # time on the powertrain)
    assert bad_lps < every_lps
    assert bad_lps <= 5 * good_lps, (bad_lps, good_lps)


def test_stop_at_first_failure_does_not_depend_on_workers(files, tmp_path):
    path = _damaged(files, tmp_path, "reversed_layers")
    strip = lambda rep: [{k: v for k, v in c.items() if k != "seconds"}
                         for c in rep.to_dict()["checks"]]
    assert strip(pwactl.verify(path, workers=1)) == strip(pwactl.verify(path, workers=2))


def test_search_at_its_cap_fails_the_check_undecided(files, tmp_path, monkeypatch):
    # a cap of one piece per search: a covering search that needs more is not decided, and
    # the check fails (no witness) rather than passing what it did not prove (the relabelled
    # law's pieces need the full covering test, which passes with the documented cap)
    from pwactl.verify import cover_search

    path = _damaged(files, tmp_path, "reversed_layers")
    assert pwactl.verify(path, checks=["coverage"]).passed
    monkeypatch.setattr(cover_search, "cover_visit_cap", lambda n_sets: 1)
    rep = pwactl.verify(path, checks=["coverage", "decrease"], max_failures=None)
    undecided = [f for c in rep.failed for f in c.failures if "work bound" in f.message]
    assert undecided and all(f.witness is None for f in undecided), rep.table()
