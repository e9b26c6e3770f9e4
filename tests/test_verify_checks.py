"""pwactl verify on in-memory results: a hand-built deadbeat law for the double
integrator (valid by construction), then damaged copies; each damage must be
caught by the check that owns it, and the untouched result must pass."""

from dataclasses import replace

import numpy as np
import pytest

from pwactl import load_spec
from pwactl.geometry.operations import intersect, minimal, preimage
from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.law.region_law import stored_region
from pwactl.law.table import PiecewiseAffineLaw
from pwactl.scaling import Scaling
from pwactl.results import PhaseLayers, Piece, StepRow
from pwactl.verify import verify_objects

SPEC = "specs/double_integrator.toml"
K = np.array([[-1.0, -1.5]])  # deadbeat: (A + B K)^2 = 0
EXACT = ["model", "regions", "containment", "inputs", "decrease", "coverage", "overlaps",
         "handover", "volume"]


def _mc_fraction(X, sets, rng, count=40000):
    """Independent reference: fraction of X covered by the union of ``sets``."""
    lo, hi = np.array([-5.0, -5.0]), np.array([5.0, 5.0])  # the spec's state box
    Z = rng.uniform(lo, hi, size=(count, 2))
    Z = Z[X.contains_points(Z, 0.0)]
    inside = np.zeros(len(Z), dtype=bool)
    for S in sets:
        inside |= S.contains_points(Z, 0.0)
    return float(inside.mean())


def _law(name, regs, lay, F=None, G=None, mode=None, piece=None, succ=None):
    R = len(regs)
    return PiecewiseAffineLaw(
        name, PolytopeStack.from_list(regs, dim=2),
        np.repeat(K[None], R, 0) if F is None else F, np.zeros((R, 1)) if G is None else G,
        np.asarray(lay, dtype=np.int64), np.zeros(R, np.int64) if mode is None else mode,
        np.zeros(R, np.int64) if piece is None else piece,
        np.zeros(R, np.int64) if succ is None else succ)


@pytest.fixture(scope="module")
def deadbeat():
    """Layers R_j = {x in X : |Kx| <= 1, (A+BK) x in R_{j-1}}, R_0 = target; each
    layer's law is split into two regions (x1 <= 0, x1 >= 0)."""
    prob = load_spec(SPEC)
    ph, md = prob.phases[0], prob.modes[0]
    M = md.A + md.B @ K
    lim = Polytope(np.vstack([K, -K]), np.ones(2))
    prev, layers, regs, lay = ph.target, [(Piece(ph.target, 0, -1, -1),)], [], []
    for j in range(1, 4):
        Rj = minimal(intersect(ph.X, lim, preimage(prev, M, np.zeros(2))))
        layers.append((Piece(Rj, j, 0, 0),))
        for half in (Polytope([[1.0, 0]], [0.0]), Polytope([[-1.0, 0]], [0.0])):
            regs.append(minimal(intersect(Rj, half)))
            lay.append(j)
        prev = Rj
    # the claim counts the layers' pieces (layers >= 1), not the target: docs/verify.md
    frac = _mc_fraction(ph.X, regs, np.random.default_rng(7))
    rows = tuple(StepRow(j, 1, 0, 0, 1, j, frac if j == 3 else 0.0, "mc:20000:seed=0", 0, 0.0)
                 for j in range(1, 4))
    pl = PhaseLayers(ph.name, tuple(layers), rows, "max_steps", None)
    return prob, {ph.name: _law(ph.name, _as_stored(prob, regs), lay)}, {ph.name: pl}


def _as_stored(prob, regs):
    """Regions as pwactl stores them: inset by what point location accepts."""
    sc = Scaling.from_problem(prob)
    return [stored_region(P, sc) for P in regs]


def _failed(rep):
    return {c.name for c in rep.failed}


def test_untouched_passes(deadbeat):
    prob, laws, layers = deadbeat
    rep = verify_objects(prob, laws, layers, samples=30, checks=EXACT + ["closed_loop"])
    assert rep.passed, rep.table()
    assert rep.check("decrease").checked == 6 and rep.check("coverage").checked == 4
    assert rep.check("closed_loop").checked == 30


def test_qp_crosscheck_detects_non_optimal_law(deadbeat):
    # deadbeat is a valid law but not the one-step QP optimum: the QP check must say so
    prob, laws, layers = deadbeat
    rep = verify_objects(prob, laws, layers, samples=10, checks=["qp"])
    assert _failed(rep) == {"qp"}
    assert all(f.witness is not None for f in rep.check("qp").failures)


def test_shifted_G_fails_decrease(deadbeat):
    prob, laws, layers = deadbeat
    law = laws["regulate"]
    G = law.G.copy()
    G[0] += 0.5
    rep = verify_objects(prob, {"regulate": replace(law, G=G)}, layers, checks=EXACT)
    assert "decrease" in _failed(rep)
    fails = rep.check("decrease").failures
    assert [f.region for f in fails] == [0]
    # the witness really maps outside the target
    x = np.array(fails[0].witness)
    md = prob.modes[0]
    xp = md.A @ x + md.B @ (K @ x + G[0])
    assert not prob.phases[0].target.contains_point(xp)


def test_deleted_region_fails_coverage_only(deadbeat):
    prob, laws, layers = deadbeat
    law = laws["regulate"]
    keep = [r for r in range(len(law)) if r != 1]
    regs = [law.regions[r] for r in keep]
    damaged = _law("regulate", regs, law.layer[keep])
    rep = verify_objects(prob, {"regulate": damaged}, layers, checks=EXACT)
    assert _failed(rep) == {"coverage"}, rep.table()
    f = rep.check("coverage").failures[0]
    assert f.what == "piece" and f.other == 1  # the layer-1 piece has a hole
    # the witness lies in the piece, outside the target and the remaining layer-1 regions
    w = np.array(f.witness)
    assert layers["regulate"].layers[1][0].polytope.contains_point(w)
    assert not prob.phases[0].target.contains_point(w, 0.0)
    assert not any(P.contains_point(w, 0.0) for P, j in zip(regs, damaged.layer) if j <= 1)


def test_shrunk_target_fails(deadbeat):
    prob, laws, layers = deadbeat
    ph = prob.phases[0]
    small = Polytope.from_box([-0.5, -0.5], [0.5, 0.5])
    damaged = replace(prob, phases=(replace(ph, target=small),))
    rep = verify_objects(damaged, laws, layers, checks=EXACT)
    assert {"decrease", "coverage", "model"} <= _failed(rep)
    assert any(f.what == "piece" and f.other == -1 for f in rep.check("coverage").failures)


def test_flipped_layer_order_fails_overlaps(deadbeat):
    prob, laws, layers = deadbeat
    law = laws["regulate"]
    order = np.arange(len(law))[::-1]
    flipped = _law("regulate", [law.regions[r] for r in order], law.layer[order])
    rep = verify_objects(prob, {"regulate": flipped}, layers, checks=EXACT)
    assert _failed(rep) == {"overlaps"}, rep.table()
    for f in rep.check("overlaps").failures:
        assert flipped.layer[f.region] > flipped.layer[f.other]
        assert flipped.regions[f.region].contains_point(f.witness)
        assert flipped.regions[f.other].contains_point(f.witness)


def test_region_outside_input_bounds(deadbeat):
    prob, laws, layers = deadbeat
    law = laws["regulate"]
    F = law.F.copy()
    F[5] *= 3.0
    rep = verify_objects(prob, {"regulate": replace(law, F=F)}, layers, checks=["inputs"])
    assert [f.region for f in rep.check("inputs").failures] == [5]


def test_changed_model_fails_model_check(deadbeat):
    prob, laws, layers = deadbeat
    md = prob.modes[0]
    A = md.A.copy()
    A[0, 1] = 1.01
    rep = verify_objects(replace(prob, modes=(replace(md, A=A),)), laws, layers, checks=["model"])
    assert _failed(rep) == {"model"}
    assert "modes.linear.A" in rep.check("model").failures[0].message


def test_handover(deadbeat):
    prob, laws, layers = deadbeat
    ph = prob.phases[0]
    first = replace(ph, hands_over_to="second")
    ok = replace(prob, phases=(first, replace(ph, name="second")))
    both = {"regulate": laws["regulate"], "second": replace(laws["regulate"], phase="second")}
    rep = verify_objects(ok, both, {}, checks=["handover"])
    assert rep.passed and rep.check("handover").checked == 1
    tiny = Polytope.from_box([-0.1, -0.1], [0.1, 0.1])
    bad = replace(prob, phases=(first, replace(ph, name="second", target=tiny)))
    empty = _law("second", [], [])
    rep = verify_objects(bad, {"regulate": laws["regulate"], "second": empty}, {},
                         checks=["handover"])
    f = rep.check("handover").failures[0]
    w = np.array(f.witness)
    assert ph.target.contains_point(w) and not tiny.contains_point(w)


def test_wrong_volume_claim(deadbeat):
    prob, laws, layers = deadbeat
    pl = layers["regulate"]
    rows = pl.diagnostics[:-1] + (replace(pl.diagnostics[-1],
                                          volume_fraction=pl.diagnostics[-1].volume_fraction + 0.05),)
    rep = verify_objects(prob, laws, {"regulate": replace(pl, diagnostics=rows)},
                         checks=["volume"])
    assert _failed(rep) == {"volume"}


def test_report_is_deterministic_across_workers(deadbeat):
    prob, laws, layers = deadbeat
    a = verify_objects(prob, laws, layers, checks=EXACT, workers=1).to_dict()
    b = verify_objects(prob, laws, layers, checks=EXACT, workers=2).to_dict()
    strip = lambda d: [{k: v for k, v in c.items() if k != "seconds"} for c in d["checks"]]
    assert strip(a) == strip(b)


def _slab_law(prob, gains, shift=0.0):
    """Valid, badly scaled laws: u = F x + G with |F| = g (1e3 .. 3e4 per state unit) on the
    thin slabs {x in X : -1 + e <= F x + G <= 1 - e} (width ~2/g), stored as pwactl stores
    regions; ``e`` is what the gain makes of the ACCEPT_SLACK that point location adds, so
    |u| <= 1 holds on every accepted state and is nearly active on both faces; ``shift`` is
    added to G afterwards (damage)."""
    from pwactl.geometry.operations import chebyshev_ball
    from pwactl.geometry.tolerances import ACCEPT_SLACK

    ph = prob.phases[0]
    reach = float(Scaling.from_problem(prob).sx.max())
    regs, Fs, Gs = [], [], []
    for g in gains:
        e = 2.0 * g * reach * ACCEPT_SLACK
        for ang in np.linspace(0.2, 2.9, 4):
            F = g * np.array([[np.cos(ang), np.sin(ang)]])
            for G in (-3.0 * g, 0.4, 2.0 * g):
                R = minimal(intersect(ph.X, Polytope(np.vstack([F, -F]),
                                                     [1.0 - e - G, 1.0 - e + G])))
                if chebyshev_ball(R)[1] > 1e-5:
                    regs.append(R)
                    Fs.append(F)
                    Gs.append([G + shift])
    return _law(ph.name, _as_stored(prob, regs), np.ones(len(regs)), F=np.array(Fs),
                G=np.array(Gs))


def test_badly_scaled_law_has_no_false_failures():
    # a fast LP's optimum may lie ~1e-6 outside a region; with gains ~1e4 unnormalised rows
    # would turn that into input violations ~1e-2: verify must confirm before failing
    prob = load_spec(SPEC)
    law = _slab_law(prob, (1e3, 1e4, 3e4))
    assert len(law) >= 20
    rep = verify_objects(prob, {"regulate": law}, {}, checks=["regions", "containment", "inputs"])
    assert rep.passed, rep.table()
    from pwactl.geometry.tolerances import ACCEPT_SLACK

    worst = rep.check("inputs").worst_margin  # nearly active: e / 2 on the accepted set
    assert abs(worst) < 1e-7 + 3e4 * 5 * ACCEPT_SLACK


def test_badly_scaled_law_real_violation_is_confirmed():
    prob = load_spec(SPEC)
    law = _slab_law(prob, (1e3, 1e4, 3e4), shift=0.05)
    rep = verify_objects(prob, {"regulate": law}, {}, checks=["inputs"])
    fails = rep.check("inputs").failures
    assert len(fails) == len(law), rep.table()
    for f in fails:  # witness: in the region, and its input really exceeds the bound
        w = np.array(f.witness)
        assert law.regions[f.region].contains_point(w, 1e-6)
        u = law.F[f.region] @ w + law.G[f.region]
        assert abs(u[0]) > 1.0 + 0.04


def test_solver_failure_is_reported_as_the_checks_failure(deadbeat, monkeypatch):
    from pwactl.errors import SolverError
    from pwactl.verify import decrease

    real = decrease.image_margin
    calls = []

    def flaky(P, M, t, Q, *box):  # the first region's LP fails (regions run in order)
        calls.append(1)
        if len(calls) == 1:
            raise SolverError("HiGHS status 15: Unknown")
        return real(P, M, t, Q, *box)

    prob, laws, layers = deadbeat
    monkeypatch.setattr(decrease, "image_margin", flaky)
    rep = verify_objects(prob, laws, layers, checks=["decrease", "inputs"])
    assert _failed(rep) == {"decrease"}
    f = rep.check("decrease").failures
    assert len(f) == 1 and f[0].region == 0
    assert "solver failure in check 'decrease'" in f[0].message and "region 0" in f[0].message
    assert rep.check("decrease").notes["solver_errors"] == 1


def test_coverage_fast_path_on_own_regions(deadbeat):
    # each layer piece is split into its own two regions: the facet test proves every piece
    prob, laws, layers = deadbeat
    rep = verify_objects(prob, laws, layers, checks=["coverage"])
    cov = rep.check("coverage")
    assert rep.passed and cov.notes.get("facet_test") == 3 and "full_test" not in cov.notes


def test_coverage_full_test_when_own_regions_do_not_partition(deadbeat):
    # relabel one region as belonging to another piece of its layer: the piece's own regions
    # no longer cover it (no facet shortcut); layer 2 then passes through the covered layer-1
    # piece (transitive stage), layer 1 (no lower pieces) needs the full test over all regions
    prob, laws, layers = deadbeat
    law = laws["regulate"]
    for r, stage in ((2, "via_lower_pieces"), (0, "full_test")):
        piece = law.piece.copy()
        piece[r] = 1
        rep = verify_objects(prob, {"regulate": replace(law, piece=piece)}, layers,
                             checks=["coverage"])
        cov = rep.check("coverage")
        assert rep.passed, rep.table()
        assert cov.notes.get("facet_test") == 2 and cov.notes.get(stage) == 1, cov.notes


def test_coverage_damaged_piece_fails_through_full_test(deadbeat):
    # delete a layer-1 region: the shortcut does not apply there, the full test finds the hole
    prob, laws, layers = deadbeat
    law = laws["regulate"]
    keep = [r for r in range(len(law)) if r != 1]
    damaged = _law("regulate", [law.regions[r] for r in keep], law.layer[keep])
    rep = verify_objects(prob, {"regulate": damaged}, layers, checks=["coverage"])
    cov = rep.check("coverage")
    assert _failed(rep) == {"coverage"} and cov.notes.get("facet_test") == 2
    f = cov.failures[0]
    assert f.what == "piece" and f.other == 1
    w = np.array(f.witness)  # independent: the witness is in the piece and outside every set
    assert layers["regulate"].layers[1][0].polytope.contains_point(w)
    assert not prob.phases[0].target.contains_point(w, 0.0)
    assert not any(damaged.regions[r].contains_point(w, 0.0) for r in range(len(damaged))
                   if damaged.layer[r] <= 1)


def test_decrease_union_test_when_successor_names_no_piece(deadbeat):
    # a successor index naming no piece: no shortcut, the (box-filtered) union test decides
    prob, laws, layers = deadbeat
    law = laws["regulate"]
    succ = law.successor.copy()
    succ[law.layer >= 2] = 7
    rep = verify_objects(prob, {"regulate": replace(law, successor=succ)}, layers,
                         checks=["decrease"])
    assert rep.passed, rep.table()
    notes = rep.check("decrease").notes
    assert "via_successor" not in notes and notes.get("via_lower_pieces") == 4  # layers 2, 3
    G = law.G.copy()
    G[4] += 0.5  # a layer-3 region pushed out of every lower region: confirmed failure
    rep = verify_objects(prob, {"regulate": replace(law, successor=succ, G=G)}, layers,
                         checks=["decrease"])
    fails = rep.check("decrease").failures
    assert [f.region for f in fails] == [4]
    x = np.array(fails[0].witness)  # independent: the successor state is outside every set
    md = prob.modes[0]
    xp = md.A @ x + md.B @ (K @ x + G[4])
    assert law.regions[4].contains_point(x, 1e-6)
    assert not prob.phases[0].target.contains_point(xp, 0.0)
    assert not any(law.regions[q].contains_point(xp, 0.0) for q in range(4))
