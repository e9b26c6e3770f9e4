"""Sampled cross-checks (``--samples N``, seeded): they do not prove anything the
exact checks do not, but they test the same claims by independent means.

- closed loop: from random states of K_N, run the discrete PWA closed loop —
  the law found by a first-hit search in stored order, the dynamics of the
  mode whose domain contains the state (the plant, not the region's label) —
  and check the target is reached within the layer index of the start.
  The law's input is the controller's: :func:`pwactl.law.table.law_inputs`
  (clipped to a clipped law's bounds), projected onto the admissible inputs.
  A robust phase's plant is a vertex model (sample ``s`` keeps vertex model
  ``s mod V`` of the plant's mode throughout) plus, every step, a corner of
  the disturbance box ``W`` drawn from a generator seeded by (seed, phase, s).
- QP: at random states of a region, solve (in the file's own units) the region's one-step QP directly
  with cvxpy + Clarabel (cost ``(x+ - x_ref)'P(x+ - x_ref) + (u - u_ref)'R(u - u_ref)``,
  ``x+`` in the stored successor piece (the target for layer 1), the phase's
  (x, u) constraints) and compare with the law's u (the controller's, as above);
  a different u passes only when it is feasible for the QP and attains its cost.
  A robust phase's QP has the robust law's constraints: every vertex model's ``x+``
  in the successor eroded by ``W`` (the cost stays the nominal model's).

States are drawn region by region (regions chosen uniformly, then a short
hit-and-run walk from the Chebyshev centre), so small regions are visited too.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.batch import stack_margins
from pwactl.geometry.chords import chord_limits
from pwactl.geometry.operations import chebyshev_ball
from pwactl.geometry.tolerances import CROSSCHECK_TOL, SIM_CONTAIN_TOL

from .clipped import law_input_w
from .report import Failure

__all__ = ["draw_samples", "closed_loop_items", "closed_loop_evaluate", "qp_items", "qp_evaluate",
           "locate"]

_WALK_STEPS = 20


def _hit_and_run(P, x, rng, steps):
    A, b = P.A, P.b
    for _ in range(steps):
        d = rng.standard_normal(P.dim)
        d /= np.linalg.norm(d)
        lo, hi = chord_limits(A, b, x, d)
        if not (np.isfinite(hi) and np.isfinite(lo)) or hi <= lo:
            continue
        x = x + rng.uniform(lo, hi) * d
    return x


def draw_samples(ctx, samples, seed):
    """Draw ``samples`` states per phase into ``PhaseData.samples`` / ``.sample_region``."""
    rng = np.random.default_rng(seed)
    for name in ctx.phase_names:
        pd = ctx.phases[name]
        R = len(pd.polys)
        if R == 0 or samples <= 0:
            pd.samples, pd.sample_region = np.zeros((0, ctx.problem.n)), np.zeros(0, dtype=np.int64)
            continue
        regs = rng.integers(0, R, size=samples)
        X = np.empty((samples, ctx.problem.n))
        centres = {}
        for s, r in enumerate(regs):
            if r not in centres:
                centres[r] = chebyshev_ball(pd.polys[r])
            c, rad = centres[r]
            X[s] = c if not (np.isfinite(rad) and rad > 0) else \
                _hit_and_run(pd.polys[r], c, rng, _WALK_STEPS)
        pd.samples, pd.sample_region = X, regs.astype(np.int64)
        pd.plant_seed = (int(seed), ctx.phase_names.index(name))  # robust plants' draws


def locate(pd, x, tol=SIM_CONTAIN_TOL):
    """First region (stored order) containing ``x``, or -1 (plain sequential search,
    vectorised over the stacked rows)."""
    st = pd.law.regions
    if len(st) == 0:
        return -1
    hit = np.flatnonzero(stack_margins(st, x)[0] <= tol)
    return int(hit[0]) if hit.size else -1


def _plant_mode(ctx, pd, x, preferred):
    """The phase mode whose domain contains ``x`` (the region's own mode first)."""
    modes = ctx.problem.modes
    order = [preferred] + [i for i, md in enumerate(modes) if i != preferred]
    for i in order:
        if 0 <= i < len(modes) and modes[i].name in pd.phase.modes \
                and modes[i].domain.contains_point(x, SIM_CONTAIN_TOL):
            return i
    return -1


def closed_loop_items(ctx, phase):
    return list(range(len(ctx.phases[phase].samples)))


def closed_loop_evaluate(ctx, phase, s):
    """Sample ``s`` reaches the target within the layer index of its first-hit region."""
    pd = ctx.phases[phase]
    x = pd.samples[s].copy()
    x0 = x.copy()
    target = pd.phase.target
    r0 = locate(pd, x)
    if r0 < 0:
        return -np.inf, Failure(int(pd.sample_region[s]), "sampled state not located in any region",
                                list(x0), what="sample", other=s)
    steps = int(pd.law.layer[r0])
    unc = pd.phase.uncertainty
    rng = None if unc is None else np.random.default_rng([*pd.plant_seed, int(s)])
    for k in range(steps):
        if target.contains_point(x, SIM_CONTAIN_TOL):
            return float(steps - k), None
        r = locate(pd, x)
        if r < 0:
            return -np.inf, Failure(r0, f"closed loop left K_N after {k} steps at "
                                    f"{np.array2string(x, precision=6)}", list(x0), what="sample", other=s)
        i = _plant_mode(ctx, pd, x, int(pd.law.mode[r]))
        if i < 0:
            return -np.inf, Failure(r0, f"no phase mode's domain contains the state after {k} "
                                    f"steps", list(x0), what="sample", other=s)
        md = ctx.problem.modes[i]
        u = law_input_w(ctx, phase, r, x)[0]
        if not np.all(np.isfinite(u)):
            return -np.inf, Failure(r0, f"no admissible input after {k} steps", list(x0),
                                    what="sample", other=s)
        if unc is None:
            x = md.A @ x + md.B @ u + md.f
        else:  # a vertex model of the plant's mode, a corner of W
            A, B, f = unc.vertex_models[i][int(s) % len(unc.vertex_models[i])]
            w = np.where(rng.integers(0, 2, size=x.size) > 0, unc.w_hi, unc.w_lo)
            x = A @ x + np.asarray(B).reshape(x.size, -1) @ u + np.asarray(f).reshape(-1) + w
    if target.contains_point(x, SIM_CONTAIN_TOL):
        return 0.0, None
    gap = float(np.max(target.A @ x - target.b))
    return -gap, Failure(r0, f"target not reached within {steps} steps (layer index); distance "
                         f"{gap:.3e} at {np.array2string(x, precision=6)}", list(x0), what="sample", other=s)


def qp_items(ctx, phase):
    return list(range(len(ctx.phases[phase].samples)))


def _raw_successor(ctx, phase, r):
    """Region ``r``'s QP target set in the original coordinates."""
    law = ctx.raw_laws[phase]
    j = int(law.layer[r])
    if j == 1:
        return ctx.raw_problem.phase(phase).target
    pl = ctx.raw_layers.get(phase)
    s = int(law.successor[r])
    if pl is None or not 0 <= s < len(pl.layers[j - 1]):
        return None
    return pl.layers[j - 1][s].polytope


def _qp_solve(ctx, phase, r, x):
    """Direct solve (cvxpy + Clarabel) of region ``r``'s one-step QP at ``x`` (original units)."""
    import cvxpy as cp

    prob = ctx.raw_problem
    ph = prob.phase(phase)
    md = prob.modes[int(ctx.raw_laws[phase].mode[r])]
    cost = ph.cost
    n = prob.n
    S = _raw_successor(ctx, phase, r)
    # the law steers synthesis.margin deep (scaled distance): so does the QP
    from pwactl.geometry.operations import inset_rhs
    from pwactl.scaling import Scaling

    Sb = inset_rhs(S.A, S.b, ph.synthesis.margin, Scaling.from_problem(prob).sx)
    C = ph.constraints
    m = prob.m
    # the QP's constraints as rows G u <= h (input box, mixed rows, landing rows)
    G, h = [C.A[:, n:], ph.U.A], [C.b - C.A[:, :n] @ x, ph.U.b]
    if ph.uncertainty is None:
        G.append(S.A @ md.B.reshape(n, m))
        h.append(Sb - S.A @ (md.A @ x + md.f))
    else:  # the robust law's landing rows: every vertex model, the successor eroded by W
        from pwactl.geometry.operations import erode_by_box

        Sb = erode_by_box(S.A, Sb, ph.uncertainty.w_lo, ph.uncertainty.w_hi)
        for A, B, f in ph.uncertainty.vertex_models[int(ctx.raw_laws[phase].mode[r])]:
            G.append(S.A @ np.asarray(B).reshape(n, m))
            h.append(Sb - S.A @ (A @ x + np.asarray(f).reshape(n)))
    G, h = np.vstack(G).reshape(-1, m), np.concatenate(h)
    u = cp.Variable(m)
    xp = md.A @ x + md.B @ u + md.f
    if ph.uncertainty is None:  # the nominal QP as it always was (same solver input)
        cons = [S.A @ xp <= Sb, C.A[:, n:] @ u <= C.b - C.A[:, :n] @ x]
        if ph.U.n_rows:
            cons.append(ph.U.A @ u <= ph.U.b)
    else:
        cons = [G @ u <= h]
    P = 0.5 * (cost.P + cost.P.T)
    R = 0.5 * (cost.R + cost.R.T)
    obj = cp.quad_form(xp - cost.x_ref, cp.psd_wrap(P)) + cp.quad_form(u - cost.u_ref, cp.psd_wrap(R))
    qp = cp.Problem(cp.Minimize(obj), cons)
    qp.solve(solver=cp.CLARABEL)
    if qp.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return None, None, qp.status

    def J(v):
        """The QP's cost at ``v``; ``inf`` where ``v`` violates one of its constraints by
        more than ``CROSSCHECK_TOL`` (relative to the row's right-hand side)."""
        if np.any(G @ v - h > CROSSCHECK_TOL * (1.0 + np.abs(h))):
            return np.inf
        e = md.A @ x + md.B @ v + md.f - cost.x_ref
        w = v - cost.u_ref
        return float(e @ P @ e + w @ R @ w)

    return np.asarray(u.value, dtype=float), J, qp.status


def qp_evaluate(ctx, phase, s):
    """The law's u at sample ``s`` equals the direct one-step QP solution
    (or attains its optimal cost, when the QP is degenerate)."""
    pd = ctx.phases[phase]
    r = int(pd.sample_region[s])
    z = pd.samples[s]
    if _raw_successor(ctx, phase, r) is None:
        return -np.inf, Failure(r, "stored successor index names no piece", list(z),
                                what="sample", other=s)
    x = ctx.scaling.to_x(z)
    u_law = ctx.scaling.cu + ctx.scaling.su * law_input_w(ctx, phase, r, z)[0]
    u_qp, J, status = _qp_solve(ctx, phase, r, x)
    if u_qp is None:
        return -np.inf, Failure(r, f"one-step QP is {status} at a state of the region", list(z),
                                what="sample", other=s)
    du = float(np.max(np.abs(u_law - u_qp)))
    scale = 1.0 + float(np.max(np.abs(u_qp)))
    margin = CROSSCHECK_TOL * scale - du
    if margin >= 0:
        return margin, None
    j_law, j_qp = J(u_law), J(u_qp)
    if j_law <= j_qp + CROSSCHECK_TOL * (1.0 + abs(j_qp)):
        return 0.0, None  # degenerate QP: a different (feasible) minimiser of the same cost
    why = "infeasible for the QP" if j_law == np.inf else f"cost {j_law:.6g} vs {j_qp:.6g}"
    return margin, Failure(r, f"law u {np.array2string(u_law, precision=6)} differs from the QP's "
                           f"{np.array2string(u_qp, precision=6)} ({why})",
                           list(z), what="sample", other=s)
