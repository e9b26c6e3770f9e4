"""The compiled uncertain model against independent oracles.

Vertex models against the matrix exponential of hand-written continuous models; the ZOH
gap bound against brute-force sampling of the parameter box and (x, u), with the distance
of each sampled successor to the vertex hull found by an LP (scipy HiGHS); the result
file round trip.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import linprog

import pwactl
from pwactl.store import read_result
from pwactl.uncertainty import (CONVERGED_REL, MIN_POINTS_PER_AXIS, box_vertices,
                                multilinear_weights)

ROOT = Path(__file__).resolve().parent.parent
TOY = ROOT / "tests" / "specs" / "uncert_toy.toml"
PT_UNCERTAINTY = ('[uncertainty]\nparameters = { k = ["0.8*k", "1.2*k"], '
                  'J_l = ["0.8*J_l", "1.2*J_l"] }\n\n')


@pytest.fixture(scope="module")
def powertrain(tmp_path_factory):
    text = (ROOT / "specs" / "powertrain.toml").read_text()
    p = tmp_path_factory.mktemp("pt") / "powertrain_uncertain.toml"
    p.write_text(text.replace("[system]\n", PT_UNCERTAINTY + "[system]\n", 1))
    return pwactl.load_spec(p)


def powertrain_continuous(mode, k, J_l):
    """The paper's (18)-(25) written out here, independently of the spec."""
    J_m, b_m, b_l, i, alpha, tau, T_l = 0.3, 0.0, 5.6, 12.0, 0.03, 0.1, 0.0
    kk = 0.0 if mode == "bl" else k
    A = np.array([[-b_m / J_m, 0, -kk / (J_m * i), 1 / J_m], [0, -b_l / J_l, kk / J_l, 0],
                  [1 / i, -1, 0, 0], [0, 0, 0, -1 / tau]])
    B = np.array([[0], [0], [0], [1 / tau]])
    sign = {"co-": -1.0, "bl": 0.0, "co+": 1.0}[mode]
    f = np.array([sign * k * alpha / (J_m * i), (-sign * k * alpha - T_l) / J_l, 0, 0])
    return A, B, f


def toy_continuous(mode, mass, k):
    c, push = 0.5, 0.2
    kk = k if mode == "soft" else 3 * k
    A = np.array([[0, 1], [-kk / mass, -c / mass]])
    B = np.array([[0], [1 / mass]])
    f = np.array([0, 0 if mode == "soft" else push / mass])
    return A, B, f


def expm_discrete(A, B, f, Ts):
    """ZOH by the exponential of the augmented matrix, computed here."""
    n, m = B.shape
    M = np.zeros((n + m + 1, n + m + 1))
    M[:n, :n], M[:n, n:n + m], M[:n, -1] = A, B, f
    E = expm(M * Ts)
    return np.hstack([E[:n, :n], E[:n, n:n + m], E[:n, -1:]])


def test_weights_are_convex_and_interpolate():
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 1, (50, 3))
    lam = multilinear_weights(t)
    corners = box_vertices(np.zeros(3), np.ones(3))
    assert np.all(lam >= 0) and np.allclose(lam.sum(axis=1), 1.0)
    assert np.allclose(lam @ corners, t)
    assert np.allclose(multilinear_weights(corners), np.eye(8))


@pytest.mark.parametrize("which", ["powertrain", "toy"])
def test_vertex_models_match_the_matrix_exponential(which, powertrain):
    pb = powertrain if which == "powertrain" else pwactl.load_spec(TOY)
    ph = pb.phases[0]
    unc = ph.uncertainty
    names = list(unc.parameters)
    corners = box_vertices([unc.parameters[k][0] for k in names],
                           [unc.parameters[k][1] for k in names])
    model = powertrain_continuous if which == "powertrain" else toy_continuous
    for md, models in zip(pb.modes, unc.vertex_models):
        assert len(models) == len(corners)
        for (A, B, f), corner in zip(models, corners):
            values = dict(zip(names, corner))
            args = (values["k"], values["J_l"]) if which == "powertrain" else \
                (values["mass"], values["k"])
            ref = expm_discrete(*model(md.name, *args), pb.Ts)
            got = np.hstack([A, B, f[:, None]])
            assert np.allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def joint_box(ph, md, n):
    """Bounding box of (x, u) over the phase's constraints and the mode's domain (HiGHS)."""
    m = ph.constraints.dim - n
    A = np.vstack([ph.constraints.A, np.hstack([md.domain.A, np.zeros((md.domain.n_rows, m))])])
    b = np.concatenate([ph.constraints.b, md.domain.b])
    lo, hi = np.zeros(n + m), np.zeros(n + m)
    for j in range(n + m):
        c = np.zeros(n + m)
        c[j] = 1.0
        r1 = linprog(c, A_ub=A, b_ub=b, bounds=(None, None), method="highs")
        r2 = linprog(-c, A_ub=A, b_ub=b, bounds=(None, None), method="highs")
        assert r1.status == 0 and r2.status == 0
        lo[j], hi[j] = r1.fun, -r2.fun
    return lo, hi


def hull_distance(true_next, vertex_next, gap_lo, gap_hi, tol):
    """Smallest s with ``true_next - sum_v lam_v vertex_next[v]`` in ``s * [gap_lo, gap_hi]``
    (+- tol), lam in the simplex; and per component the smallest |residual| over lam."""
    V, n = vertex_next.shape
    # variables (lam_1..lam_V, s); residual r = true - lam @ vertex_next
    A_ub = np.vstack([np.hstack([-vertex_next.T, -gap_hi[:, None]]),     # r <= s gap_hi + tol
                      np.hstack([vertex_next.T, gap_lo[:, None]])])      # r >= s gap_lo - tol
    b_ub = np.concatenate([tol - true_next, tol + true_next])
    A_eq = np.hstack([np.ones((1, V)), np.zeros((1, 1))])
    res = linprog(np.r_[np.zeros(V), 1.0], A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0],
                  bounds=[(0, None)] * V + [(0, None)], method="highs")
    assert res.status == 0, res.message
    per = np.zeros(n)
    for i in range(n):  # min t s.t. |true_i - lam @ vertex_next[:, i]| <= t
        A1 = np.vstack([np.r_[-vertex_next[:, i], -1.0], np.r_[vertex_next[:, i], -1.0]])
        r = linprog(np.r_[np.zeros(V), 1.0], A_ub=A1, b_ub=[-true_next[i], true_next[i]],
                    A_eq=A_eq, b_eq=[1.0], bounds=[(0, None)] * (V + 1), method="highs")
        assert r.status == 0, r.message
        per[i] = r.fun
    return res.fun, per


def sampled_gap(pb, ph, continuous, names, samples, seed):
    """Brute force over p (uniform and on the box's edges) and (x, u) (corners and uniform
    in the mode's box): the largest hull-distance ratio and per-state distance."""
    rng = np.random.default_rng(seed)
    unc = ph.uncertainty
    lo = np.array([unc.parameters[k][0] for k in names])
    hi = np.array([unc.parameters[k][1] for k in names])
    n = pb.n
    worst, per_state = 0.0, np.zeros(n)
    for mi, md in enumerate(pb.modes):
        if md.name not in ph.modes:
            continue
        z_lo, z_hi = joint_box(ph, md, n)
        stacks = np.array([np.hstack([A, B, f[:, None]]) for A, B, f in unc.vertex_models[mi]])
        for s in range(samples):
            t = rng.uniform(0, 1, len(names))
            if s % 2:
                t[rng.integers(len(names))] = rng.integers(2)  # on an edge of the box
            p = lo + t * (hi - lo)
            pick = rng.integers(2, size=z_lo.size).astype(bool)
            z = np.where(pick, z_lo, z_hi) if s % 3 else rng.uniform(z_lo, z_hi)
            zz = np.r_[z, 1.0]
            true_next = expm_discrete(*continuous(md.name, *p), pb.Ts) @ zz
            vertex_next = stacks @ zz
            tol = 1e-12 * (np.abs(stacks).max(axis=0) @ np.abs(zz)) + 1e-15
            ratio, per = hull_distance(true_next, vertex_next, unc.gap_lo, unc.gap_hi, tol)
            worst = max(worst, ratio)
            per_state = np.maximum(per_state, per)
    return worst, per_state


def test_powertrain_gap_bound_holds_by_sampling(powertrain):
    names = ["k", "J_l"]
    outside = 0.0
    for ph in powertrain.phases:
        unc = ph.uncertainty
        assert list(unc.parameters) == names
        worst, per_state = sampled_gap(powertrain, ph, powertrain_continuous, names, 60, seed=1)
        assert worst <= 1.0 + 1e-9, (ph.name, worst)
        bound = np.maximum(unc.gap_hi, -unc.gap_lo)
        assert np.all(per_state <= bound * (1 + 1e-9) + 1e-14)
        outside = max(outside, worst)
    # not vacuous: some sampled successors lie outside the vertex hull (the gap is needed)
    assert outside > 0.01


def test_toy_gap_bound_holds_by_sampling():
    pb = pwactl.load_spec(TOY)
    for ph in pb.phases:
        names = list(ph.uncertainty.parameters)

        def model(mode, *p, names=names):
            values = {"mass": 1.0, "k": 2.0, **dict(zip(names, p))}
            return toy_continuous(mode, values["mass"], values["k"])

        worst, per_state = sampled_gap(pb, ph, model, names, 80, seed=2)
        assert worst <= 1.0 + 1e-9, (ph.name, worst)
        assert worst > 1e-3  # the vertex hull alone misses the true successors


def test_gap_levels_converge(powertrain):
    for ph in powertrain.phases:
        levels = ph.uncertainty.gap_levels
        assert levels[-1][0] >= MIN_POINTS_PER_AXIS
        (_, lo1, hi1), (_, lo2, hi2) = levels[-2], levels[-1]
        size = np.maximum(hi2, -lo2)
        assert np.all(np.abs(hi2 - hi1) <= CONVERGED_REL * size + 1e-12)
        assert np.all(np.abs(lo2 - lo1) <= CONVERGED_REL * size + 1e-12)
        assert np.all(ph.uncertainty.gap_hi >= hi2) and np.all(ph.uncertainty.gap_lo <= lo2)


DISCRETE = '''
[parameters]
a = 0.9
b = 0.5
[system]
states = ["x1", "x2"]
inputs = ["u"]
sample_time = 0.1
discretization = "discrete"
[modes.only]
A = [["a", 0.1], [0, "{entry}"]]
B = [0, "b"]
[constraints]
states = {{ x1 = [-2, 2], x2 = [-2, 2] }}
inputs = {{ u = [-1, 1] }}
[uncertainty]
parameters = {{ a = [0.8, 1.0], b = [0.4, 0.6] }}
[phases.go]
target = ["-0.5 <= x1 <= 0.5", "-0.5 <= x2 <= 0.5"]
[phases.go.cost]
Q = [1, 1]
R = 1
[phases.go.stop]
max_steps = 2
'''


def test_discrete_multilinear_model_has_no_gap(tmp_path):
    p = tmp_path / "d.toml"
    p.write_text(DISCRETE.format(entry="a*b"))  # multilinear in (a, b): the hull is exact
    unc = pwactl.load_spec(p).phases[0].uncertainty
    assert not np.any(unc.gap_lo) and not np.any(unc.gap_hi) and unc.gap_levels == ()


def test_discrete_nonlinear_model_has_a_sound_gap(tmp_path):
    p = tmp_path / "d.toml"
    p.write_text(DISCRETE.format(entry="0.5/a"))
    pb = pwactl.load_spec(p)
    unc = pb.phases[0].uncertainty
    assert unc.gap_hi[1] > 1e-3 and unc.gap_lo[1] < -1e-3
    assert abs(unc.gap_hi[0]) < 1e-12 and abs(unc.gap_lo[0]) < 1e-12  # row 0 is exact
    stacks = np.array([np.hstack([A, B, f[:, None]]) for A, B, f in unc.vertex_models[0]])
    rng = np.random.default_rng(3)
    for _ in range(100):
        a, b = rng.uniform(0.8, 1.0), rng.uniform(0.4, 0.6)
        zz = np.r_[rng.choice([-2.0, 2.0], 2), rng.choice([-1.0, 1.0]), 1.0]
        true_next = np.array([[a, 0.1, 0, 0], [0, 0.5 / a, b, 0]]) @ zz
        ratio, _ = hull_distance(true_next, stacks @ zz, unc.gap_lo, unc.gap_hi, 1e-12)
        assert ratio <= 1 + 1e-9


def write_toy(spec, out):
    """One synthesis step of ``spec`` written without a law (the store is under test)."""
    from pwactl.store import write_result

    problem = pwactl.load_spec(spec)
    write_result(out, pwactl.synthesize(problem, max_steps=1, workers=1), {})


def test_result_file_round_trip(tmp_path):
    write_toy(TOY, tmp_path / "toy.h5")
    back = read_result(tmp_path / "toy.h5").problem
    pb = pwactl.load_spec(TOY)
    for a, b in zip(pb.phases, back.phases):
        ua, ub = a.uncertainty, b.uncertainty
        assert ua.parameters == ub.parameters
        for key in ("disturbance_lo", "disturbance_hi", "gap_lo", "gap_hi", "w_lo", "w_hi"):
            assert np.array_equal(getattr(ua, key), getattr(ub, key))
        for ma, mb in zip(ua.vertex_models, ub.vertex_models):
            assert len(ma) == len(mb)
            for xa, xb in zip(ma, mb):
                assert all(np.array_equal(p, q) for p, q in zip(xa, xb))
        assert [g for g, _, _ in ua.gap_levels] == [g for g, _, _ in ub.gap_levels]
        assert all(np.array_equal(la[2], lb[2]) for la, lb in zip(ua.gap_levels, ub.gap_levels))


def test_nominal_file_has_no_uncertainty_group(tmp_path):
    import h5py

    text = TOY.read_text()
    for table in ("[uncertainty]\n", "[phases.hold.uncertainty]\n"):  # drop the tables
        start = text.index(table)
        text = text[:start] + text[text.index("\n\n", start) + 2:]
    assert "uncertainty" not in text.split("# ", 2)[-1].split("\n", 1)[1]
    p = tmp_path / "n.toml"
    p.write_text(text)
    write_toy(p, tmp_path / "n.h5")
    with h5py.File(tmp_path / "n.h5", "r") as h:
        assert h.attrs["schema_version"] == b"2.1"
        assert all("uncertainty" not in h["model/phases"][k] for k in h["model/phases"])
    assert all(ph.uncertainty is None for ph in read_result(tmp_path / "n.h5").problem.phases)


def test_discrete_exactness_is_not_fooled_by_the_grid(tmp_path):
    """An entry that vanishes at every point of the dyadic grids but not between them."""
    p = tmp_path / "d.toml"
    p.write_text(DISCRETE.format(entry="0.5 + 0.01*sin(pi*(a - 0.8)/0.05)"))
    unc = pwactl.load_spec(p).phases[0].uncertainty
    assert unc.gap_hi[1] > 0 or unc.gap_lo[1] < 0
