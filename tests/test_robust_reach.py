"""Robust pre-sets and the robust law on a 2-D problem whose robust sets are known.

    x1+ = x1 + u + w,   x2+ = lam * x2,   |u| <= 1,  |w| <= 0.2,  lam in [0.5, 0.9]
    target |x1| <= 1, |x2| <= 1;  X: |x1| <= 10, |x2| <= 10

One input must steer both vertex models (lam = 0.5 and 0.9) for every w, so
K_j = {|x1| <= 1 + 0.8 j, |x2| <= min(10, 0.9^-j)} (the nominal lam = 0.7 would
give 1 + j and 0.7^-j).  The model is attached by hand (``Phase.uncertainty``)
and, separately, written in the spec language (``[uncertainty]``).  The brute-force check: at sampled states of
every piece one LP in u (all vertex models, all disturbance vertices, the
successor's rows) must be feasible.
"""

import dataclasses
import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

import pwactl
from pwactl.model import Uncertainty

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
states = { x1 = [-10, 10], x2 = [-10, 10] }
inputs = { u = [-1, 1] }

[phases.go]
target = ["-1 <= x1 <= 1", "-1 <= x2 <= 1"]

[phases.go.synthesis]
law = "clipped"

[phases.go.cost]
Q = [1, 1]
R = 0.1

[phases.go.stop]
max_steps = 6
'''

LAMBDAS = (0.5, 0.9)
W = 0.2


def _robust(problem):
    models = tuple((np.array([[1.0, 0.0], [0.0, lam]]), np.array([[1.0], [0.0]]), np.zeros(2))
                   for lam in LAMBDAS)
    unc = Uncertainty(parameters={"lam": LAMBDAS}, disturbance_lo=np.array([-W, 0.0]),
                      disturbance_hi=np.array([W, 0.0]), vertex_models=(models,),
                      gap_lo=np.zeros(2), gap_hi=np.zeros(2))
    return dataclasses.replace(problem, phases=tuple(
        dataclasses.replace(ph, uncertainty=unc) for ph in problem.phases))


#: the same uncertainty in the spec language (``lam`` enters A affinely: no ZOH gap)
SPEC_UNCERTAIN = SPEC.replace('A = [[1, 0], [0, 0.7]]', 'A = [[1, 0], [0, "lam"]]').replace(
    "[system]", "[parameters]\nlam = 0.7\n\n[uncertainty]\n"
    "parameters = { lam = [0.5, 0.9] }\ndisturbance = { x1 = [-0.2, 0.2] }\n\n[system]")


@pytest.fixture(scope="module", params=["hand-built", "spec"])
def robust_result(request, tmp_path_factory):
    spec = tmp_path_factory.mktemp("robust") / "robust.toml"
    if request.param == "spec":
        spec.write_text(SPEC_UNCERTAIN)
        problem = pwactl.load_spec(spec)
        unc = problem.phases[0].uncertainty
        assert np.all(unc.gap_lo == 0) and np.all(unc.gap_hi == 0)
        assert len(unc.vertex_models[0]) == 2
    else:
        spec.write_text(SPEC)
        problem = _robust(pwactl.load_spec(spec))
    return problem, pwactl.synthesize(problem, workers=1)


def _union_contains(layers, j_max, X):
    inside = np.zeros(len(X), dtype=bool)
    for layer in layers.layers[:j_max + 1]:
        for pc in layer:
            inside |= np.all(X @ pc.polytope.A.T <= pc.polytope.b + 1e-9, axis=1)
    return inside


def test_robust_sets_are_the_known_ones(robust_result):
    problem, res = robust_result
    layers = res.phases[0]
    rng = np.random.default_rng(0)
    X = rng.uniform(-10, 10, size=(20000, 2))
    for j in range(1, len(layers.layers)):
        known = (np.abs(X[:, 0]) <= 1 + 0.8 * j) & (np.abs(X[:, 1]) <= min(10, 0.9 ** -j))
        got = _union_contains(layers, j, X)
        # away from the known set's boundary (round-off, the synthesis' tolerances)
        near = ((np.abs(np.abs(X[:, 0]) - (1 + 0.8 * j)) < 1e-6)
                | (np.abs(np.abs(X[:, 1]) - min(10, 0.9 ** -j)) < 1e-6))
        assert np.array_equal(got[~near], known[~near]), j


def _one_input_for_all(problem, x, successor):
    """Brute force: an LP in u with every vertex model and every disturbance vertex."""
    unc = problem.phases[0].uncertainty
    rows, rhs = [], []
    corners = itertools.product(*zip(unc.w_lo, unc.w_hi))
    for (A, B, f), w in itertools.product(unc.vertex_models[0], list(corners)):
        rows.append(successor.A @ B.reshape(2, 1))
        rhs.append(successor.b - successor.A @ (A @ x + f + np.array(w)))
    res = linprog(np.zeros(1), A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
                  bounds=[(-1, 1)], method="highs")
    assert res.status in (0, 2), res.message
    return res.status == 0


def test_every_piece_steers_every_model(robust_result):
    problem, res = robust_result
    layers = res.phases[0]
    rng = np.random.default_rng(1)
    for j in range(1, len(layers.layers)):
        for pc in layers.layers[j]:
            P = pc.polytope
            lo, hi = np.full(2, -10.0), np.full(2, 10.0)
            X = rng.uniform(lo, hi, size=(4000, 2))
            X = X[np.all(X @ P.A.T <= P.b, axis=1)][:40]
            succ = layers.layers[j - 1][pc.successor].polytope
            for x in X:
                assert _one_input_for_all(problem, x, succ), (j, x)


def test_nominal_model_reaches_further(robust_result, tmp_path):
    spec = tmp_path / "nominal.toml"
    spec.write_text(SPEC)
    nominal = pwactl.synthesize(pwactl.load_spec(spec), workers=1).phases[0]
    robust = robust_result[1].phases[0]
    x = np.array([[1 + 0.95 * 1.0 + 0.5 * 0.8, 0.0]])  # 2.4: in K_2 nominally, K_2 robust: 2.6
    assert _union_contains(nominal, 2, x)[0] and _union_contains(robust, 2, x)[0]
    x = np.array([[2.9, 0.0]])  # nominal K_2 (|x1| <= 3), not robust K_2 (2.6)
    assert _union_contains(nominal, 2, x)[0] and not _union_contains(robust, 2, x)[0]


def test_robust_law_lands_every_model(robust_result):
    from pwactl.law.region_law import explicit_law
    from pwactl.law.table import law_inputs

    problem, res = robust_result
    layers = res.phases[0]
    law = explicit_law(problem, layers)
    unc = problem.phases[0].uncertainty
    rng = np.random.default_rng(2)
    for r in range(len(law)):
        P = law.regions[r]
        X = rng.uniform(-10, 10, size=(4000, 2))
        X = X[np.all(X @ P.A.T <= P.b, axis=1)][:30]
        if not len(X):
            continue
        u = np.clip(law_inputs(law, np.full(len(X), r), X), -1, 1)
        succ = layers.layers[int(law.layer[r]) - 1][int(law.successor[r])].polytope
        for (A, B, f) in unc.vertex_models[0]:
            for w in itertools.product(*zip(unc.w_lo, unc.w_hi)):
                Xp = X @ A.T + u @ B.reshape(2, 1).T + f + np.array(w)
                assert np.all(Xp @ succ.A.T <= succ.b + 1e-7)


def test_cli_verify_proves_robust_and_catches_a_nominal_law(tmp_path, runner):
    """``pwactl synth`` + ``pwactl verify`` of the spec-language problem; then the same file
    with the law replaced by the nominal model's law of the same pieces must fail."""
    import h5py

    from pwactl.cli import main
    from pwactl.law.region_law import explicit_law

    spec = tmp_path / "robust.toml"
    # a lazy input (R = 100): the nominal law stops right at its successor's facet, which a
    # vertex model or the disturbance then crosses
    spec.write_text(SPEC_UNCERTAIN.replace("R = 0.1", "R = 100"))
    out = tmp_path / "robust.h5"
    assert runner.invoke(main, ["synth", str(spec), "-o", str(out), "--workers", "1"]).exit_code == 0
    res = runner.invoke(main, ["verify", str(out), "--json", str(tmp_path / "v.json")])
    assert res.exit_code == 0, res.output
    assert "robust_decrease" in res.output
    ctrl = pwactl.load(out)
    nominal = dataclasses.replace(ctrl.problem, phases=tuple(
        dataclasses.replace(ph, uncertainty=None) for ph in ctrl.problem.phases))
    law = explicit_law(nominal, ctrl.layers["go"])
    assert len(law) == len(ctrl.laws["go"])  # clipped: one region per piece either way
    with h5py.File(out, "r+") as h:
        g = h["phases/000/law"]
        for key, value in (("F", law.F), ("G", law.G), ("bound_F", law.bounds.F),
                           ("bound_G", law.bounds.G), ("bound_side", law.bounds.side),
                           ("bound_offsets", law.bounds.offsets)):
            dtype = g[key].dtype
            del g[key]
            g.create_dataset(key, data=np.asarray(value, dtype=dtype))
    res = runner.invoke(main, ["verify", str(out)])
    assert res.exit_code == 1, res.output
    assert "robust_decrease" in res.output and "FAIL" in res.output.upper()
