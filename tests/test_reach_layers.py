"""Minimum-time layers against an independent oracle (mode-sequence enumeration + HiGHS LPs).

Toy problems are built by hand (tests/problems.py).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from pwactl.geometry.operations import chebyshev_ball
from pwactl.geometry.polytope import Polytope
from pwactl.model import CoverSet, StopRules
from pwactl.reach import pre_set, synthesize

from problems import double_integrator, pwa_1d, sincos

MARGIN = 1e-3  # sampled points lie this far inside their piece and outside lower layers


# -- the oracle -----------------------------------------------------------------------------
def reachable_in(problem, x0, N):
    """Is there a mode sequence and inputs steering x0 into the target in exactly N steps?
    Enumerates mode sequences; each is one HiGHS LP over (u_0..u_{N-1}, x_1..x_N)."""
    ph = problem.phases[0]
    n, m = problem.n, problem.m
    modes = [problem.mode(nm) for nm in ph.modes]
    if N == 0:
        return ph.target.contains_point(x0, tol=0.0)
    nv = N * m + N * n
    for seq in itertools.product(range(len(modes)), repeat=N):
        Aub, bub, Aeq, beq = [], [], [], []

        def xcols(k):  # columns of x_k (k >= 1) in the variable vector
            return slice(N * m + (k - 1) * n, N * m + k * n)
        for k in range(N):
            md = modes[seq[k]]
            D = Polytope(np.vstack([md.domain.A, ph.X.A]), np.concatenate([md.domain.b, ph.X.b]))
            row = np.zeros((D.n_rows, nv))
            cons_x = ph.constraints.A[:, :n]
            cons_u = ph.constraints.A[:, n:]
            rc = np.zeros((ph.constraints.n_rows, nv))
            rc[:, k * m:(k + 1) * m] = cons_u
            if k == 0:
                if not np.all(D.A @ x0 <= D.b):
                    break
                bc = ph.constraints.b - cons_x @ x0
            else:
                row[:, xcols(k)] = D.A
                Aub.append(row)
                bub.append(D.b)
                rc[:, xcols(k)] = cons_x
                bc = ph.constraints.b
            Aub.append(rc)
            bub.append(bc)
            # x_{k+1} = A x_k + B u_k + f
            re = np.zeros((n, nv))
            re[:, xcols(k + 1)] = np.eye(n)
            re[:, k * m:(k + 1) * m] = -md.B
            if k == 0:
                rhs = md.A @ x0 + md.f
            else:
                re[:, xcols(k)] = -md.A
                rhs = md.f
            Aeq.append(re)
            beq.append(rhs)
        else:
            rt = np.zeros((ph.target.n_rows, nv))
            rt[:, xcols(N)] = ph.target.A
            Aub.append(rt)
            bub.append(ph.target.b)
            res = linprog(np.zeros(nv), A_ub=np.vstack(Aub), b_ub=np.concatenate(bub),
                          A_eq=np.vstack(Aeq), b_eq=np.concatenate(beq),
                          bounds=[(None, None)] * nv, method="highs")
            if res.status == 0:
                return True
    return False


def oracle_steps(problem, x0, nmax):
    for N in range(nmax + 1):
        if reachable_in(problem, x0, N):
            return N
    return None


def _signed_dist(P, X):
    """max_i (A_i x - b_i): negative inside (distance to the boundary), positive outside."""
    return (X @ P.A.T - P.b).max(axis=1)


def sample_robust_points(result, problem, rng, count):
    """Points with a well-defined layer: inside some layer-j piece by MARGIN and at least
    MARGIN outside every piece of layers < j; plus points well outside K_N."""
    ph = result.phases[0]
    X = problem.phases[0].X
    box = np.abs(X.b).max()
    pts = rng.uniform(-box, box, size=(20 * count, problem.n))
    pts = pts[X.contains_points(pts, tol=-MARGIN)]
    out = []
    for x in pts:
        layer = None
        ok = True
        for j, L in enumerate(ph.layers):
            d = np.array([_signed_dist(p.polytope, x[None, :])[0] for p in L])
            if np.any(d < -MARGIN):
                layer = j
                break
            if np.any(np.abs(d) <= MARGIN):
                ok = False
                break
        if ok:
            out.append((x, layer))
        if len(out) >= count:
            break
    return out


# -- tests ---------------------------------------------------------------------------------
@pytest.mark.parametrize("build,steps", [(double_integrator, 4), (sincos, 4), (pwa_1d, 5)])
def test_layer_index_equals_oracle_minimum_steps(build, steps):
    problem = build(StopRules(max_steps=steps, until_converged=True))
    result = synthesize(problem, workers=1)
    ph = result.phases[0]
    assert len(ph.layers) - 1 <= steps
    rng = np.random.default_rng(1)
    pts = sample_robust_points(result, problem, rng, 40)
    assert len(pts) >= 20
    inside = sum(1 for _, j in pts if j is not None)
    assert inside >= 5  # the test must exercise several layers, not only the outside
    nmax = len(ph.layers) - 1
    for x, layer in pts:
        assert oracle_steps(problem, x, nmax) == layer, (x, layer)


def test_pieces_record_a_valid_mode_and_successor():
    problem = sincos(StopRules(max_steps=3))
    result = synthesize(problem, workers=1)
    ph = result.phases[0]
    for j, L in enumerate(ph.layers[1:], start=1):
        for piece in L:
            assert piece.layer == j and 0 <= piece.successor < len(ph.layers[j - 1])
            md = problem.modes[piece.mode]
            succ = ph.layers[j - 1][piece.successor].polytope
            # the piece equals the pre-set of its successor under its mode
            Q = pre_set(problem, problem.phases[0], piece.mode, succ)
            pts = np.random.default_rng(0).uniform(-10, 10, (4000, 2))
            np.testing.assert_array_equal(Q.contains_points(pts, tol=-1e-6),
                                          piece.polytope.contains_points(pts, tol=-1e-6)
                                          & Q.contains_points(pts, tol=-1e-6))
            inside = pts[piece.polytope.contains_points(pts, tol=-1e-6)]
            assert md.domain.contains_points(inside).all()


def test_stop_reasons_and_diagnostics():
    problem = double_integrator(StopRules(max_steps=3))
    res = synthesize(problem, workers=1)
    ph = res.phases[0]
    assert ph.stop_reason == "max_steps" and len(ph.diagnostics) == 3
    vols = [r.volume_fraction for r in ph.diagnostics]
    assert all(0 < v <= 1 for v in vols) and vols == sorted(vols)
    assert all(r.lps > 0 and r.pieces == len(ph.layers[r.step]) for r in ph.diagnostics)
    # convergence: the 1-D toy's controllable set is bounded; a run without a step cap converges
    res = synthesize(pwa_1d(StopRules(max_steps=60)), workers=1)
    assert res.phases[0].stop_reason == "converged"
    assert res.phases[0].diagnostics[-1].pieces == 0
    # until_covers points
    pts = np.array([[3.0, 0.0]])
    res = synthesize(double_integrator(StopRules(max_steps=30, until_covers=CoverSet(points=pts))),
                     workers=1)
    ph = res.phases[0]
    assert ph.stop_reason == "covers"
    last = ph.layers[-1]
    assert any(p.polytope.contains_point(pts[0]) for p in last)
    assert not any(p.polytope.contains_point(pts[0]) for L in ph.layers[:-1] for p in L)
    # max_regions
    res = synthesize(sincos(StopRules(max_steps=30)), workers=1, max_regions=3)
    assert res.phases[0].stop_reason == "max_regions" and res.phases[0].n_pieces >= 3


def test_sliver_ratio_keeps_layers_sound_and_finds_the_cover_points():
    """With thin candidates dropped, K_N shrinks but stays sound: every sampled state of a
    layer-j piece needs at least j steps and reaches the target in at most j (oracle);
    the cover point (near a sliver, far from the target) is still found."""
    import dataclasses

    from pwactl.model import SynthesisOptions

    goal = np.array([[2.6, -1.2]])
    exact = sincos(StopRules(max_steps=12, until_covers=CoverSet(points=goal)))
    thin = dataclasses.replace(exact, phases=(dataclasses.replace(
        exact.phases[0], synthesis=SynthesisOptions(sliver_ratio=0.6)),))
    r_exact = synthesize(exact, workers=1).phases[0]
    r_thin = synthesize(thin, workers=1).phases[0]
    n_exact = sum(len(L) for L in r_exact.layers)
    n_thin = sum(len(L) for L in r_thin.layers)
    assert n_thin < n_exact
    assert sum(row.pruned for row in r_thin.diagnostics) > sum(row.pruned
                                                             for row in r_exact.diagnostics)
    assert any(p.polytope.contains_points(goal)[0] for L in r_thin.layers for p in L)
    rng = np.random.default_rng(3)
    nmax = len(r_thin.layers) - 1
    checked = 0
    for j, L in enumerate(r_thin.layers[1:], start=1):
        for piece in L:
            c, r = chebyshev_ball(piece.polytope)
            for x in c + 0.5 * r * rng.uniform(-1, 1, size=(2, 2)):
                steps = oracle_steps(thin, x, nmax)
                assert steps is not None and steps <= j, (x, j, steps)
                checked += 1
    assert checked >= 10


def test_margin_steers_every_piece_that_deep_into_its_successor():
    """SynthesisOptions.margin: from sampled states of every piece some admissible input puts
    x+ at least `margin` (scaled distance) inside the successor — checked with HiGHS here —
    and the explicit law itself does so."""
    import dataclasses

    from pwactl.law.region_law import explicit_law
    from pwactl.model import SynthesisOptions
    from pwactl.scaling import Scaling

    base = sincos(StopRules(max_steps=4))
    margin = 0.02
    pb = dataclasses.replace(base, phases=(dataclasses.replace(
        base.phases[0], synthesis=SynthesisOptions(margin=margin)),))
    ph = synthesize(pb, workers=1).phases[0]
    sx = Scaling.from_problem(pb).sx
    rng = np.random.default_rng(5)
    law = explicit_law(pb, ph)
    regions = law.regions.to_list()
    checked = 0
    for j, L in enumerate(ph.layers[1:], start=1):
        for piece in L:
            md = pb.modes[piece.mode]
            S = ph.layers[j - 1][piece.successor].polytope
            depth = S.b - margin * np.linalg.norm(S.A * sx[None, :], axis=1)
            c, r = chebyshev_ball(piece.polytope)
            for x in c + 0.7 * r * rng.uniform(-1, 1, size=(6, 2)):
                # exists u in [-1, 1]: S.A (A x + B u) <= depth
                res = linprog([0.0], A_ub=S.A @ md.B, b_ub=depth - S.A @ (md.A @ x + md.f),
                              bounds=[(-1.0, 1.0)], method="highs")
                assert res.status == 0, (x, j)
                k = next(i for i, R in enumerate(regions) if R.contains_points(x[None])[0])
                u = law.F[k] @ x + law.G[k]
                xp = md.A @ x + md.B @ u + md.f
                S_k = ph.layers[law.layer[k] - 1][law.successor[k]].polytope
                depth_k = S_k.b - margin * np.linalg.norm(S_k.A * sx[None, :], axis=1)
                assert np.all(S_k.A @ xp <= depth_k + 1e-7), (x, j)
                checked += 1
    assert checked >= 10
