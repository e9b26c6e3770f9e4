"""Evaluation: fast point location = sequential reference; file = memory; ``pwactl eval``."""

import csv
import io

import numpy as np
import pytest
from click.testing import CliRunner

import pwactl
from pwactl.controller import Controller
from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.law.point_location import SequentialLocator, locate_sequential
from pwactl.locate import build_search_tree
from pwactl.law.region_law import explicit_law
from pwactl.store import write_result

from test_store import double_integrator_result


@pytest.fixture(scope="module")
def di(tmp_path_factory):
    res = double_integrator_result(steps=6)
    law = explicit_law(res.problem, res.phases[0])
    path = tmp_path_factory.mktemp("eval") / "di.h5"
    write_result(path, res, {"regulate": law})
    return path, res, law


def random_stack(R, n, rng, scale=1.0):
    polys = []
    for _ in range(R):
        c = rng.uniform(-scale, scale, n)
        A = rng.normal(size=(n + 4, n))
        A /= np.linalg.norm(A, axis=1)[:, None]
        box = Polytope.from_box(c - 0.5 * scale, c + 0.5 * scale)  # keeps every region bounded
        polys.append(Polytope(np.vstack([A, box.A]),
                              np.concatenate([A @ c + rng.uniform(0.05, 0.4, n + 4) * scale, box.b])))
    return PolytopeStack.from_list(polys)


@pytest.mark.parametrize("n,R", [(2, 60), (3, 100), (4, 150)])
def test_fast_equals_sequential_on_overlapping_regions(n, R):
    rng = np.random.default_rng(n)
    stack = random_stack(R, n, rng)
    X = rng.uniform(-1.3, 1.3, (5000, n))
    ref = locate_sequential(stack, X)
    # shallow trees leave long candidate lists in the leaves; deep ones resolve most cells
    for kw in ({}, {"max_depth": 2}, {"leaf_rows": 1000}, {"leaf_rows": 4, "max_depth": 12},
               {"max_candidates": 4, "trim_size": 0}):
        fast = build_search_tree(stack, **kw).locate(X)
        np.testing.assert_array_equal(fast, ref)
    assert (ref >= 0).mean() > 0.2
    # overlaps really occur, and the lower index wins
    counts = np.array([stack[r].contains_points(X) for r in range(R)]).sum(axis=0)
    assert np.any(counts >= 2)


def test_points_on_boundaries_and_outside():
    rng = np.random.default_rng(7)
    stack = random_stack(40, 2, rng)
    # vertices of the box of every region, centres, far away points, NaN
    pts = [np.zeros(2), np.full(2, 1e9), np.full(2, -1e9)]
    for P in stack:
        k = int(rng.integers(P.n_rows))
        # a point exactly on facet k: project a random point onto the hyperplane
        y = rng.uniform(-1, 1, 2)
        pts.append(y - (P.A[k] @ y - P.b[k]) * P.A[k])
    X = np.array(pts)
    tree = build_search_tree(stack)
    np.testing.assert_array_equal(tree.locate(X), locate_sequential(stack, X))
    assert tree.locate(np.array([[np.nan, 0.0]]))[0] == -1
    # points on facets are where the band fallback answers
    assert tree.in_band(X).any()


def test_unbounded_regions_fall_back_to_the_sequential_search():
    half = Polytope(np.array([[1.0, 0.0]]), np.array([-2.0]))  # x1 <= -2, unbounded
    box = Polytope.from_box([-1, -1], [1, 1])
    stack = PolytopeStack.from_list([box, half, Polytope.from_box([-3, -3], [3, 3])])
    X = np.array([[0.0, 0.0], [-50.0, 1e6], [2.5, 0.0], [50.0, 0.0], [-2.5, 0.0]])
    from pwactl.geometry.errors import GeometryError

    with pytest.raises(GeometryError, match="unbounded"):
        build_search_tree(stack)
    loc = SequentialLocator(stack)
    np.testing.assert_array_equal(loc.locate(X), [0, 1, 2, -1, 1])


def test_lowest_layer_wins(di):
    _, res, law = di
    ctrl = Controller(res.problem, {"regulate": law})
    X = np.random.default_rng(0).uniform(-5, 5, (5000, 2))
    out = ctrl.evaluate(X)
    pl = res.phases[0]
    for i in np.flatnonzero(out.layer >= 0)[:500]:
        # independent: smallest j whose layer piece contains x (layer 0: the target)
        j = min(j for j in range(len(pl.layers)) if pl.layers[j][0].polytope.contains_point(X[i]))
        assert out.layer[i] == j
    target = pl.layers[0][0].polytope
    outside_all = ~np.any([p[0].polytope.contains_points(X) for p in pl.layers[1:]], axis=0)
    assert np.all(out.region[outside_all] == -1) and np.all(np.isnan(out.u[outside_all]))
    assert target.contains_points(X).any()


def test_file_equals_memory(di):
    path, res, law = di
    mem = Controller(res.problem, {"regulate": law}, {"regulate": res.phases[0]})
    disk = pwactl.load(path)
    assert disk.phase_names == ("regulate",) and disk.attrs["spec_hash"] == res.problem.spec_hash
    assert disk.diagnostics["regulate"] == res.phases[0].diagnostics
    X = np.random.default_rng(1).uniform(-6, 6, (20000, 2))
    a, b = mem.evaluate(X), disk.evaluate(X, phase="regulate")
    for key in ("u", "region", "layer", "phase"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    one = disk.evaluate(X[0])
    assert one.u.shape == (1,) and isinstance(one.region, int)
    assert one.region == b.region[0]
    with pytest.raises(ValueError, match="2 coordinates"):
        disk.evaluate(np.zeros(3))
    with pytest.raises(KeyError):
        disk.evaluate(X, phase="nope")


def test_phase_fallback_order(di):
    """Without ``phase``: the first phase in spec order whose law contains the state."""
    _, res, law = di
    import dataclasses
    problem = res.problem
    second = dataclasses.replace(problem.phases[0], name="second")
    prob2 = dataclasses.replace(problem, phases=(problem.phases[0], second))
    small = PolytopeStack.from_list([Polytope.from_box([-0.5, -0.5], [0.5, 0.5])])
    wide = PolytopeStack.from_list([Polytope.from_box([-9, -9], [9, 9])])
    mk = lambda st, g, name: type(law)(name, st, np.zeros((1, 1, 2)), np.full((1, 1), g),
                                       np.ones(1, np.int64), np.zeros(1, np.int64),
                                       np.zeros(1, np.int64), np.zeros(1, np.int64))
    ctrl = Controller(prob2, {"second": mk(wide, -0.5, "second"), "regulate": mk(small, 0.5, "regulate")})
    assert ctrl.phase_names == ("regulate", "second")
    out = ctrl.evaluate(np.array([[0.0, 0.0], [3.0, 3.0], [20.0, 0.0]]))
    np.testing.assert_array_equal(out.phase, [0, 1, -1])
    np.testing.assert_array_equal(out.u[:2, 0], [0.5, -0.5])


# -- CLI ----------------------------------------------------------------------------------
def run(args, stdin=None):
    from pwactl.cli import main

    return CliRunner().invoke(main, args, input=stdin)


def test_eval_cli(di, tmp_path):
    path, res, law = di
    pts = tmp_path / "pts.csv"
    X = np.array([[0.3, -0.2], [4.9, 4.9], [-2.0, 1.0]])
    pts.write_text("v,p\n" + "\n".join(f"{x[1]},{x[0]}" for x in X) + "\n")
    out = run(["eval", str(path), "--phase", "regulate", "--points", str(pts)])
    assert out.exit_code == 0, out.output
    rows = list(csv.DictReader(io.StringIO(out.output)))
    assert list(rows[0]) == ["p", "v", "u", "region", "layer", "phase"]
    ref = pwactl.load(path).evaluate(X)
    for row, x, u, r in zip(rows, X, ref.u[:, 0], ref.region):
        assert [float(row["p"]), float(row["v"])] == list(x)
        assert int(row["region"]) == r
        if r >= 0:
            assert float(row["u"]) == u and row["phase"] == "regulate"
        else:
            assert row["u"] == "nan" and row["phase"] == ""
    plain = run(["eval", str(path), "--points", "-"], stdin="0.3,-0.2\n")
    assert plain.exit_code == 0 and plain.output.splitlines()[1].startswith("0.3,-0.2,")


@pytest.mark.parametrize("stdin,message", [
    ("p,w\n1,2\n", "header must name the states"),
    ("1,2,3\n", "line 1: expected 2 values"),
    ("1,abc\n", "not a number"),
    ("", "no points"),
    ("1,inf\n", "finite"),
])
def test_eval_cli_bad_points(di, stdin, message):
    path, _, _ = di
    out = run(["eval", str(path), "--points", "-"], stdin=stdin)
    assert out.exit_code == 2
    assert message in out.output and len(out.output.strip().splitlines()) == 1


def test_eval_cli_bad_files(di, tmp_path):
    path, _, _ = di
    out = run(["eval", str(path), "--phase", "nope", "--points", "-"], stdin="0,0\n")
    assert out.exit_code == 2 and "no law for phase 'nope'" in out.output
    out = run(["eval", str(tmp_path / "missing.csv"), "--points", "-"], stdin="0,0\n")
    assert out.exit_code == 2 and "no such result file" in out.output
    broken = tmp_path / "broken.h5"
    broken.write_bytes(path.read_bytes()[:1000])
    out = run(["eval", str(broken), "--points", "-"], stdin="0,0\n")
    assert out.exit_code == 2 and "truncated" in out.output
    out = run(["eval", str(path), "--points", str(tmp_path / "none.csv")])
    assert out.exit_code == 2 and "cannot read" in out.output


def test_large_batches_use_the_search_tree(di):
    from pwactl.controller import TREE_MIN_BATCH
    from pwactl.locate import SearchTree

    path, _, law = di
    ctrl = pwactl.load(path)
    X = np.random.default_rng(3).uniform(-6, 6, (TREE_MIN_BATCH + 10, 2))
    small = ctrl.evaluate(X[:50])
    assert not ctrl._locators  # a few states: sequential, no tree built
    big = ctrl.evaluate(X)
    assert isinstance(ctrl.locator("regulate"), SearchTree)
    np.testing.assert_array_equal(big.region, locate_sequential(law.regions, X))
    np.testing.assert_array_equal(big.region[:50], small.region)
    ok = big.region >= 0
    np.testing.assert_allclose(big.u[ok], np.einsum("kij,kj->ki", law.F[big.region[ok]], X[ok])
                               + law.G[big.region[ok]], atol=1e-12)


def test_a_few_states_get_the_trees_answer_at_the_tolerance_edge(tmp_path):
    """States placed CONTAIN_TOL (give or take 1e-13) outside each facet, scaled: the
    small-batch search and the search tree (and so the C) give the same region.  numpy's
    matrix product once answered differently for about 1 state in 6 there."""
    from pathlib import Path

    from pwactl.cli import main
    from pwactl.geometry.tolerances import CONTAIN_TOL

    spec = Path(__file__).resolve().parent.parent / "specs" / "pwa_sincos.toml"
    out = tmp_path / "s.h5"
    r = CliRunner().invoke(main, ["synth", str(spec), "-o", str(out), "--workers", "1",
                                  "--max-steps", "5"])
    assert r.exit_code == 0, r.output
    ctrl = pwactl.load(out)
    (phase,) = ctrl.phase_names
    st = ctrl.phase_tables(phase).scaled_regions
    centres = ctrl.frame.to_z(ctrl.law_geometry[phase]["chebyshev_centre"])
    Z = []
    for k in range(len(st)):
        for a, b in zip(st.rows[st.offsets[k]:st.offsets[k + 1]], st.b[st.offsets[k]:st.offsets[k + 1]]):
            for eps in (CONTAIN_TOL - 1e-13, CONTAIN_TOL, CONTAIN_TOL + 1e-13, 0.0):
                Z.append(centres[k] + (b + eps - a @ centres[k]) * a)
    X = np.asarray(Z) * ctrl.frame.scale + ctrl.frame.centre
    small = np.concatenate([ctrl.evaluate(X[i:i + 7], phase=phase).region
                            for i in range(0, len(X), 7)])
    tree = ctrl.locator(phase).locate(X)
    assert len(X) > 200
    np.testing.assert_array_equal(small, tree)


def test_eval_reads_a_spreadsheets_bom_and_names_a_column_given_twice(di):
    path, _, _ = di
    r = run(["eval", str(path), "--points", "-"], stdin="\ufeffp,v\n0.5,0.1\n")
    assert r.exit_code == 0, r.output
    r = run(["eval", str(path), "--points", "-"], stdin="p,p\n0.5,0.1\n")
    assert r.exit_code == 2 and "twice: p" in r.output


def test_evaluate_refuses_complex_states_and_a_boolean_phase(di):
    path, _, _ = di
    ctrl = pwactl.load(path)
    with pytest.raises(TypeError, match="real"):
        ctrl.evaluate(np.array([0.5 + 1j, 0.1]))
    with pytest.raises(TypeError, match="phase"):
        ctrl.evaluate([0.5, 0.1], phase=True)
