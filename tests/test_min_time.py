"""Layers against the true minimum time (issue 24).

The reference is the independent MILP of ``tests/milp_oracle.py``; the oracle itself is
checked first against answers computed without any optimisation solver: exact interval
arithmetic for a 1-D PWA system, and a brute force over a grid of input sequences (with a
rigorous covering-radius argument for the lower bound) for the double integrator.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

import pwactl
from milp_oracle import (all_phases_box, envelope_samples, envelope_vertices,
                         first_layer, min_steps, min_steps_big_m, min_steps_checked,
                         phase_model, tip_in_state)
from problems import double_integrator, pwa_1d

ROOT = Path(__file__).resolve().parent.parent


# -- the oracle on toys with known answers ------------------------------------------------

def _exact_1d_sets(problem, horizon):
    """``S_N`` (the states that reach the target in exactly N steps) of a scalar PWA
    problem as lists of intervals, by interval arithmetic: under ``x+ = a x + b u + f``
    with ``a, b > 0`` the pre-image of ``[lo, hi]`` is ``[(lo - f - b u_hi) / a,
    (hi - f - b u_lo) / a]``, cut to the mode's domain and X."""
    ph = problem.phase("main")
    xlo, xhi = -8.0, 8.0
    ulo, uhi = -0.4, 0.4
    doms = {"right": (0.0, np.inf), "left": (-np.inf, 0.0)}
    sets = [[(-0.1, 0.1)]]
    for _ in range(horizon):
        new = []
        for md in problem.modes:
            a, b, f = float(md.A[0, 0]), float(md.B[0, 0]), float(md.f[0])
            assert a > 0 and b > 0
            dlo, dhi = doms[md.name]
            for lo, hi in sets[-1]:
                plo = max((lo - f - b * uhi) / a, dlo, xlo)
                phi = min((hi - f - b * ulo) / a, dhi, xhi)
                if plo <= phi:
                    new.append((plo, phi))
        new.sort()
        merged = []
        for lo, hi in new:
            if merged and lo <= merged[-1][1]:
                merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
            else:
                merged.append((lo, hi))
        sets.append(merged)
    assert ph.modes == ("right", "left")
    return sets


def test_oracle_equals_exact_interval_minimum_on_a_1d_pwa_system():
    pb = pwa_1d()
    horizon = 8
    sets = _exact_1d_sets(pb, horizon)
    ends = np.array([e for S in sets for iv in S for e in iv])
    model = phase_model(pb, "main")
    checked, unreachable = 0, 0
    for x in np.linspace(-7.9, 7.9, 41):
        if np.min(np.abs(ends - x)) < 1e-4:
            continue  # on an interval's end: a boundary case, tested below
        want = next((N for N, S in enumerate(sets) if any(lo <= x <= hi for lo, hi in S)),
                    None)
        got = min_steps(model, [x], horizon)
        assert got.steps == want, (x, got.steps, want)
        if want is None:
            unreachable += 1
        else:
            assert got.depth >= 0.0
            assert len(got.modes) == want and got.x.shape == (want + 1, 1)
        checked += 1
    assert checked >= 35 and unreachable >= 5 and checked - unreachable >= 10


def test_oracle_depth_moves_a_boundary_state_to_the_next_step():
    # x0 = -0.5 in mode "left": 0.6 x0 + 0.5 u_max = -0.1, exactly the target's lower end
    model = phase_model(pwa_1d(), "main")
    exact = min_steps(model, [-0.5], 6)
    assert exact.steps == 1 and abs(exact.depth) < 1e-6  # the optimum grazes the target
    deep = min_steps(model, [-0.5], 6, depth=1e-3)
    assert deep.steps == 2 and deep.depth > 0.0
    inside = min_steps(model, [-0.45], 6, depth=1e-3)  # lands 0.03 (scaled 3.75e-3) inside
    assert inside.steps == 1


def _grid_answer(pb, x0, horizon, levels=9):
    """Minimum steps of the double integrator by brute force over input sequences on a
    grid of ``levels`` values, or None when the grid cannot decide.

    Upper bound: a grid sequence whose states stay in X and end in the target.  Lower
    bound: every input sequence lies within h/2 (h the grid step) of a grid sequence per
    step, so every (unconstrained) end state lies within ``sum_k |G_k| h / 2`` per
    coordinate of a grid end state; when no grid end state is that close to the target,
    no sequence of that length reaches it.
    """
    A, B = pb.modes[0].A, pb.modes[0].B[:, 0]
    grid = np.linspace(-1.0, 1.0, levels)
    h = grid[1] - grid[0]
    tlo, thi = np.array([-0.5, -0.5]), np.array([0.5, 0.5])
    xlim = np.array([5.0, 2.0])
    x0 = np.asarray(x0, dtype=np.float64)
    if np.all((tlo <= x0) & (x0 <= thi)):
        return 0
    for N in range(1, horizon + 1):
        U = np.array(list(itertools.product(grid, repeat=N)))  # (K^N, N)
        X = np.repeat(x0[None, :], U.shape[0], axis=0)
        ok = np.ones(U.shape[0], dtype=bool)
        G = []
        for k in range(N):
            X = X @ A.T + U[:, k:k + 1] * B[None, :]
            ok &= np.all(np.abs(X) <= xlim, axis=1)
        reach = ok & np.all((tlo <= X) & (X <= thi), axis=1)
        if reach.any():
            return N
        for k in range(N):
            G.append(np.linalg.matrix_power(A, N - 1 - k) @ B)
        rad = np.abs(np.array(G)).sum(axis=0) * h / 2.0
        near = np.all((tlo - rad <= X) & (X <= thi + rad), axis=1)
        if near.any():
            return None  # the grid is too coarse to rule out N steps
    return None


def test_oracle_equals_grid_brute_force_on_the_double_integrator():
    pb = double_integrator()
    model = phase_model(pb, "main")
    rng = np.random.default_rng(7)
    decided = 0
    for x0 in rng.uniform([-5.0, -2.0], [5.0, 2.0], size=(40, 2)):
        want = _grid_answer(pb, x0, 5)
        if want is None:
            continue
        got = min_steps(model, x0, 5)
        assert got.steps == want, (x0, got.steps, want)
        decided += 1
    assert decided >= 15


# -- the powertrain's envelope -----------------------------------------------------------

def test_spec_hull_is_the_tip_in_envelope_recomputed_from_the_model():
    pb = pwactl.load_spec(ROOT / "specs" / "powertrain.toml")
    cov = pb.phase("approach").stop.until_covers
    assert cov.hull_points is not None
    np.testing.assert_allclose(cov.hull_points, envelope_vertices(pb), rtol=0, atol=1e-9)
    # the simulation's x0 is the envelope's state at omega_l0 and T_m,min, no widening
    np.testing.assert_allclose(tip_in_state(pb, 30.0, -20.0), pb.simulation.x0, atol=1e-9)
    P = cov.polytope
    for x in envelope_samples(pb, 20, seed=3):
        assert np.all(np.asarray(P.A) @ x <= np.asarray(P.b) + 1e-9)


def test_big_m_and_convex_hull_formulations_agree_on_the_toys():
    pb = pwa_1d()
    model = phase_model(pb, "main")
    for x in np.linspace(-7.5, 7.5, 11):
        assert min_steps(model, [x], 8).steps == min_steps_big_m(model, [x], 8).steps, x
    pb = double_integrator()
    model = phase_model(pb, "main")
    for x0 in np.random.default_rng(11).uniform([-5.0, -2.0], [5.0, 2.0], size=(8, 2)):
        assert min_steps(model, x0, 6).steps == min_steps_big_m(model, x0, 6).steps, x0


# -- the synthesis against the oracle ------------------------------------------------------

@pytest.mark.slow
def test_exact_layers_of_pwa_sincos_are_the_milp_minimum():
    """The bundled 2-D PWA benchmark with default settings (exact pieces, no margin): every
    sampled state of K_N is in its minimum-time layer, and sampled states outside K_N need
    more steps than the phase computed (or cannot reach the target at all)."""
    pb = pwactl.load_spec(ROOT / "specs" / "pwa_sincos.toml")
    res = pwactl.synthesize(pb, workers=1)
    ph = res.phase("steer")
    N = len(ph.layers) - 1
    model = phase_model(pb, "steer")
    rng = np.random.default_rng(5)
    inside = 0
    for x in rng.uniform(-10.0, 10.0, size=(30, 2)):
        j = first_layer(ph.layers, x)
        res_x, agreed = min_steps_checked(model, x, j if j is not None else N + 2)
        assert agreed, x
        got = res_x.steps
        if j is None:
            assert got is None or got > N, (x, got, N)
        else:
            assert got == j, (x, j, got)
            inside += 1
    assert inside >= 15


@pytest.mark.slow
def test_powertrain_contact_layers_near_the_target_are_the_milp_minimum():
    """The powertrain's contact phase, first 3 layers with exact pieces (a row budget above
    their 22, 56 and 140 rows, no slivers dropped, no margin): every sampled state of K_3
    is in its minimum-time layer, every sampled state just outside needs more steps."""
    pb = pwactl.load_spec(ROOT / "specs" / "powertrain.toml")
    phases = []
    for ph in pb.phases:
        if ph.name == "contact":
            ph = dataclasses.replace(ph, synthesis=dataclasses.replace(
                ph.synthesis, sliver_ratio=0.0, max_rows=200, margin=0.0),
                stop=dataclasses.replace(ph.stop, max_steps=3))
        else:
            ph = dataclasses.replace(ph, stop=dataclasses.replace(ph.stop, max_steps=1))
        phases.append(ph)
    pb = dataclasses.replace(pb, phases=tuple(phases))
    res = pwactl.synthesize(pb, workers=1)
    layers = res.phase("contact").layers
    assert len(layers) == 4 and all(len(L) == 1 for L in layers[1:])
    model = phase_model(pb, "contact")
    # seeded samples of each layer's piece box (for layer 3 widened by 10 %: states outside)
    rng = np.random.default_rng(2)
    boxes = _piece_boxes(layers)
    checked = {1: 0, 2: 0, 3: 0, "out": 0}
    for want, (lo, hi) in zip((1, 2, 3, "out"), boxes[1:] + [boxes[3]]):
        if want == "out":
            lo, hi = lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo)
        for x in rng.uniform(lo, hi, size=(20000, 4)):
            j = first_layer(layers, x)
            if (j is None and want != "out") or (j is not None and j != want):
                continue
            got, agreed = min_steps_checked(model, x, 4)
            assert agreed, x
            if j is None:
                assert got.steps is None or got.steps > 3, (x, got.steps)
            else:
                assert got.steps == j, (x, j, got.steps)
            checked[want] += 1
            if checked[want] == 5:
                break
    assert all(v == 5 for v in checked.values()), checked


def _piece_boxes(layers):
    """Corner pairs of the pieces' bounding boxes, by LP (scipy; not pwactl's geometry)."""
    from scipy.optimize import linprog

    out = []
    for L in layers:
        for p in L:
            A, b = np.asarray(p.polytope.A), np.asarray(p.polytope.b)
            n = A.shape[1]
            corners = []
            for sign in (1.0, -1.0):
                c = []
                for k in range(n):
                    e = np.zeros(n)
                    e[k] = sign
                    r = linprog(e, A_ub=A, b_ub=b, bounds=[(None, None)] * n, method="highs")
                    assert r.status == 0
                    c.append(r.x[k])
                corners.append(c)
            out.append(np.array(corners))
    return out


@pytest.mark.slow
def test_powertrain_contact_approximated_layers_are_the_milp_minimum():
    """The powertrain's contact phase with the spec's own synthesis settings (exact layers
    1-4, then pieces approximated within 1e-5): sampled states of layers 5-7 are in their
    minimum-time layer.  With the earlier 95 %-of-samples acceptance these layers were one
    step above the minimum at most such states (docs/min-time-layers.md)."""
    pb = pwactl.load_spec(ROOT / "specs" / "powertrain.toml")
    phases = []
    for ph in pb.phases:
        steps = 7 if ph.name == "contact" else 1
        phases.append(dataclasses.replace(ph, stop=dataclasses.replace(ph.stop, max_steps=steps)))
    pb = dataclasses.replace(pb, phases=tuple(phases))
    assert pb.phase("contact").synthesis.approx_depth == 1e-5
    res = pwactl.synthesize(pb, workers=1)
    layers = res.phase("contact").layers
    assert len(layers) == 8
    model = phase_model(pb, "contact", all_phases_box(pb))
    rng = np.random.default_rng(5)
    boxes = _piece_boxes(layers)
    first = [sum(len(L) for L in layers[:j]) for j in range(len(layers))]
    checked = {5: 0, 6: 0, 7: 0}
    for want in checked:
        lo, hi = boxes[first[want]]  # the layer's first (largest) piece
        for x in rng.uniform(lo, hi, size=(20000, 4)):
            if first_layer(layers, x) != want:
                continue
            got, agreed = min_steps_checked(model, x, want)
            assert agreed, x
            assert got.steps == want, (x, want, got.steps)
            checked[want] += 1
            if checked[want] == 4:
                break
    assert all(v == 4 for v in checked.values()), checked
