"""``robust_decrease``: the one-step decrease of a robust phase, for every vertex model
and the worst disturbance, over whole regions.

A robust phase (``Phase.uncertainty``) claims: from every state of region ``r`` the law's
one input lands *every* model of the hull of the mode's vertex models ``(A_v, B_v, f_v)``,
plus any disturbance ``w`` of the box ``W``, in the region's stored successor piece ``S``
(the target for layer 1).  For a fixed state the successor of a hull model
``sum_v lam_v (A_v x + B_v u + f_v) + w`` is a convex combination of the vertex models'
successors plus ``w``, so the claim holds iff every vertex model's successor lies in the
Pontryagin difference ``S ⊖ W`` (row ``q``: ``b_q - max_{w in W} q'w``, exact for a
box).  This is checked one vertex model at a time, exactly as the nominal ``decrease``:

- a region law (``u = F x + G``): the image ``M_v x + t_v`` (``M_v = A_v + B_v F``,
  ``t_v = B_v G + f_v``) lies in ``S ⊖ W``, one LP per row
  (:func:`pwactl.verify.exact.max_over`);
- a clipped law (one input, piecewise affine on the region): each row of ``S ⊖ W`` with
  the vertex model's ``(A_v, B_v, f_v)`` decided by the normal forms of
  :mod:`pwactl.verify.clipped` (the input does not depend on the model).

``coverage`` then closes the argument as for the nominal decrease (``S`` is covered by the
law's regions of lower layers).  The union fallbacks of the nominal check do not carry
over: a union of sets is not convex, so the vertex models landing in it would not prove the
hull.  A region law whose image leaves ``S`` is still accepted when one single convex set
(the target or one stored lower piece) holds every vertex model's image eroded by ``W``
(pass-only, like the nominal check's first fallback).

A failure is reported only when confirmed: HiGHS's maximiser (inside the region within
``VERIFY_TOL``) whose successor, computed directly as ``A_v x + B_v u(x) + f_v + w*``
with ``w*`` the row's worst corner of ``W`` and ``u(x)`` the law's input (for a clipped law
as the controller evaluates it), violates the row of ``S`` by more than ``VERIFY_TOL``.
The message names the vertex model, the disturbance corner (state units), the row and by
how much (scaled state units, the successor's distance from the facet).
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import erode_by_box
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import VERIFY_TOL

from .clipped import _decide_row, affine_parts, is_clipped, law_input_w, layer_and_mode, normal_forms
from .exact import exact_chebyshev, max_over, outside_depth, rows_certified
from .report import Failure

__all__ = ["is_robust", "robust_decrease_items", "robust_decrease_evaluate", "eroded",
           "worst_corner"]


def is_robust(pd):
    """Whether the phase carries an uncertain plant (vertex models and a disturbance box)."""
    return getattr(pd.phase, "uncertainty", None) is not None


def robust_decrease_items(ctx, phase):
    """One item per law region of a robust phase; none for a nominal one (``decrease``)."""
    pd = ctx.phases[phase]
    return list(range(len(pd.polys))) if is_robust(pd) else []


def eroded(Q, unc):
    """``Q ⊖ W`` (same unit rows, right-hand sides lowered by the box's support)."""
    return Polytope(Q.A, erode_by_box(Q.A, Q.b, unc.w_lo, unc.w_hi), normalise=False)


def worst_corner(q, lo, hi):
    """The corner of the box ``[lo, hi]`` maximising ``q'w`` (the row's worst disturbance)."""
    return np.where(np.asarray(q) > 0, hi, lo)


def _models(ctx, pd, i):
    """The scaled vertex models of mode ``i`` (None when the uncertainty holds none)."""
    vm = pd.phase.uncertainty.vertex_models
    if not 0 <= i < len(vm) or len(vm[i]) == 0:
        return None
    n, m = ctx.problem.n, ctx.problem.m
    return [(np.asarray(A, float).reshape(n, n), np.asarray(B, float).reshape(n, m),
             np.asarray(f, float).reshape(n)) for A, B, f in vm[i]]


def _detail(ctx, pd, v, q, row, gap):
    """The witness's facts beyond the state: vertex model, disturbance corner (state
    units), the violated row of the successor set and by how much (scaled state units)."""
    raw = ctx.raw_problem.phase(pd.name).uncertainty
    w = worst_corner(q, raw.w_lo, raw.w_hi)
    return {"vertex_model": int(v), "disturbance": [float(c) for c in w], "row": int(row),
            "violation": float(gap)}


def _corner_text(ctx, pd, q):
    """The worst disturbance corner of scaled row ``q`` in the file's state units."""
    raw = ctx.raw_problem.phase(pd.name).uncertainty
    w = worst_corner(q, raw.w_lo, raw.w_hi)
    return "[" + ", ".join(f"{v:.6g}" for v in w) + "]"


def _region_input(pd, r, z):
    return pd.law.F[r] @ z + pd.law.G[r]


def robust_decrease_evaluate(ctx, phase, r):
    """Every vertex model's successor of region ``r``, under the law and the worst
    disturbance, lies in the stored successor piece (the target for layer 1)."""
    pd = ctx.phases[phase]
    j, i, bad = layer_and_mode(ctx, pd, r)
    if bad is not None:
        return -np.inf, bad
    models = _models(ctx, pd, i)
    if models is None:
        return -np.inf, Failure(r, f"the phase's uncertainty holds no vertex model of mode {i}")
    unc = pd.phase.uncertainty
    Q = pd.phase.target if j == 1 else pd.successor_set(r)
    clipped = is_clipped(pd)
    if Q is None and (clipped or j == 1):
        return -np.inf, Failure(r, "stored successor index names no piece")
    where = "the target" if j == 1 else f"its successor piece {int(pd.law.successor[r])}"
    if clipped:
        return _clipped(ctx, phase, r, Q, models, where)
    notes = {"unconfirmed": 0, "vertex_models": 0}
    worst, fail = np.inf, None
    if Q is not None:
        Qe = eroded(Q, unc)
        for v, (A, B, f) in enumerate(models):
            M, t = A + B @ pd.law.F[r], B @ pd.law.G[r] + f
            mg = max_over(pd.polys[r], Qe.A @ M, Qe.b - Qe.A @ t, box=pd.box(r),
                          outer=pd.outer(r))
            notes["unconfirmed"] += mg.unconfirmed
            if mg.failed:
                fail = _region_failure(ctx, pd, r, Q, v, (A, B, f), mg, where)
                break
            notes["vertex_models"] += 1
            worst = min(worst, mg.value)
        if fail is None:
            return worst, None, {**notes, "via_successor": 1}
    # one other convex set holding every vertex model's image (a pass-only test)
    if j > 1 and _one_lower_set(ctx, pd, r, j, models, unc):
        notes["vertex_models"] = len(models)
        return 0.0, None, {**notes, "via_lower_pieces": 1}
    if fail is None:
        return -np.inf, Failure(r, "stored successor index names no piece, and no single "
                                "lower piece holds every vertex model's image"), notes
    return fail[0], fail[1], notes


def _region_failure(ctx, pd, r, Q, v, model, mg, where):
    """``(margin, Failure)`` at the maximiser of a row :func:`max_over` confirmed (inside
    the region, the composed row violated), with the disturbed successor of vertex model
    ``v`` computed directly for the message."""
    A, B, f = model
    z = mg.point
    if z is None:  # a constant image row (a zero row of the law's loop): any state
        z = exact_chebyshev(pd.polys[r])[0]
    q = Q.A[mg.row]
    unc = pd.phase.uncertainty
    gap, xp = -float(mg.value), None
    if np.all(np.isfinite(z)):
        xp = A @ z + B @ _region_input(pd, r, z) + f + worst_corner(q, unc.w_lo, unc.w_hi)
        gap = max(gap, float(q @ xp - Q.b[mg.row])) if np.isfinite(gap) else \
            float(q @ xp - Q.b[mg.row])
    wit = [float(c) for c in z] if np.all(np.isfinite(z)) else None
    return -gap, Failure(r, _message(ctx, pd, r, v, q, mg.row, gap, where, xp), wit,
                         other=int(pd.law.successor[r]), detail=_detail(ctx, pd, v, q, mg.row, gap))


def _message(ctx, pd, r, v, q, row, gap, where, xp, how=""):
    j = int(pd.law.layer[r])
    msg = (f"vertex model {v} with the disturbance corner w = {_corner_text(ctx, pd, q)} "
           f"(state units){how} takes the state out of {where}: row {row} violated by "
           f"{gap:.3e} (scaled state units)")
    if j > 1 and xp is not None:
        lows = [pd.phase.target] + [pc.polytope for jj in range(1, j)
                                    for pc in pd.pieces(jj)]
        depth = outside_depth(xp, lows)
        if depth > VERIFY_TOL:
            msg += f"; the successor is outside the target and every lower piece by {depth:.3e}"
    return msg


def _image_box(pd, r, models):
    """Box of the union of the vertex models' images of region ``r`` (interval images of
    its certified box), or (None, None)."""
    box = pd.outer(r)
    if box is None or not (np.all(np.isfinite(box[0])) and np.all(np.isfinite(box[1]))):
        return None, None
    c, h = 0.5 * (box[0] + box[1]), 0.5 * (box[1] - box[0])
    lo, hi = np.full(c.size, np.inf), np.full(c.size, -np.inf)
    for A, B, f in models:
        M, t = A + B @ pd.law.F[r], B @ pd.law.G[r] + f
        centre, half = M @ c + t, np.abs(M) @ h
        lo, hi = np.minimum(lo, centre - half), np.maximum(hi, centre + half)
    return lo, hi


def _one_lower_set(ctx, pd, r, j, models, unc):
    """True when the target or one stored piece of layers ``1 .. j-1`` holds every vertex
    model's image of region ``r`` eroded by ``W`` (proved rows only: nothing is refuted)."""
    lo, hi = _image_box(pd, r, models)
    if lo is None:
        return False
    sets = [pd.phase.target] + [pd.layers.layers[jj][kk].polytope
                                for jj, kk in pd.lower_pieces(j, lo, hi)]
    for S in sets:
        Se = eroded(S, unc)
        if all(rows_certified(pd.polys[r], Se.A @ (A + B @ pd.law.F[r]),
                              Se.b - Se.A @ (B @ pd.law.G[r] + f), pd.box(r), pd.outer(r))
               for A, B, f in models):
            return True
    return False


def _clipped(ctx, phase, r, Q, models, where):
    """A clipped law's rows of ``Q ⊖ W`` for every vertex model (normal forms, exact)."""
    pd = ctx.phases[phase]
    unc = pd.phase.uncertainty
    Qe = eroded(Q, unc)
    forms = normal_forms(affine_parts(ctx, phase, r))
    worst, cent = np.inf, [None]
    stats = {"unconfirmed": 0, "by_term": 0, "by_exact": 0, "exact_lps": 0}
    proved = 0
    for v, (A, B, f) in enumerate(models):
        QA, qc, beta = Qe.A @ A, (Qe.A @ B).reshape(-1), Qe.b - Qe.A @ f
        for q in range(Q.n_rows):
            m, z = _decide_row(ctx, phase, r, QA[q], float(qc[q]), float(beta[q]), forms,
                               VERIFY_TOL, cent, stats)
            worst = min(worst, m)
            if z is not None:
                u = law_input_w(ctx, phase, r, z.reshape(1, -1))[0]
                xp = A @ z + B @ u + f + worst_corner(Q.A[q], unc.w_lo, unc.w_hi)
                gap = float(Q.A[q] @ xp - Q.b[q])
                msg = _message(ctx, pd, r, v, Q.A[q], q, gap, where, xp,
                               " under the clipped, projected input")
                return -gap, Failure(r, msg, [float(c) for c in z],
                                     other=int(pd.law.successor[r]),
                                     detail=_detail(ctx, pd, v, Q.A[q], q, gap)), \
                    {**_notes(stats), "vertex_models": proved}
        proved += 1
    return worst, None, {**_notes(stats), "vertex_models": proved, "via_successor": 1}


def _notes(stats):
    return {"unconfirmed": stats["unconfirmed"], "rows_by_term": stats["by_term"],
            "rows_by_exact": stats["by_exact"], "exact_term_lps": stats["exact_lps"]}
