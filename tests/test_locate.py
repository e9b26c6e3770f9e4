"""Point location in every unit system, admissible inputs, layer 0, laws without regions.

Specs in tests/specs/: ``locate_di`` (double integrator, unit scales) and
``locate_di_scaled`` (the same system in the coordinates diag(1e-3, 1e3) x),
``locate_mixed`` (a mixed row u + 0.2 v <= 0.8), ``locate_unreachable`` (no state
reaches the target: zero regions).  Oracles: the specs' own numbers (bounds,
targets, dynamics), an LP feasibility problem over the input sequence for the
steps a state needs (HiGHS), and direct simulation of the discrete model.
"""

import csv
import io
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.optimize import linprog

import pwactl
from pwactl.cli import main
from pwactl.export import export_c
from pwactl.export.c_build import CController, build_shared_library, find_c_compiler

SPECS = Path(__file__).parent / "specs"
D = np.array([1e-3, 1e3])                   # x_scaled = D * x_unit
SX_UNIT = np.array([5.0, 5.0])               # half-widths of locate_di's state box
SX_SCALED = SX_UNIT * D
A_DI = np.array([[1.0, 1.0], [0.0, 1.0]])
B_DI = np.array([0.5, 1.0])
needs_cc = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler on PATH")


def synth(tmp_path_factory, name):
    path = tmp_path_factory.mktemp(name) / f"{name}.h5"
    res = CliRunner().invoke(main, ["synth", str(SPECS / f"{name}.toml"), "-o", str(path),
                                    "--workers", "1"])
    assert res.exit_code == 0, res.output
    return path


def _spec_fixture(name):
    @pytest.fixture(scope="module")
    def result(tmp_path_factory):
        return synth(tmp_path_factory, f"locate_{name}")

    return result


di, di_scaled, mixed, unreachable = (_spec_fixture(n) for n in
                                     ("di", "di_scaled", "mixed", "unreachable"))


def facet_states(ctrl, offsets, sx=None):
    """States next to every facet of every region: the foot of each region's Chebyshev centre
    on the facet's hyperplane, moved along the facet's outward normal by each of ``offsets``
    — in the scaled units ``z = x / sx`` of the spec (its state box's half-widths ``sx``), or
    in the user's units without ``sx``."""
    law = ctrl.laws["regulate"]
    centres = ctrl.law_geometry["regulate"]["chebyshev_centre"]
    out = []
    for r in range(len(law)):
        P = law.regions[r]
        c = centres[r]
        for a, b in zip(P.A, P.b):
            foot = c - (a @ c - b) * a
            normal = a if sx is None else a * sx / np.linalg.norm(a * sx) * sx
            for d in offsets:
                out.append(foot + d * normal)
    return np.array(out)


def steps_feasible(x, steps, slack):
    """Oracle (locate_di units): some inputs |u| <= 1 take x into the target |x|_inf <= 1 in
    ``steps`` steps within |x|_inf <= 5, every bound relaxed by ``slack``."""
    if steps == 0:
        return bool(np.all(np.abs(x) <= 1 + slack))
    # x_k = A^k x + sum_i A^(k-1-i) B u_i, k = 1..steps
    rows, rhs = [], []
    powers = [np.linalg.matrix_power(A_DI, k) for k in range(steps + 1)]
    for k in range(1, steps + 1):
        M = np.zeros((2, steps))
        for i in range(k):
            M[:, i] = powers[k - 1 - i] @ B_DI
        free = powers[k] @ x
        bound = 1.0 if k == steps else 5.0
        rows += [M, -M]
        rhs += [bound + slack - free, bound + slack + free]
    res = linprog(np.zeros(steps), A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
                  bounds=[(-1, 1)] * steps, method="highs")
    assert res.status in (0, 2), res.message
    return res.status == 0


# -- item 1: sound point location in every unit system ------------------------------------------
def test_scaled_spec_gives_the_same_layers_and_admissible_inputs(di, di_scaled):
    unit, scaled = pwactl.load(di), pwactl.load(di_scaled)
    rng = np.random.default_rng(0)
    # on the facet, inside the tolerance, and clearly (10x, 100x the tolerance) on either side
    X = facet_states(unit, [-1e-6, 0.0, 3e-8, 1e-6, 1e-5], SX_UNIT)
    X = np.vstack([X, rng.uniform(-5, 5, (2000, 2))])
    a, b = unit.evaluate(X), scaled.evaluate(X * D)
    assert (a.region >= 0).mean() > 0.3 and (a.layer > 1).any()
    np.testing.assert_array_equal(a.layer, b.layer)
    np.testing.assert_array_equal(a.region >= 0, b.region >= 0)
    for res in (a, b):      # |u| <= 1 exactly (the spec's bound), wherever an input is given
        ok = np.isfinite(res.u[:, 0])
        assert np.all(np.abs(res.u[ok, 0]) <= 1.0)
        assert np.array_equal(ok, res.region >= 0)
    # no layer below the true minimum: the reported steps are feasible (LP oracle; slack far
    # below what the user-unit tolerance let through in the scaled spec: 2e-5 scaled there)
    for x, j in zip(X, b.layer):
        if j >= 0:
            assert steps_feasible(x, int(j), slack=1e-5), (x, j)


def test_thin_axis_offsets_in_user_units_are_not_accepted(di_scaled):
    """A state 5e-8 (user units) outside a facet of the scaled spec is 1e-5 outside in scaled
    units along p: no region is reported for a state farther than CONTAIN_TOL = 1e-7 outside
    it in the spec's scaled units (z = x / (5 D), its state box mapped to [-1, 1])."""
    scaled = pwactl.load(di_scaled)
    law = scaled.laws["regulate"]
    X = facet_states(scaled, [5e-8, 2e-7])
    res = scaled.evaluate(X)
    sx = SX_SCALED
    worst = 0.0
    for i in np.flatnonzero(res.region >= 0):
        P = law.regions[int(res.region[i])]
        Az = P.A * sx
        dist = np.max((Az @ (X[i] / sx) - P.b) / np.linalg.norm(Az, axis=1))
        worst = max(worst, dist)
    assert worst <= 1e-7 * (1 + 1e-6)
    assert np.count_nonzero(res.region >= 0) > 20


def test_closed_loops_from_facet_adjacent_states_reach_the_target(di_scaled):
    """The issue's experiment: closed loops on the discrete model of the scaled spec started
    5e-8 (user units) outside a facet, and on the facets; all reach the target (oracle: the
    spec's target box) within the steps first reported."""
    ctrl = pwactl.load(di_scaled)
    A = np.array([[1.0, 1e-6], [0.0, 1.0]])
    B = np.array([5e-4, 1e3])
    X0 = np.vstack([facet_states(ctrl, [5e-8, 0.0]), facet_states(ctrl, [1e-6], SX_SCALED)])
    start = ctrl.evaluate(X0)
    runs = 0
    for x, j in zip(X0, start.layer):
        if j < 1:
            continue
        runs += 1
        for _ in range(int(j)):
            res = ctrl.evaluate(x)
            assert res.region >= 0 and abs(res.u[0]) <= 1.0, (x, j)
            x = A @ x + B * res.u[0]
        assert abs(x[0]) <= 1e-3 * (1 + 1e-9) and abs(x[1]) <= 1e3 * (1 + 1e-9), (x, j)
    assert runs > 50


def test_inputs_respect_mixed_rows(mixed):
    """u + 0.2 v <= 0.8 and |u| <= 1 (the spec's rows) at facet-adjacent states; the law's
    own input, unchanged, where it is admissible."""
    ctrl = pwactl.load(mixed)
    law = ctrl.laws["regulate"]
    X = facet_states(ctrl, [0.0, 3e-8, 9e-8], SX_UNIT)
    res = ctrl.evaluate(X)
    ok = res.region >= 0
    u, v = res.u[ok, 0], X[ok, 1]
    assert ok.mean() > 0.5
    assert np.all(np.abs(u) <= 1.0)
    assert np.max(u + 0.2 * v - 0.8) <= 1e-12
    # law's own input where admissible (the Chebyshev centres are deep inside their regions)
    C = ctrl.law_geometry["regulate"]["chebyshev_centre"]
    inner = ctrl.evaluate(C)
    same = inner.region == np.arange(len(law))
    assert same.mean() > 0.5
    raw = _gain(law.F, law.G, C)
    admissible = (np.abs(raw[:, 0]) <= 1.0) & (raw[:, 0] + 0.2 * C[:, 1] <= 0.8)
    keep = same & admissible
    assert keep.sum() >= 5
    np.testing.assert_array_equal(inner.u[keep], raw[keep])
    # elsewhere the law's input was off by round-off only (the centre is in its region)
    assert np.max(np.abs(inner.u[same] - raw[same])) <= 1e-12


def _gain(F, G, X):
    """``F x + G`` per state, summed as the exported C sums it: ``G``, then ``F_j x_j`` in
    order (so equal bit for bit, not only up to round-off)."""
    out = G.copy()
    for j in range(X.shape[1]):
        out = out + F[:, :, j] * X[:, j, None]
    return out


@needs_cc
def test_c_export_agrees_at_facet_adjacent_states(di_scaled, mixed, tmp_path):
    for path in (di_scaled, mixed):
        ctrl = pwactl.load(path)
        out = export_c(ctrl.laws, tmp_path / path.stem, problem=ctrl.problem)
        lib_path = tmp_path / f"{path.stem}.so"
        assert build_shared_library([out.source], lib_path, extra_flags=("-Werror",)).strip() == ""
        lib = CController(lib_path, 2, 1)
        sx = SX_SCALED if path is di_scaled else SX_UNIT
        X = np.vstack([facet_states(ctrl, [0.0, 3e-8, 1e-6], sx), facet_states(ctrl, [5e-8])])
        ev = ctrl.evaluate(X)
        for kind in ("tree", "sequential"):
            U, region = lib.evaluate(X, kind)
            np.testing.assert_array_equal(region, ev.region)
            hit = region >= 0
            assert np.max(np.abs(U[hit] - ev.u[hit])) <= 1e-12 * (1 + np.abs(ev.u[hit]).max())
        np.testing.assert_array_equal(lib.state_layer(X, region), ev.layer)


# -- item 2: layer 0 -----------------------------------------------------------------------------
def test_states_in_the_target_have_layer_zero(di, tmp_path):
    ctrl = pwactl.load(di)
    rng = np.random.default_rng(5)
    inside = rng.uniform(-1, 1, (3000, 2))                 # the spec's target |p|, |v| <= 1
    outside = rng.uniform(-5, 5, (3000, 2))
    outside = outside[np.abs(outside).max(axis=1) > 1.01]
    res = ctrl.evaluate(inside)
    assert np.all(res.layer == 0) and np.all(res.phase == 0)
    law = ctrl.laws["regulate"]
    hit = res.region >= 0
    assert hit.mean() > 0.5                                 # the target is not invariant: (1, 1)
    raw = _gain(law.F[res.region[hit]], law.G[res.region[hit]], inside[hit])
    np.testing.assert_array_equal(res.u[hit], np.clip(raw, -1, 1))
    assert np.all(np.isnan(res.u[~hit]))
    far = ctrl.evaluate(outside)
    assert np.all((far.layer >= 1) | (far.layer == -1))
    # pwactl eval reports the same
    pts = "p,v\n" + "\n".join(f"{float(x[0])!r},{float(x[1])!r}" for x in inside[:20]) + "\n"
    out = CliRunner().invoke(main, ["eval", str(di), "--points", "-"], input=pts)
    assert out.exit_code == 0, out.output
    rows = list(csv.DictReader(io.StringIO(out.output)))
    assert [int(r["layer"]) for r in rows] == [0] * 20
    # and the exported C
    if find_c_compiler() is not None:
        exp = export_c(ctrl.laws, tmp_path / "c", problem=ctrl.problem)
        build_shared_library([exp.source], tmp_path / "lib.so", extra_flags=("-Werror",))
        lib = CController(tmp_path / "lib.so", 2, 1)
        _, region = lib.evaluate(inside)
        np.testing.assert_array_equal(region, res.region)
        assert np.all(lib.state_layer(inside, region) == 0)
        _, region = lib.evaluate(outside)
        np.testing.assert_array_equal(lib.state_layer(outside, region), far.layer)


# -- item 4(a): a law with zero regions ----------------------------------------------------------
def test_law_without_regions_evaluates_as_outside(unreachable):
    ctrl = pwactl.load(unreachable)
    assert len(ctrl.laws["regulate"]) == 0
    rng = np.random.default_rng(6)
    X = rng.uniform(-5, 5, (500, 2))
    in_target = (np.abs(X[:, 0]) <= 1) & (X[:, 1] <= -4)
    res = ctrl.evaluate(X)
    assert np.all(res.region == -1) and np.all(np.isnan(res.u))
    np.testing.assert_array_equal(res.layer, np.where(in_target, 0, -1))
    tree = ctrl.locator("regulate")                         # the batch path's structure
    assert np.all(tree.locate(X) == -1)
    out = CliRunner().invoke(main, ["eval", str(unreachable), "--points", "-"], input="0,0\n0,-4.5\n")
    assert out.exit_code == 0, out.output
    rows = list(csv.DictReader(io.StringIO(out.output)))
    assert [(r["region"], r["layer"], r["u"]) for r in rows] == [("-1", "-1", "nan"),
                                                                   ("-1", "0", "nan")]


def test_export_of_a_law_without_regions_reports_outside(unreachable, tmp_path):
    X = np.random.default_rng(7).uniform(-5, 5, (500, 2))
    in_target = (np.abs(X[:, 0]) <= 1) & (X[:, 1] <= -4)
    res = CliRunner().invoke(main, ["export", str(unreachable), "--c", str(tmp_path / "c")])
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.output and "0 regions" in res.output
    if find_c_compiler() is not None:
        src = tmp_path / "c" / "pwactl_controller.c"
        build_shared_library([src], tmp_path / "lib.so", extra_flags=("-Werror",))
        lib = CController(tmp_path / "lib.so", 2, 1)
        for kind in ("tree", "sequential"):
            U, region = lib.evaluate(X, kind, fill=7.0)
            assert np.all(region == -1) and np.all(U == 7.0)
        np.testing.assert_array_equal(lib.state_layer(X, region), np.where(in_target, 0, -1))


# -- the projection onto the admissible inputs, against a QP solver ------------------------------
def test_projection_onto_mixed_rows_equals_a_qp_solution():
    import cvxpy as cp

    from pwactl.geometry.polytope import Polytope
    from pwactl.locate.inputs import AdmissibleInputs
    from pwactl.scaling import Scaling

    rng = np.random.default_rng(8)
    n, m = 2, 2
    # bounds 0 <= u1 <= 4, -1 <= u2 <= 1 and three random mixed rows through the interior
    rows = [np.r_[0, 0, 1, 0], np.r_[0, 0, -1, 0], np.r_[0, 0, 0, 1], np.r_[0, 0, 0, -1]]
    rhs = [4.0, 0.0, 1.0, 1.0]
    for _ in range(3):
        a = rng.normal(size=n + m)
        rows.append(a)
        rhs.append(abs(a[:n]).sum() * 2 + 0.5 + a[n:] @ np.array([2.0, 0.0]))
    C = Polytope(np.array(rows), np.array(rhs))
    sc = Scaling(np.zeros(n), np.array([2.0, 2.0]), np.array([2.0, 0.0]), np.array([2.0, 1.0]))
    adm = AdmissibleInputs(C, n, m, sc)
    assert adm.general and len(adm.subsets) > 0
    X = rng.uniform(-2, 2, (60, n))
    U0 = rng.uniform([-3, -3], [7, 3], (60, m))
    U, ok = adm.project(X / sc.sx, U0)
    Cx, Cu = C.A[:, :n], C.A[:, n:]
    for x, u0, u, good in zip(X, U0, U, ok):
        w = cp.Variable(m)
        prob = cp.Problem(cp.Minimize(cp.sum_squares(w - (u0 - sc.cu) / sc.su)),
                          [Cu @ (sc.cu + cp.multiply(sc.su, w)) <= C.b - Cx @ x])
        prob.solve(solver=cp.CLARABEL)
        if prob.status == "infeasible":
            assert not good and np.all(np.isnan(u))
            continue
        assert prob.status == "optimal" and good
        np.testing.assert_allclose(u, sc.cu + sc.su * w.value, atol=1e-6)
        assert np.max(Cx @ x + Cu @ u - C.b) <= 1e-12
    assert ok.sum() > 30
