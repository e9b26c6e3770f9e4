"""pwactl verify on clipped laws (one region per piece, the gain clipped to stored bounds):
good files pass, damaged bounds fail with a witness where the law's input really takes
the state out of its successor piece, and a wrong (but clipped) gain passes, because
decrease and inputs are claims of soundness, not of optimality.

The oracle here is independent of verify and of pwactl.law.table: the law's input is
re-evaluated from the file's arrays with plain numpy (gain, max of the lower bounds, min
of the upper ones, the input box), states are drawn by rejection in each region's box,
and successor states are tested against the stored pieces in the file's units.
"""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

import pwactl
from pwactl.cli import main
from pwactl.scaling import Scaling
from pwactl.store.reader import read_result
from pwactl.verify.scaled import accepted_set

ROOT = Path(__file__).resolve().parent.parent
#: bundled spec, its phase, steps kept (None: the spec's own stop)
SPECS = {"di": ("specs/double_integrator.toml", "regulate", None),
         "sincos": ("specs/pwa_sincos.toml", "steer", None),
         "mixed": ("tests/specs/locate_mixed.toml", "regulate", None)}  # u <= 0.8 - 0.2 v


def _clipped_spec(spec, phase, out):
    text = (ROOT / spec).read_text()
    out.write_text(text + f'\n[phases.{phase}.synthesis]\nlaw = "clipped"\n')
    return out


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("clipped")
    out = {}
    for key, (spec, phase, steps) in SPECS.items():
        path = d / f"{key}.h5"
        pwactl.build(_clipped_spec(spec, phase, d / f"{key}.toml"), path, max_steps=steps,
                     workers=1)
        out[key] = path
    return out


# -- the independent oracle ----------------------------------------------------------------

def _oracle_u(law, box, r, X):
    """The clipped law's input at the states ``X`` of region ``r`` (file units), brought
    into the admissible interval ``box(X)``."""
    u = X @ law.F[r][0] + law.G[r][0]
    a, b = int(law.bounds.offsets[r]), int(law.bounds.offsets[r + 1])
    for k in range(a, b):
        v = X @ law.bounds.F[k] + law.bounds.G[k]
        u = np.maximum(u, v) if law.bounds.side[k] < 0 else u
    for k in range(a, b):
        v = X @ law.bounds.F[k] + law.bounds.G[k]
        u = np.minimum(u, v) if law.bounds.side[k] > 0 else u
    lo, hi = box(X)
    return np.minimum(np.maximum(u, lo), hi)


def _box(problem, phase):
    """``X -> (lo, hi)``: the admissible inputs at the states ``X`` (the rows of the
    phase's (x, u) constraints with an input part: the input box and mixed rows)."""
    C, n = problem.phase(phase).constraints, problem.n

    def interval(X):
        lo, hi = np.full(len(X), -np.inf), np.full(len(X), np.inf)
        for a, b in zip(C.A, C.b):
            if a[n] != 0.0:
                v = (b - X @ a[:n]) / a[n]
                lo, hi = (np.maximum(lo, v), hi) if a[n] < 0 else (lo, np.minimum(hi, v))
        return lo, hi

    return interval


def _states(P, rng, k=3000):
    """Uniform states of ``P`` by rejection from its bounding box (vertices by brute force
    over the rows' pairwise intersections: the regions here are 2-D)."""
    A, b = P.A, P.b
    pts = []
    for i in range(len(b)):
        for j in range(i + 1, len(b)):
            M = A[[i, j]]
            if abs(np.linalg.det(M)) > 1e-12:
                x = np.linalg.solve(M, b[[i, j]])
                if np.all(A @ x <= b + 1e-9):
                    pts.append(x)
    pts = np.array(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    X = rng.uniform(lo, hi, size=(k, len(lo)))
    return X[np.all(X @ A.T <= b, axis=1)]


def _successor_gap(res, phase, r, X, U):
    """Largest row violation (file units, unit rows) of the successor states of ``X``
    under ``U`` against region ``r``'s stored successor (the target for layer 1)."""
    law = res.laws[phase]
    md = res.problem.modes[int(law.mode[r])]
    j = int(law.layer[r])
    S = res.problem.phase(phase).target if j == 1 else \
        res.layers[phase].layers[j - 1][int(law.successor[r])].polytope
    Xp = X @ md.A.T + np.outer(U, md.B[:, 0]) + md.f
    return np.max(Xp @ S.A.T - S.b, axis=1)


def _worst_miss(path, phase, seed=0):
    """The oracle's worst successor miss over sampled states of every region: (gap, x, r)."""
    res = read_result(path)
    law, box = res.laws[phase], _box(res.problem, phase)
    rng = np.random.default_rng(seed)
    best = (-np.inf, None, -1)
    for r in range(len(law)):
        X = _states(law.regions[r], rng)
        if len(X) == 0:
            continue
        gap = _successor_gap(res, phase, r, X, _oracle_u(law, box, r, X))
        k = int(np.argmax(gap))
        if gap[k] > best[0]:
            best = (float(gap[k]), X[k], r)
    return best


# -- damages ---------------------------------------------------------------------------------

def _lawg(h):
    return h["phases"]["000"]["law"]


def _rewrite(g, name, data):
    del g[name]
    g.create_dataset(name, data=data)


def _most_active_bound(path, phase, seed=0):
    """``(region, row)`` of the stored bound whose removal changes the law's input the most
    at sampled states of its region (by the oracle): active somewhere, by a clear margin."""
    res = read_result(path)
    law, box = res.laws[phase], _box(res.problem, phase)
    rng = np.random.default_rng(seed)
    best = (0.0, None)
    for r in range(len(law)):
        X = _states(law.regions[r], rng, 1000)
        a, b = int(law.bounds.offsets[r]), int(law.bounds.offsets[r + 1])
        if len(X) == 0 or a == b:
            continue
        u = _oracle_u(law, box, r, X)
        for k in range(a, b):
            keep = np.ones(len(law.bounds.side), dtype=bool)
            keep[k] = False
            off = law.bounds.offsets.copy()
            off[r + 1:] -= 1
            cut = type(law.bounds)(law.bounds.F[keep], law.bounds.G[keep],
                                   law.bounds.side[keep], off)
            du = float(np.max(np.abs(_oracle_u(_with_bounds(law, cut), box, r, X) - u)))
            if du > best[0]:
                best = (du, (r, k))
    return best[1]


def _with_bounds(law, bounds):
    from dataclasses import replace

    return replace(law, bounds=bounds)


def _delete_bound(h, k):
    g = _lawg(h)
    keep = np.ones(g["bound_side"].shape[0], dtype=bool)
    keep[k] = False
    off = g["bound_offsets"][()]
    off[np.searchsorted(off, k, side="right"):] -= 1
    for name in ("bound_F", "bound_G", "bound_side"):
        _rewrite(g, name, g[name][()][keep])
    _rewrite(g, "bound_offsets", off)


def _loosen_bound(h, k, by):
    g = _lawg(h)
    G = g["bound_G"][()]
    G[k] += by if g["bound_side"][k] > 0 else -by  # outward: a higher upper, a lower lower
    g["bound_G"][...] = G


def _damaged(files, tmp_path, key, kind):
    path = tmp_path / f"{key}-{kind}.h5"
    shutil.copy(files[key], path)
    phase = SPECS[key][1]
    if kind in ("deleted_bound", "loosened_bound"):
        r, k = _most_active_bound(files[key], phase)
    with h5py.File(path, "r+") as h:
        if kind == "deleted_bound":
            _delete_bound(h, k)
        elif kind == "loosened_bound":
            _loosen_bound(h, k, 0.5)
        elif kind == "wrong_gain":
            g = _lawg(h)
            F, G = g["F"][()], g["G"][()]
            rng = np.random.default_rng(1)
            g["F"][...] = F * (1.0 + 0.5 * rng.standard_normal(F.shape))
            g["G"][...] = G + 0.4
    return path


def _cli(runner, path, tmp_path, *extra):
    out = tmp_path / "report.json"
    res = runner.invoke(main, ["verify", str(path), "--quiet", "--json", str(out), *extra])
    return res, json.loads(out.read_text())


# -- tests -----------------------------------------------------------------------------------

@pytest.mark.parametrize("key", sorted(SPECS))
def test_good_clipped_file_passes_every_check(files, key):
    rep = pwactl.verify(files[key], samples=30)
    assert rep.passed, rep.table()
    dec = [c for c in rep.checks if c.name == "decrease"][0]
    assert dec.notes["via_successor"] == dec.items  # every region proved into its successor
    assert _worst_miss(files[key], SPECS[key][1])[0] <= 1e-7  # the oracle agrees


@pytest.mark.parametrize("key,kind", [("sincos", "deleted_bound"), ("sincos", "loosened_bound"),
                                      ("di", "deleted_bound"), ("di", "loosened_bound")])
def test_damaged_bound_fails_decrease_with_a_real_witness(files, tmp_path, runner, key, kind):
    """(1) a stored bound that is active somewhere deleted, (2) one shifted outward by 0.5
    input units: the law then takes states out of their successor (the oracle finds such
    states), and verify exits 1 naming decrease, with a witness the oracle confirms."""
    phase = SPECS[key][1]
    path = _damaged(files, tmp_path, key, kind)
    gap, _x, _r = _worst_miss(path, phase)
    assert gap > 1e-6  # the damage is real
    res, doc = _cli(runner, path, tmp_path)
    assert res.exit_code == 1, res.output
    failed = {c["name"] for c in doc["checks"] if not c["passed"]}
    assert "decrease" in failed
    f = [c for c in doc["checks"] if c["name"] == "decrease"][0]["failing"][0]
    damaged = read_result(path)
    law, box = damaged.laws[phase], _box(damaged.problem, phase)
    x = np.array(f["witness"])[None, :]
    r = int(f["region"])
    sc = Scaling.from_problem(damaged.problem)  # a state evaluate accepts in region r
    acc = accepted_set(sc, law.regions[r])
    assert np.max(acc.A @ sc.to_z(x[0]) - acc.b) <= 1e-7
    assert _successor_gap(damaged, phase, r, x, _oracle_u(law, box, r, x))[0] > 0.0


@pytest.mark.parametrize("key", sorted(SPECS))
def test_wrong_gain_still_clipped_passes(files, tmp_path, runner, key):
    """(3) the gain F, G perturbed (F by 50 % noise, G by +0.4): the unconstrained
    minimiser is wrong, but the input is still clipped to the stored bounds and the input
    box, which keep every state's successor in its piece.  decrease and inputs claim
    soundness, not optimality, so the exact checks PASS; the sampled QP cross-check,
    which compares with the one-step optimum, is what sees the change."""
    phase = SPECS[key][1]
    path = _damaged(files, tmp_path, key, "wrong_gain")
    assert _worst_miss(path, phase)[0] <= 1e-7  # the oracle: still sound
    res, doc = _cli(runner, path, tmp_path)
    assert res.exit_code == 0, res.output
    rep = pwactl.verify(path, samples=30, checks=["qp"])
    assert not rep.passed  # not the optimum any more


def test_normal_forms_equal_the_controllers_input(files, tmp_path):
    """The lattice normal forms verify's LPs are built on give the input the controller
    computes (law_inputs, then the projection), also where the bounds conflict (a lower
    bound moved above the uppers: the clip then returns the upper bound)."""
    from pwactl.verify.clipped import affine_parts, law_input_w, normal_forms
    from pwactl.verify.context import VerifyContext

    path = tmp_path / "conflict.h5"
    shutil.copy(files["sincos"], path)
    with h5py.File(path, "r+") as h:
        g = _lawg(h)
        G, side = g["bound_G"][()], g["bound_side"][()]
        G[side < 0] += 1.5  # lowers far up: they cross the uppers on part of the regions
        g["bound_G"][...] = G
    rng = np.random.default_rng(3)
    for p in (files["sincos"], path):
        res = read_result(p)
        ctx = VerifyContext.build(res.problem, res.laws, res.layers)
        for r in range(len(res.laws["steer"])):
            Z = ctx.scaling.points(_states(res.laws["steer"].regions[r], rng, 300))
            fa, fb, minform, maxform = normal_forms(affine_parts(ctx, "steer", r))
            V = Z @ fa.T + fb
            lo_form = np.min([V[:, S].max(axis=1) for _h, S in minform], axis=0)
            hi_form = np.max([V[:, S].min(axis=1) for _h, S in maxform], axis=0)
            w = law_input_w(ctx, "steer", r, Z)[:, 0]
            assert np.allclose(lo_form, w, atol=1e-12) and np.allclose(hi_form, w, atol=1e-12)
