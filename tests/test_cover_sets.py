"""``until_covers = { set = [...] }`` and ``{ hull = [...] }``: the stop means the whole
polytope lies in K_N (checked here by brute-force sampling of the set against the pieces,
independent of the covering test), and bad sets are one-line errors with key paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import pwactl
from pwactl.cli import main
from pwactl.errors import SpecError

SPEC = Path(__file__).resolve().parent.parent / "specs" / "double_integrator.toml"


def _spec(tmp_path, cover):
    text = SPEC.read_text().replace('until_covers = { box = { p = [-3, 3], v = [-1, 1] } }',
                                    f"until_covers = {cover}")
    assert f"until_covers = {cover}" in text
    path = tmp_path / "di.toml"
    path.write_text(text)
    return path


def _inside(pieces, pts):
    inside = np.zeros(len(pts), dtype=bool)
    for p in pieces:
        inside |= p.polytope.contains_points(pts)
    return inside


def _samples(P, k=4000, seed=1):
    """Uniform samples of the polytope P (rejection in its bounding box)."""
    from pwactl.geometry.operations import bounding_box

    lo, hi = bounding_box(P)
    rng = np.random.default_rng(seed)
    pts = lo + (hi - lo) * rng.random((20 * k, P.dim))
    return pts[P.contains_points(pts)][:k]


@pytest.mark.parametrize("cover", [
    '{ set = ["-2.5 <= p <= 2.5", "-0.8 <= v <= 0.8", "p + v <= 3"] }',
    '{ hull = [[-3, 0.5], [3, -0.5], [0, 1], [0, -1], [1.5, 0.7]] }',
])
def test_the_stop_is_the_first_layer_that_covers_the_whole_set(tmp_path, cover):
    problem = pwactl.load_spec(_spec(tmp_path, cover))
    cov = problem.phases[0].stop.until_covers
    P = cov.polytope
    res = pwactl.synthesize(problem, workers=1)
    ph = res.phases[0]
    assert ph.stop_reason == "covers"
    pts = _samples(P)
    if cov.hull_points is not None:  # the hull's own points are in the set
        assert P.contains_points(cov.hull_points, tol=1e-9).all()
        pts = np.vstack([pts, cov.hull_points])
    every = [p for L in ph.layers for p in L]
    assert _inside(every, pts).all()  # the stop's claim, on every sample
    below = [p for L in ph.layers[:-1] for p in L]
    assert not _inside(below, pts).all()  # one layer less does not cover it


def test_cover_sets_survive_the_result_file(tmp_path):
    out = tmp_path / "o.h5"
    pwactl.build(_spec(tmp_path, '{ hull = [[-1, -0.5], [1, -0.5], [0, 0.5]] }'), out,
                 workers=1)
    cov = pwactl.load(out).problem.phases[0].stop.until_covers
    np.testing.assert_array_equal(cov.hull_points, [[-1, -0.5], [1, -0.5], [0, 0.5]])
    assert cov.polytope.contains_points(np.array([[0.0, 0.0]]))[0]
    assert not cov.polytope.contains_points(np.array([[0.9, 0.4]]))[0]


@pytest.mark.parametrize("cover, key, words", [
    ('{ hull = [[0, 0], [1, 1], [2, 2]] }', "until_covers.hull", "lower-dimensional"),
    ('{ hull = [[0, 0], [1]] }', "until_covers.hull[1]", ""),
    ('{ set = ["p <= 1", "p >= 2"] }', "until_covers.set", "empty"),
    ('{ set = ["p <= 9", "p >= 8"] }', "until_covers", "not inside"),
    ('{ set = ["u <= 1"] }', "until_covers.set[0]", ""),
    ('{ set = [] }', "until_covers.set", "non-empty"),
    ('{ cone = [1] }', "until_covers", "exactly one of"),
    # thinner than the covering test resolves (scaled radius 1e-6 here): counted as covered
    # at step 0 with none of it in K_N (an independent test)
    ('{ box = { p = [1, 1], v = [-3, 3] } }', "until_covers.box", "too thin to cover"),
    ('{ box = { p = [1, 1.00001], v = [-3, 3] } }', "until_covers.box", "radius 1e-06"),
    ('{ set = ["p >= 1", "p <= 1.00001", "-3 <= v <= 3"] }', "until_covers.set",
     "too thin to cover"),
    ('{ phase = "regulate" }', "until_covers.phase", "cannot cover its own target"),
])
def test_bad_cover_sets_are_one_line_with_the_key_path(tmp_path, cover, key, words):
    path = _spec(tmp_path, cover)
    with pytest.raises(SpecError) as err:
        pwactl.load_spec(path)
    assert err.value.key.endswith(key), err.value.key
    assert words in str(err.value)
    r = CliRunner().invoke(main, ["check", str(path)])
    assert r.exit_code == 2 and r.output.count("\n") == 1


@pytest.mark.parametrize("cover, text, key", [
    ('{ set = ["-2 <= p <= 2", "-1 <= v <= 1"] }', "a set of 4 inequalities", "set"),
    ('{ hull = [[-2, 0], [2, 0], [0, 1]] }', "the hull of 3 points", "hull"),
])
def test_check_names_a_set_or_hull_cover(tmp_path, cover, text, key):
    """`pwactl check` said "phase None's target" for these (and lost them in --json)."""
    import json

    from click.testing import CliRunner

    from pwactl.cli import main

    spec = _spec(tmp_path, cover)
    r = CliRunner().invoke(main, ["check", str(spec)])
    assert r.exit_code == 0 and f"until_covers {text}" in r.output, r.output
    r = CliRunner().invoke(main, ["check", str(spec), "--json"])
    cov = json.loads(r.output)["phases"][0]["stop"]["until_covers"]
    assert key in cov and "phase" not in cov
    if key == "set":
        assert len(cov["set"]["b"]) == 4
