"""Robust verify (``robust_decrease``): a robust law passes, a nominal-only law fails.

The 2-D problem of tests/test_robust_reach.py with a lazy cost (R = 100: the nominal
law lands its successor on the facet) and two vertex models that differ in the
uncontrolled pole and in the input gain, plus a disturbance |w1| <= 0.2:

    x1+ = x1 + b u + w1,   x2+ = lam x2,   (lam, b) in {(0.5, 1.2), (0.9, 0.8)}

The robust law is built on the robust layers; the damaged one for the same layers with
the uncertainty removed, so it lands the nominal model (lam 0.7, b 1, w 0) only.  Both
law forms (regions, clipped).  The oracle is independent of verify: the law's input
recomputed from the arrays with numpy, states drawn by rejection in each region's box,
each vertex model and each corner of W applied, the successor tested against the stored
piece in the file's units.  The uncertainty is attached by hand (the spec language for
it is not used), so the ``model`` check, which compares it with the stored spec text, is
left out except where its refusal is the point.
"""

import dataclasses
import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

import pwactl
from pwactl.law.region_law import explicit_law
from pwactl.model import Uncertainty
from pwactl.scaling import Scaling
from pwactl.verify import EXACT_CHECKS, verify_objects
from pwactl.verify.scaled import accepted_set

SPEC = '''
[system]
states = ["x1", "x2"]
inputs = ["u"]
sample_time = 1.0
discretization = "discrete"

[modes.lin]
A = [[1, 0], [0, 0.7]]
B = [1, 0]

[constraints]
states = {{ x1 = [-10, 10], x2 = [-10, 10] }}
inputs = {{ u = [-1, 1] }}

[phases.go]
target = ["-1 <= x1 <= 1", "-1 <= x2 <= 1"]

[phases.go.synthesis]
law = "{law}"

[phases.go.cost]
Q = [1, 1]
R = 100

[phases.go.stop]
max_steps = 4
'''

VERTICES = ((0.5, 1.2), (0.9, 0.8))  # (lam, b)
W = 0.2
CHECKS = [name for name, _i, _e in EXACT_CHECKS if name != "model"]


def _robust(problem, w=W):
    models = tuple((np.array([[1.0, 0.0], [0.0, lam]]), np.array([[b], [0.0]]), np.zeros(2))
                   for lam, b in VERTICES)
    unc = Uncertainty(parameters={"lam": (0.5, 0.9), "b": (0.8, 1.2)},
                      disturbance_lo=np.array([-w, 0.0]), disturbance_hi=np.array([w, 0.0]),
                      vertex_models=(models,), gap_lo=np.zeros(2), gap_hi=np.zeros(2))
    return dataclasses.replace(problem, phases=tuple(
        dataclasses.replace(ph, uncertainty=unc) for ph in problem.phases))


@pytest.fixture(scope="module", params=["regions", "clipped"])
def case(request, tmp_path_factory):
    spec = tmp_path_factory.mktemp("rverify") / "robust.toml"
    spec.write_text(SPEC.format(law=request.param))
    nominal = pwactl.load_spec(spec)
    robust = _robust(nominal)
    layers = pwactl.synthesize(robust, workers=1).phases[0]
    return {"law": request.param, "nominal": nominal, "robust": robust, "layers": layers,
            "robust_law": explicit_law(robust, layers),
            "nominal_law": explicit_law(nominal, layers)}


# -- the independent oracle ----------------------------------------------------------------

def _oracle_u(law, r, X):
    """The law's input at the states ``X`` of region ``r`` (numpy, from the arrays)."""
    u = X @ law.F[r][0] + law.G[r][0]
    if law.bounds is None:
        return u
    a, b = int(law.bounds.offsets[r]), int(law.bounds.offsets[r + 1])
    vals = [(X @ law.bounds.F[k] + law.bounds.G[k], law.bounds.side[k]) for k in range(a, b)]
    for v, side in vals:
        u = np.maximum(u, v) if side < 0 else u
    for v, side in vals:
        u = np.minimum(u, v) if side > 0 else u
    return np.clip(u, -1.0, 1.0)  # the input box is the only row of U(x) here


def _states(P, rng, k=2000):
    lo, hi = np.empty(2), np.empty(2)
    for i in range(2):
        e = np.eye(2)[i]
        lo[i] = linprog(e, A_ub=P.A, b_ub=P.b, bounds=[(None, None)] * 2).fun
        hi[i] = -linprog(-e, A_ub=P.A, b_ub=P.b, bounds=[(None, None)] * 2).fun
    X = rng.uniform(lo, hi, size=(k, 2))
    return X[np.all(X @ P.A.T <= P.b, axis=1)]


def _successor(case, law, r):
    j = int(law.layer[r])
    if j == 1:
        return case["robust"].phases[0].target
    return case["layers"].layers[j - 1][int(law.successor[r])].polytope


def _worst_miss(case, law, seed=0, models=None):
    """Largest distance (file units) by which a vertex model (of ``models``, default all)
    plus a corner of W takes a sampled state out of its region's stored successor."""
    rng = np.random.default_rng(seed)
    unc = case["robust"].phases[0].uncertainty
    vertex = unc.vertex_models[0] if models is None else [unc.vertex_models[0][v] for v in models]
    worst = -np.inf
    for r in range(len(law)):
        X = _states(law.regions[r], rng)
        u = _oracle_u(law, r, X)
        S = _successor(case, law, r)
        for (A, B, f), w in itertools.product(vertex,
                                              itertools.product(*zip(unc.w_lo, unc.w_hi))):
            Xp = X @ A.T + np.outer(u, B[:, 0]) + f + np.array(w)
            worst = max(worst, float(np.max(Xp @ S.A.T - S.b)))
    return worst


# -- the tests -----------------------------------------------------------------------------

def test_robust_law_passes_every_vertex_model(case):
    law = case["robust_law"]
    rep = verify_objects(case["robust"], {"go": law}, {"go": case["layers"]}, samples=40,
                         checks=CHECKS + ["closed_loop", "qp"])
    assert rep.passed, rep.table()
    names = [c.name for c in rep.checks]
    assert "robust_decrease" in names and "decrease" not in names
    notes = rep.check("robust_decrease").notes
    assert notes["vertex_models"] == len(VERTICES) * len(law)
    assert notes["via_successor"] == len(law)
    assert _worst_miss(case, law) <= 1e-7  # the oracle agrees: every model, every corner lands


def test_nominal_only_law_fails_with_a_real_witness(case):
    law = case["nominal_law"]
    assert _worst_miss(case, law) > 0.1  # the oracle: the damage is real (W is 0.2 wide)
    rep = verify_objects(case["robust"], {"go": law}, {"go": case["layers"]}, checks=CHECKS)
    assert {c.name for c in rep.failed} == {"robust_decrease"}, rep.table()
    fails = rep.check("robust_decrease").failures
    assert fails
    unc = case["robust"].phases[0].uncertainty
    for f in fails:
        x = np.asarray(f.witness)
        P = accepted_set(Scaling.from_problem(case["robust"]), law.regions[f.region])
        z = Scaling.from_problem(case["robust"]).to_z(x)
        assert np.all(P.A @ z <= P.b + 1e-7)  # a state evaluate accepts in the region
        d = f.detail
        A, B, fv = unc.vertex_models[0][d["vertex_model"]]
        w = np.asarray(d["disturbance"])
        assert np.all((w == unc.w_lo) | (w == unc.w_hi))
        S = _successor(case, law, f.region)
        xp = A @ x + B[:, 0] * _oracle_u(law, f.region, x[None, :])[0] + fv + w
        assert S.A[d["row"]] @ xp - S.b[d["row"]] > 1e-7, f.message
        assert d["violation"] > 1e-7 and f"vertex model {d['vertex_model']}" in f.message


def test_nominal_only_law_fails_the_sampled_closed_loop(case):
    rep = verify_objects(case["robust"], {"go": case["nominal_law"]}, {"go": case["layers"]},
                         samples=40, checks=["closed_loop"])
    assert not rep.check("closed_loop").passed


def test_nominal_phase_keeps_the_nominal_decrease(case):
    rep = verify_objects(case["nominal"], {"go": case["nominal_law"]}, {"go": case["layers"]},
                         checks=CHECKS)
    names = [c.name for c in rep.checks]
    assert "decrease" in names and "robust_decrease" not in names
    assert rep.passed, rep.table()


def test_model_check_compares_the_uncertainty(case):
    rep = verify_objects(case["robust"], {"go": case["robust_law"]}, {"go": case["layers"]},
                         checks=["model"])
    f = rep.check("model").failures
    assert f and "uncertainty" in f[0].message  # the stored spec text compiles to no plant
    rep = verify_objects(case["nominal"], {"go": case["nominal_law"]}, {"go": case["layers"]},
                         checks=["model"])
    assert rep.passed


def test_the_failing_vertex_model_is_named(tmp_path):
    """Without a disturbance the nominal law (lands b = 1 on the facet) still lands the
    vertex model b = 1.2 (it moves further in) but not b = 0.8: verify names model 1."""
    spec = tmp_path / "b.toml"
    spec.write_text(SPEC.format(law="regions"))
    nominal = pwactl.load_spec(spec)
    robust = _robust(nominal, w=0.0)
    layers = pwactl.synthesize(robust, workers=1).phases[0]
    case = {"robust": robust, "layers": layers}
    law = explicit_law(nominal, layers)
    assert _worst_miss(case, law, models=[0]) <= 1e-7 < _worst_miss(case, law, models=[1])
    rep = verify_objects(robust, {"go": law}, {"go": layers}, checks=["robust_decrease"])
    fails = rep.check("robust_decrease").failures
    assert fails and {f.detail["vertex_model"] for f in fails} == {1}
    assert rep.check("robust_decrease").notes["vertex_models"] == len(fails) * 1 + \
        2 * (len(law) - len(fails))  # a failing region proved model 0 before model 1 failed
