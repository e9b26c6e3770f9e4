"""pwactl verify raises no false alarm on valid results built from small specs in
tests/specs: a law whose input saturates (its gain row is round-off there), and a
result whose target no state reaches (empty law, volume 0)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import HalfspaceIntersection

import pwactl
from pwactl.geometry.operations import chebyshev_ball
from pwactl.geometry.tolerances import VERIFY_TOL
from pwactl.verify import verify_objects

SPECS = Path(__file__).parent / "specs"


def _result(spec):
    from pwactl.law.region_law import explicit_law
    from pwactl.reach import synthesize

    prob = pwactl.load_spec(SPECS / spec)
    res = synthesize(prob, workers=1, progress=False)
    laws = {ph.phase: explicit_law(prob, ph) for ph in res.phases}
    return prob, laws, {ph.phase: ph for ph in res.phases}


def _vertices(P):
    """Vertices of a bounded 2-D region by qhull (independent of pwactl's LPs)."""
    c, _r = chebyshev_ball(P)
    return HalfspaceIntersection(np.hstack([P.A, -P.b[:, None]]), c).intersections


def test_saturated_input_with_round_off_gain_is_not_a_violation():
    prob, laws, layers = _result("verify_saturating.toml")
    law = laws["regulate"]
    F, G = np.array(law.F), np.array(law.G)
    sat = np.flatnonzero((np.abs(F).max(axis=(1, 2)) < 1e-12) & (np.abs(np.abs(G[:, 0]) - 1) < 1e-12))
    assert sat.size >= 6  # the spec saturates the input on many regions
    # the round-off an mp-QP leaves in a saturated region's gain (the issue saw ~1e-11):
    # u = +-1 + 1e-11 (p - v); true violation of |u| <= 1 about 1e-10 at most
    F[sat] = 1e-11 * np.array([[1.0, -1.0]])
    G[sat] = np.sign(G[sat])
    rounded = replace(law, F=F, G=G)
    # independent oracle: u at every vertex of every region (an affine u is extreme there);
    # U = [-1, 1] is its own scaled unit (half-range 1)
    slack = min(float(np.min(1.0 - np.abs(_vertices(P) @ F[r].T + G[r])))
                for r, P in enumerate(rounded.regions))
    assert -1e-9 < slack < 0  # violated, by round-off only
    rep = verify_objects(prob, {"regulate": rounded}, layers,
                         checks=["regions", "containment", "inputs", "decrease"])
    assert rep.passed, rep.table()
    # the margin is the oracle's slack to the fast LP's accuracy, which VERIFY_TOL absorbs
    # (a normalised row made it an O(1) "distance": 1.24 in the issue)
    worst = rep.check("inputs").worst_margin
    assert abs(worst - slack) <= VERIFY_TOL, (worst, slack)


def test_real_input_violation_is_measured_in_scaled_input_units():
    # the same law with one saturated region's input 2e-3 beyond its bound: a failure whose
    # size is the violation itself (input half-range 1), not a normalised-row distance
    prob, laws, layers = _result("verify_saturating.toml")
    law = laws["regulate"]
    F, G = np.array(law.F), np.array(law.G)
    r = int(np.flatnonzero((np.abs(F).max(axis=(1, 2)) < 1e-12) & (np.abs(G[:, 0]) > 0.5))[0])
    F[r] = 1e-11 * np.array([[1.0, -1.0]])
    G[r] = np.sign(G[r]) * (1.0 + 2e-3)
    rep = verify_objects(prob, {"regulate": replace(law, F=F, G=G)}, layers, checks=["inputs"])
    fails = rep.check("inputs").failures
    assert [f.region for f in fails] == [r]
    assert abs(rep.check("inputs").worst_margin + 2e-3) < 1e-9


def test_unreachable_target_volume_agrees():
    prob, laws, layers = _result("verify_unreachable.toml")
    ph = layers["reach"]
    # independent oracle: no state of X reaches the target under any input, so the layers
    # beyond the target are empty (a grid over X x U, every successor outside [-5, -4])
    x, u = np.meshgrid(np.linspace(-5, 5, 401), np.linspace(-1, 1, 41))
    assert np.all(0.5 * x + 2 + 0.1 * u > -4)
    assert len(laws["reach"]) == 0 and all(len(L) == 0 for L in ph.layers[1:])
    assert ph.diagnostics[-1].volume_fraction == 0.0
    rep = verify_objects(prob, laws, layers)
    assert rep.passed, rep.table()
    vol = rep.check("volume")
    assert vol.checked == 1 and vol.notes["estimated"] == 0.0


def test_volume_claim_counts_the_layers_not_the_target():
    # a claim of the target's own share of X (0.1) on the unreachable result is wrong under
    # the one definition (pieces of layers >= 1) and must fail
    prob, laws, layers = _result("verify_unreachable.toml")
    ph = layers["reach"]
    rows = ph.diagnostics[:-1] + (replace(ph.diagnostics[-1], volume_fraction=0.1),)
    rep = verify_objects(prob, laws, {"reach": replace(ph, diagnostics=rows)}, checks=["volume"])
    assert not rep.passed and "re-estimated 0.0000" in rep.check("volume").failures[0].message
