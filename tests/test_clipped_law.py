"""The clipped law (``law = "clipped"``): against a direct QP solve and the region law.

The oracle is the one-step QP of each sampled state solved by cvxpy (Clarabel) from the
compiled model alone: mode dynamics, the successor piece, the phase's constraints and
cost, in the user's units; it shares no code with the law.
"""

from pathlib import Path

import cvxpy as cp
import h5py
import numpy as np
import pytest

import pwactl
from pwactl.cli import main
from pwactl.errors import SpecError

ROOT = Path(__file__).resolve().parent.parent


def _clipped_spec(tmp_path, spec, phase, extra=""):
    """``specs/<spec>.toml`` with ``law = "clipped"`` (and ``extra`` lines) in the
    synthesis table of ``phase``."""
    text = (ROOT / "specs" / f"{spec}.toml").read_text()
    head = f"[phases.{phase}.cost]"
    assert head in text
    text = text.replace(head, f'[phases.{phase}.synthesis]\nlaw = "clipped"\n{extra}\n{head}', 1)
    path = tmp_path / f"{spec}_clipped.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def sincos_pair(tmp_path_factory):
    """Results of pwa_sincos with the region law and with the clipped law."""
    tmp = tmp_path_factory.mktemp("clipped")
    regions, clipped = tmp / "regions.h5", tmp / "clipped.h5"
    pwactl.build(ROOT / "specs" / "pwa_sincos.toml", regions)
    pwactl.build(_clipped_spec(tmp, "pwa_sincos", "steer"), clipped)
    return pwactl.load(regions), pwactl.load(clipped)


def _qp_input(problem, phase, layers, x, layer, piece):
    """The one-step QP's optimal input at ``x`` for the piece ``piece`` of ``layer``."""
    pc = layers.layers[layer][piece]
    succ = layers.layers[layer - 1][pc.successor].polytope
    md = problem.modes[pc.mode]
    n, m = problem.n, problem.m
    u = cp.Variable(m)
    xp = md.A @ x + md.B.reshape(n, m) @ u + md.f.reshape(n)
    C = phase.constraints
    cons = [succ.A @ xp <= succ.b, C.A[:, :n] @ x + C.A[:, n:] @ u <= C.b]
    d, du = xp - phase.cost.x_ref, u - phase.cost.u_ref
    cost = cp.quad_form(d, cp.psd_wrap(phase.cost.P)) + cp.quad_form(du, cp.psd_wrap(phase.cost.R))
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == cp.OPTIMAL, prob.status
    return np.asarray(u.value).reshape(m)


def _states_in(ctrl, name, count, seed):
    """``count`` states of the phase's K_N outside its target (rejection sampling in X)."""
    sc = ctrl.scaling
    rng = np.random.default_rng(seed)
    got = []
    while sum(len(g) for g in got) < count:
        X = sc.cx + sc.sx * rng.uniform(-1, 1, size=(20000, len(sc.cx)))
        ev = ctrl.evaluate(X, phase=name)
        got.append(X[ev.layer >= 1])
    return np.concatenate(got)[:count]


def test_one_region_per_piece(sincos_pair):
    regions, clipped = sincos_pair
    law, layers = clipped.laws["steer"], clipped.layers["steer"]
    pieces = [(j, p) for j in range(1, len(layers.layers)) for p in range(len(layers.layers[j]))]
    assert len(law) == len(pieces) < len(regions.laws["steer"])
    assert list(zip(law.layer, law.piece)) == pieces
    assert law.bounds is not None and regions.laws["steer"].bounds is None
    assert np.all(np.isin(law.bounds.side, (-1, 1)))


def test_input_is_the_qp_optimum(sincos_pair):
    _, ctrl = sincos_pair
    phase, layers = ctrl.problem.phase("steer"), ctrl.layers["steer"]
    law = ctrl.laws["steer"]
    X = _states_in(ctrl, "steer", 150, seed=3)
    ev = ctrl.evaluate(X, phase="steer")
    for x, r, u in zip(X, ev.region, ev.u):
        ref = _qp_input(ctrl.problem, phase, layers, x, int(law.layer[r]), int(law.piece[r]))
        assert np.allclose(u, ref, atol=1e-5 * (1 + np.abs(ref).max())), (x, u, ref)


def test_same_layers_and_inputs_as_the_region_law(sincos_pair):
    regions, clipped = sincos_pair
    a, b = regions.layers["steer"], clipped.layers["steer"]
    assert len(a.layers) == len(b.layers)
    for la, lb in zip(a.layers, b.layers):
        assert len(la) == len(lb)
        for pa, pb in zip(la, lb):
            assert np.array_equal(pa.polytope.A, pb.polytope.A)
            assert np.array_equal(pa.polytope.b, pb.polytope.b)
    X = _states_in(regions, "steer", 20000, seed=5)
    ea, eb = regions.evaluate(X, phase="steer"), clipped.evaluate(X, phase="steer")
    assert np.array_equal(ea.layer, eb.layer)
    assert np.allclose(ea.u, eb.u, atol=1e-6)


def test_inputs_respect_bounds_and_land_in_the_successor(sincos_pair):
    _, ctrl = sincos_pair
    problem, layers, law = ctrl.problem, ctrl.layers["steer"], ctrl.laws["steer"]
    phase = problem.phase("steer")
    X = _states_in(ctrl, "steer", 3000, seed=7)
    ev = ctrl.evaluate(X, phase="steer")
    U = phase.U
    assert np.all(U.A @ ev.u.T <= U.b[:, None] + 1e-9)
    sc = ctrl.scaling
    for x, r, u in zip(X, ev.region, ev.u):
        pc = layers.layers[int(law.layer[r])][int(law.piece[r])]
        md = problem.modes[pc.mode]
        xp = md.A @ x + md.B @ u + md.f
        S = sc.state_set(layers.layers[int(law.layer[r]) - 1][pc.successor].polytope)
        assert np.max(S.A @ sc.to_z(xp) - S.b) <= 1e-7


def test_bounds_survive_the_file(sincos_pair, tmp_path):
    _, ctrl = sincos_pair
    bd = ctrl.laws["steer"].bounds
    assert bd.offsets[0] == 0 and bd.offsets[-1] == len(bd.side) == bd.F.shape[0]
    assert ctrl.problem.phase("steer").synthesis.law == "clipped"


def test_damaged_bounds_refused(sincos_pair, tmp_path):
    from pwactl.errors import ResultFileError

    src = tmp_path / "c.h5"
    pwactl.build(_clipped_spec(tmp_path, "double_integrator", "regulate"), src)
    with h5py.File(src, "r+") as h:
        off = h["phases/000/law/bound_offsets"]
        bad = off[()]
        bad[-1] += 3
        off[...] = bad
    with pytest.raises(ResultFileError):
        pwactl.load(src)


def test_clipped_needs_one_input(tmp_path):
    spec = tmp_path / "two.toml"
    spec.write_text('''
[system]
states = ["x1", "x2"]
inputs = ["u1", "u2"]
sample_time = 1.0
discretization = "discrete"
[modes.m]
A = [[1, 0], [0, 1]]
B = [[1, 0], [0, 1]]
[constraints]
states = { x1 = [-5, 5], x2 = [-5, 5] }
inputs = { u1 = [-1, 1], u2 = [-1, 1] }
[phases.p]
target = ["-1 <= x1 <= 1", "-1 <= x2 <= 1"]
[phases.p.synthesis]
law = "clipped"
[phases.p.cost]
Q = [1, 1]
R = [1, 1]
[phases.p.stop]
max_steps = 3
''')
    with pytest.raises(SpecError) as exc:
        pwactl.load_spec(spec)
    assert exc.value.key == "phases.p.synthesis.law" and "one input" in exc.value.message


def test_unknown_law_form_is_exit_2(tmp_path, runner):
    text = _clipped_spec(tmp_path, "double_integrator", "regulate").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('law = "clipped"', 'law = "critical"'))
    res = runner.invoke(main, ["synth", str(bad), "-o", str(tmp_path / "o.h5")])
    assert res.exit_code == 2
    assert "phases.regulate.synthesis.law" in res.output and "'clipped'" in res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "o.h5").exists()


def _clip_all(Z, gain, coefs, consts, sides):
    """``min(max(w_u, lower), upper)`` at the states ``Z`` (the law's clip, written out)."""
    w = Z @ gain[0] + gain[1]
    v = Z @ coefs.T + consts
    lo = np.max(np.where(sides < 0, v, -np.inf), axis=1, initial=-np.inf)
    hi = np.min(np.where(sides > 0, v, np.inf), axis=1, initial=np.inf)
    return np.minimum(np.maximum(w, lo), hi)


@pytest.mark.parametrize("seed", range(6))
def test_dominated_bounds_are_dropped_and_the_law_kept(seed):
    """Bounds that another bound of their side beats on the whole piece are dropped, every bound that is the active one somewhere (found by dense
    sampling) is kept, and the clip is unchanged at every sampled state, also where the
    bounds admit no input."""
    from pwactl.geometry.polytope import Polytope
    from pwactl.law.clipped_law import _undominated

    rng = np.random.default_rng(seed)
    piece = Polytope(np.vstack([np.eye(2), -np.eye(2)]), np.ones(4))
    gain = (rng.normal(size=2) * 0.3, np.array(0.0))
    coefs = rng.normal(size=(10, 2))
    consts = rng.normal(size=10)
    sides = np.array([-1] * 5 + [1] * 5, dtype=np.int8)
    consts[sides < 0] -= 1.5          # lower bounds mostly below the upper ones
    consts[sides > 0] += 1.5
    coefs[4], consts[4] = coefs[0], consts[0] - 0.5     # dominated by lower bound 0
    coefs[9], consts[9] = coefs[5], consts[5] + 0.5     # dominated by upper bound 5
    keep = _undominated(coefs, consts, sides, piece)
    assert not keep[4] and not keep[9]
    g = np.linspace(-1.0, 1.0, 201)
    Z = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    v = Z @ coefs.T + consts
    w = Z @ gain[0] + gain[1]
    for i in range(10):   # active somewhere by a clear margin: must be kept
        s = sides[i]
        others = [k for k in np.flatnonzero(sides == s) if k != i]
        # s v_k - s v_i > 0: bound i is the tighter one (a larger lower, a smaller upper)
        rivals = v[:, others]
        beats = np.min(s * rivals, axis=1) - s * v[:, i] > 1e-6
        if beats.any():
            assert keep[i], i
    full = _clip_all(Z, gain, coefs, consts, sides)
    kept = _clip_all(Z, gain, coefs[keep], consts[keep], sides[keep])
    assert np.array_equal(full, kept)


def test_compiled_law_equals_the_numpy_path(sincos_pair):
    """A batch large enough for the compiled kernel gives bit for bit the inputs of the
    numpy path (small batches), for the clipped and the region law."""
    from pwactl.law.table import CLIP_KERNEL_MIN_BATCH, law_inputs

    rng = np.random.default_rng(4)
    for ctrl in sincos_pair:
        law = next(iter(ctrl.laws.values()))
        N = CLIP_KERNEL_MIN_BATCH + 5000
        region = rng.integers(0, len(law), N)
        X = rng.normal(size=(N, law.regions.dim))
        big = law_inputs(law, region, X)
        parts = [law_inputs(law, region[s:s + 7000], X[s:s + 7000]) for s in range(0, N, 7000)]
        assert np.array_equal(big, np.vstack(parts))


def _cube_with_extra_rows():
    """The cube [-1, 1]^3 with one needed cut (x + y <= 1.5) and rows that change nothing: a
    plane touching a vertex, a strictly redundant one, a scaled duplicate."""
    from pwactl.geometry.polytope import Polytope

    A = np.vstack([np.eye(3), -np.eye(3), [[1, 1, 0]], [[1, 1, 1]], [[1, 0, 0]], [[0, 2, 0]]])
    b = np.r_[np.ones(6), 1.5, 3.0, 2.0, 2.0]
    return Polytope(A, b)


def test_irredundant_region_drops_rows_that_change_nothing():
    """The law region keeps only the rows that bound it, and accepts the same states."""
    from pwactl.law.clipped_law import _irredundant

    P = _cube_with_extra_rows()
    Q = _irredundant(P)
    assert Q.n_rows == 7
    X = np.random.default_rng(3).uniform(-1.2, 1.2, size=(20000, 3))
    X[:2000, 0] = 1.5 - X[:2000, 1]  # on the cut
    inside_P = np.all(X @ P.A.T <= P.b + 1e-12, axis=1)
    inside_Q = np.all(X @ Q.A.T <= Q.b + 1e-12, axis=1)
    assert np.array_equal(inside_P, inside_Q)


def test_irredundant_region_restores_a_row_the_fast_pass_dropped(monkeypatch):
    """A row the fast redundancy pass drops wrongly comes back: each drop is certified by an
    LP against the rows kept."""
    import pwactl.law.clipped_law as cl
    from pwactl.geometry.polytope import Polytope

    P = _cube_with_extra_rows()
    # a fast pass that also drops the needed cut x + y <= 1.5
    monkeypatch.setattr(cl, "minimal", lambda poly: Polytope(poly.A[:6], poly.b[:6]))
    Q = cl._irredundant(P)
    cut = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    assert np.any(np.all(np.isclose(Q.A, cut), axis=1))
    assert not np.all(Q.A @ np.array([1.0, 1.0, 0.0]) <= Q.b)  # (1, 1, 0) is cut off


def test_stored_region_is_the_computed_one_when_row_counts_tie(sincos_pair, monkeypatch):
    """A law region with as many rows as its piece but other rows (cuts added, redundant rows
    dropped) is stored as computed, not replaced by the piece."""
    import pwactl.law.region_law as rl
    from pwactl.geometry.polytope import Polytope
    from pwactl.scaling import Scaling

    _, clipped = sincos_pair
    problem, layers = clipped.problem, clipped.layers["steer"]
    phase = next(ph for ph in problem.phases if ph.name == "steer")
    sc = Scaling.from_problem(problem)
    piece = layers.layers[2][0]
    succ = layers.layers[1][piece.successor].polytope
    real = rl.clipped_piece_law
    moved = {}

    def tightened(*args):
        K, k, bounds, region = real(*args)
        b = region.b.copy()
        b[0] -= 1e-3  # same rows count, one row moved inward
        moved["region"] = Polytope(region.A, b, normalise=False)
        return K, k, bounds, moved["region"]

    monkeypatch.setattr(rl, "clipped_piece_law", tightened)
    (P, *_), = rl._piece_regions(problem, phase, sc, piece, succ, solve=None)
    assert moved["region"].n_rows == piece.polytope.n_rows
    expect = rl.stored_region(sc.unscale_set(moved["region"]), sc)
    assert np.allclose(P.A, expect.A) and np.allclose(P.b, expect.b)
