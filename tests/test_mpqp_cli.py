"""``pwactl mpqp PROBLEM.npz -o SOL.h5 [--json]`` as a user runs it."""

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from pwactl.cli import main
from pwactl.law.linear_mpc import condensed_mpqp


@pytest.fixture
def runner():
    return CliRunner()


def _di(N=3):
    return condensed_mpqp([[1, 1], [0, 1]], [[0.5], [1]], np.eye(2), 1.0, np.eye(2), N,
                          -5.0, 5.0, -1.0, 1.0)


def _save(path, **kw):
    np.savez(path, **kw)
    return str(path)


def test_box_problem_json(runner, tmp_path):
    H, f, F, A, b, B, Th = _di(3)
    prob = _save(tmp_path / "p.npz", H=H, f=f, F=F, A=A, b=b, B=B, thmin=[-5, -5], thmax=[5, 5])
    out = tmp_path / "sol.h5"
    res = runner.invoke(main, ["mpqp", prob, "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert set(data) == {"seconds", "regions", "counters"}
    assert data["regions"] == 9            # brute-force count (tests/test_mpqp_mpc.py), N = 3
    for key in ("lps", "qps", "regions_explored", "active_sets_tried"):
        assert data["counters"][key] > 0
    with h5py.File(out, "r") as h:
        assert h.attrs["n_regions"] == 9
        assert h["regions/offsets"][-1] == h["regions/rows"].shape[0]


def test_polytope_parameter_set_and_plain_output(runner, tmp_path):
    H, f, F, A, b, B, Th = _di(2)
    prob = _save(tmp_path / "p.npz", H=H, f=f, F=F, A=A, b=b, B=B, Ath=Th.A, bth=Th.b)
    res = runner.invoke(main, ["mpqp", prob, "-o", str(tmp_path / "s.h5")])
    assert res.exit_code == 0 and "5 regions" in res.output


@pytest.mark.parametrize("change,key", [
    (dict(drop="B"), "B"),
    (dict(drop="thmin"), "thmin"),
    (dict(H=-np.eye(2)), "positive definite"),
    (dict(A=np.ones((3, 5))), "A"),
    (dict(thmin=[-1, -1, -1]), "thmin"),
    (dict(Ath=np.eye(2), bth=np.ones(2)), "not both"),
])
def test_bad_npz_exit_2_one_line(runner, tmp_path, change, key):
    H, f, F, A, b, B, Th = _di(2)
    kw = dict(H=H, f=f, F=F, A=A, b=b, B=B, thmin=[-5, -5], thmax=[5, 5])
    if "drop" in change:
        kw.pop(change["drop"])
    else:
        kw.update(change)
    prob = _save(tmp_path / "p.npz", **kw)
    out = tmp_path / "s.h5"
    res = runner.invoke(main, ["mpqp", prob, "-o", str(out)])
    assert res.exit_code == 2
    lines = [l for l in res.output.splitlines() if l.strip()]
    assert len(lines) == 1 and key in lines[0] and "p.npz" in lines[0]
    assert not out.exists()


def test_not_an_npz(runner, tmp_path):
    p = tmp_path / "x.npz"
    p.write_text("hello")
    res = runner.invoke(main, ["mpqp", str(p), "-o", str(tmp_path / "s.h5")])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1
