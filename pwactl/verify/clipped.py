"""Exact ``inputs`` and ``decrease`` of a clipped law (one input), over whole regions.

On region ``r`` the controller applies ``u = P_U(x)(clip_b(g))``: the gain
``g = F x + G`` clipped by the stored bounds (``clip_b(g) = min(max(g, Lb), Hb)``,
``Lb`` / ``Hb`` the largest lower / smallest upper stored bound, :func:`law_inputs`),
then projected onto the admissible inputs ``U(x) = [Lu(x), Hu(x)]`` of the
phase's rows with an input part (box and mixed rows).  For one input the
projection onto a non-empty interval is ``min(max(v, Lu), Hu)``, so ``u`` is a
lattice polynomial in affine functions of the scaled state, and distributivity
gives both normal forms exactly, whether or not the bounds are consistent:

    u = min( max({g} ∪ Lb ∪ Lu),  max({h} ∪ Lu) for h in Hb,  h for h in Hu )   (min-form)
    u = max( min({a} ∪ Hb ∪ Hu) for a in {g} ∪ Lb,  min({l} ∪ Hu) for l in Lu )  (max-form)

A successor row ``α z + c u <= β`` (recomputed here from the stored model and
pieces) is then decided by LPs over the region:

- proof (cheap): for ``c >= 0`` any min-form term ``max(S) >= u`` whose rows
  ``α z + c s <= β`` (s in S) all hold proves it; for ``c < 0`` a max-form term
  ``min(S) <= u`` likewise.  The row's own stored bound (or the input box, where
  the bound was pruned) is such a term, usually proved by the region's certified
  box alone.
- exact (when no tried term proves it): ``max_R (α z + c u) = max over the terms
  T of the other form of max_R min_{s in T} (α z + c s)``, one LP per term
  (hypograph variable; DAQP with its dual bound, else HiGHS).  A value above ``VERIFY_TOL`` is a failure only at a
  witness checked by evaluating the law as the controller does
  (:func:`pwactl.law.table.law_inputs`, then the projection).

``inputs`` reduces to ``U(x)`` non-empty on the region (the projection then
puts u in it; the projection being the interval clip, ``decrease`` rests on
this): one LP per pair of a lower and an upper row of ``U(x)``.  Units:
a successor row's value is the distance of the successor state from the facet
(unit rows in scaled state coordinates, as for region laws); an ``inputs`` pair's
value is the weighted mean of the two rows' scaled violations, which every
input violates one of by at least that much.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.lp import INFEASIBLE, OPTIMAL, UNBOUNDED, solve_lp
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import VERIFY_TOL, ZERO_ROW_TOL
from pwactl.errors import SolverError

from .exact import _dual_bound, _fast_max, box_slack, exact_chebyshev, inside_depth, pull_inside
from .report import Failure

__all__ = ["is_clipped", "law_input_w", "affine_parts", "normal_forms", "clipped_inputs_evaluate",
           "clipped_decrease_evaluate"]

#: proof terms tried per successor row before the exact LPs decide it
_TRIED_TERMS = 2


def is_clipped(pd):
    """Whether the phase's law is a clipped law (stored input bounds)."""
    return getattr(pd.law, "bounds", None) is not None


def _admissible(ctx, pd):
    """The phase's admissible-input projection (raw constraints, verify's scaling), cached."""
    if pd._inputs is None:
        from pwactl.locate.inputs import AdmissibleInputs

        raw = ctx.raw_problem.phase(pd.name)
        pd._inputs = AdmissibleInputs(raw.constraints, ctx.raw_problem.n, ctx.raw_problem.m,
                                      ctx.scaling)
    return pd._inputs


def law_input_w(ctx, phase, r, Z):
    """The law's input at scaled states ``Z`` (N, n) of region ``r`` as the controller
    computes it (:func:`~pwactl.law.table.law_inputs` in the file's units, then the
    projection onto ``U(x)``), in scaled inputs ``w`` (N, m); NaN where ``U(x)`` is empty."""
    from pwactl.law.table import law_inputs

    pd = ctx.phases[phase]
    sc = ctx.scaling
    Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
    X = sc.to_x(Z)
    U = law_inputs(ctx.raw_laws[phase], np.full(len(X), int(r), dtype=np.int64), X)
    U, _ok = _admissible(ctx, pd).project(Z, U)
    return (U - sc.cu) / sc.su


def _input_rows(ctx, pd):
    """The rows of the scaled (z, w) constraints with an input part: ``(Cx, cu, c)``
    (one input), the rows of ``U(x)``; cached per phase."""
    if pd._urows is None:
        n = ctx.problem.n
        C = pd.phase.constraints
        A, b = np.asarray(C.A, dtype=np.float64), np.asarray(C.b, dtype=np.float64)
        cu = A[:, n]
        involves = np.abs(cu) > ZERO_ROW_TOL * np.maximum(np.linalg.norm(A, axis=1), 1.0)
        pd._urows = (A[involves, :n], cu[involves], b[involves])
    return pd._urows


def affine_parts(ctx, phase, r):
    """The affine functions ``w = a z + b`` (scaled) the law's input on region ``r`` is
    made of: ``{"g", "Lb", "Hb", "Lu", "Hu"}`` -> ``(a (k, n), b (k,))``: the gain, the
    stored lower / upper bounds and the lower / upper rows of ``U(x)``."""
    pd = ctx.phases[phase]
    n = ctx.problem.n
    law = pd.law
    Fb, Gb, side = law.bounds.rows_of(r)
    Fb = np.asarray(Fb, dtype=np.float64).reshape(-1, n)
    Gb = np.asarray(Gb, dtype=np.float64).reshape(-1)
    Cx, cu, c = _input_rows(ctx, pd)
    ua, ub = -Cx / cu[:, None], c / cu  # cu w <= c - Cx z
    return {"g": (np.asarray(law.F[r], dtype=np.float64).reshape(1, n),
                  np.asarray(law.G[r], dtype=np.float64).reshape(1)),
            "Lb": (Fb[side < 0], Gb[side < 0]), "Hb": (Fb[side > 0], Gb[side > 0]),
            "Lu": (ua[cu < 0], ub[cu < 0]), "Hu": (ua[cu > 0], ub[cu > 0])}


def normal_forms(parts):
    """``(funcs_a, funcs_b, minform, maxform)``: all affine functions stacked
    (``w = funcs_a @ z + funcs_b``) and the two normal forms of the module docstring as
    lists of ``(head, members)`` (index arrays into the functions; min-form:
    ``u = min_S max(S)``, max-form: ``u = max_S min(S)``).  A term's head is the
    function it is named after (a stored bound heads exactly one term of each form),
    the one the proof tries by its own slack."""
    names = ("g", "Lb", "Hb", "Lu", "Hu")
    idx, k = {}, 0
    for nm in names:
        cnt = parts[nm][1].size
        idx[nm] = np.arange(k, k + cnt)
        k += cnt
    fa = np.vstack([parts[nm][0] for nm in names])
    fb = np.concatenate([parts[nm][1] for nm in names])
    g, Lb, Hb, Lu, Hu = (idx[nm] for nm in names)
    minform = [(int(g[0]), np.concatenate([g, Lb, Lu]))] + \
        [(int(h), np.concatenate([[h], Lu])) for h in Hb] + [(int(h), np.array([h])) for h in Hu]
    maxform = [(int(a), np.concatenate([[a], Hb, Hu])) for a in np.concatenate([g, Lb])] + \
        [(int(lo), np.concatenate([[lo], Hu])) for lo in Lu]
    return fa, fb, minform, maxform


def _proved_slack(P, C, d, box, sbox, tol):
    """A certified lower bound of ``min_k (d_k - max_P C_k z)`` when it is ``>= -tol``
    (box slack or DAQP with its weak-duality bound), else None (not proved)."""
    worst = np.inf
    for k in np.argsort(sbox, kind="stable"):
        if sbox[k] >= -tol:
            worst = min(worst, float(sbox[k]))
            continue
        res = _fast_max(P, C[k])
        if res.status != OPTIMAL:
            return None
        s = d[k] - _dual_bound(P, C[k], res, box)
        if s < -tol:
            return None
        worst = min(worst, float(s))
    return worst


#: lower limit put on the hypograph variable: a term whose value is below it passes anyway
_T_FLOOR = -10.0


def _max_min(P, C, d, box, sbox, tol):
    """``max_{z in P} min_k (C_k z - d_k)`` (hypograph variable ``t``, floored at
    ``_T_FLOOR``): ``(value, z)``.  A DAQP optimum with a weak-duality bound ``<= tol``
    is accepted (``value`` is that bound, ``z`` None); otherwise HiGHS gives the value and
    its maximiser.  ``-inf`` when ``P`` is empty."""
    n = P.dim
    k = C.shape[0]
    A = np.vstack([np.hstack([P.A, np.zeros((P.n_rows, 1))]), np.hstack([-C, np.ones((k, 1))]),
                   np.eye(1, n + 1, n) * -1.0])
    b = np.concatenate([P.b, -d, [-_T_FLOOR]])
    lifted = Polytope(A, b, normalise=False)
    cost = np.eye(1, n + 1, n).reshape(-1)  # maximise t
    if box is not None:
        t_hi = float(np.min(-sbox)) if np.all(np.isfinite(sbox)) else np.inf
        lbox = (np.append(box[0], _T_FLOOR), np.append(box[1], max(t_hi, _T_FLOOR)))
        res = _fast_max(lifted, cost)
        if res.status == OPTIMAL:
            bound = _dual_bound(lifted, cost, res, lbox)
            if bound <= tol:
                return bound, None
    res = solve_lp(-cost, A, b, backend="highs")
    if res.status == INFEASIBLE:
        return -np.inf, None
    if res.status == UNBOUNDED:
        return np.inf, None
    if res.status != OPTIMAL:
        raise SolverError(f"clipped-law row LP: status {res.status}")
    return -float(res.fun), np.asarray(res.x[:n], dtype=np.float64)


def _row_value(ctx, phase, r, z, alpha, c, beta):
    """``α z + c u(z) - β`` with the law's real input at ``z`` (NaN when U(x) is empty)."""
    w = law_input_w(ctx, phase, r, z.reshape(1, -1))[0, 0]
    return float(alpha @ z + c * w - beta)


def _decide_row(ctx, phase, r, alpha, c, beta, forms, tol, cent, stats):
    """Decide ``α z + c u(z) <= β`` over region ``r``: ``(margin, witness or None)``; a
    witness only for a confirmed violation.  ``stats`` counts the rows decided by a proof
    term, by the exact terms, and the unconfirmed candidates."""
    pd = ctx.phases[phase]
    P = pd.polys[r]
    fa, fb, minform, maxform = forms
    C = alpha[None, :] + c * fa  # the row's value at w = s(z) is C_s z - d_s
    d = beta - c * fb
    outer, box = pd.outer(r), pd.box(r)
    sbox = box_slack(C, d, outer) if outer is not None else np.full(d.size, -np.inf)
    proof, exact = (minform, maxform) if c >= 0 else (maxform, minform)
    # the term headed by the function with the best slack first: the row's own stored
    # bound (its value is the constant margin) or, where that was pruned, the input box
    heads = np.array([sbox[h] for h, _S in proof])
    for t in np.argsort(-heads, kind="stable")[:_TRIED_TERMS]:
        S = proof[t][1]
        sl = _proved_slack(P, C[S], d[S], box, sbox[S], tol)
        if sl is not None:
            stats["by_term"] += 1
            return sl, None
    stats["by_exact"] += 1
    best, zbest = -np.inf, None
    for _h, S in exact:  # the exact value: the worst term of the other form
        v, z = _max_min(P, C[S], d[S], box, sbox[S], tol)
        stats["exact_lps"] += 1
        if v > best:
            best, zbest = v, z
    if best == np.inf:
        raise SolverError("clipped-law row LP unbounded over a region (regions check)")
    if best <= tol or zbest is None:
        return -best, None
    if cent[0] is None:
        cent[0] = exact_chebyshev(P)
    for z in (zbest, pull_inside(P, zbest, *cent[0])):
        if inside_depth(P, z) <= tol:
            v = _row_value(ctx, phase, r, z, alpha, c, beta)
            if v > tol:
                return -v, z
    stats["unconfirmed"] += 1
    return -best, None


def layer_and_mode(ctx, pd, r):
    """``(layer, mode index, Failure or None)`` of region ``r``: a decrease claim needs a
    layer of at least 1 and a mode the problem has."""
    j, i = int(pd.law.layer[r]), int(pd.law.mode[r])
    if j < 1:
        return j, i, Failure(r, f"layer index {j} < 1")
    if not 0 <= i < len(ctx.problem.modes):
        return j, i, Failure(r, "no dynamics for the region (bad mode index)")
    return j, i, None


def clipped_decrease_evaluate(ctx, phase, r):
    """Every state of region ``r`` lands, under its mode and the law's real input, in
    its stored successor piece (the target for layer 1): every row of that set decided
    as in the module docstring; the first confirmed violation fails with its witness."""
    pd = ctx.phases[phase]
    j, i, bad = layer_and_mode(ctx, pd, r)
    if bad is not None:
        return -np.inf, bad
    Q = pd.phase.target if j == 1 else pd.successor_set(r)
    if Q is None:
        return -np.inf, Failure(r, "stored successor index names no piece")
    md = ctx.problem.modes[i]
    forms = normal_forms(affine_parts(ctx, phase, r))
    QA = Q.A @ md.A
    qc = (Q.A @ md.B).reshape(-1)
    beta = Q.b - Q.A @ md.f
    worst, cent = np.inf, [None]
    stats = {"unconfirmed": 0, "by_term": 0, "by_exact": 0, "exact_lps": 0}
    for q in range(Q.n_rows):
        m, z = _decide_row(ctx, phase, r, QA[q], float(qc[q]), float(beta[q]), forms,
                           VERIFY_TOL, cent, stats)
        worst = min(worst, m)
        if z is not None:
            where = "the target" if j == 1 else f"its successor piece {int(pd.law.successor[r])}"
            msg = (f"the law's input (clipped, projected) takes the state out of {where}: "
                   f"row {q} violated by {-m:.3e} (scaled state units)")
            return m, Failure(r, msg, [float(v) for v in z], other=int(pd.law.successor[r])), \
                _notes(stats)
    return worst, None, {**_notes(stats), "via_successor": 1}


def _notes(stats):
    return {"unconfirmed": stats["unconfirmed"], "rows_by_term": stats["by_term"],
            "rows_by_exact": stats["by_exact"], "exact_term_lps": stats["exact_lps"]}


def clipped_inputs_evaluate(ctx, phase, r):
    """The law's input, projected onto ``U(x)``, is admissible on the whole region iff
    ``U(x)`` is non-empty there: for every pair of a lower row ``i`` (input coefficient
    ``cu_i < 0``) and an upper row ``k`` of ``U(x)`` the combination that eliminates
    the input, ``(cu_k v_i + |cu_i| v_k) / (cu_k + |cu_i|) <= 0`` (``v``: the unit rows'
    violations), holds on the region (a constant for a box)."""
    pd = ctx.phases[phase]
    Cx, cu, c = _input_rows(ctx, pd)
    lo, hi = np.flatnonzero(cu < 0), np.flatnonzero(cu > 0)
    if lo.size == 0 or hi.size == 0:
        return np.inf, None, {"by_projection": 1}
    I, K = np.repeat(lo, hi.size), np.tile(hi, lo.size)
    wi, wk = cu[K], -cu[I]  # weights: the input's coefficients cancel
    s = wi + wk
    C = (wi[:, None] * Cx[I] + wk[:, None] * Cx[K]) / s[:, None]
    d = (wi * c[I] + wk * c[K]) / s
    from .exact import max_over

    mg = max_over(pd.polys[r], C, d, box=pd.box(r), outer=pd.outer(r))
    notes = {"unconfirmed": mg.unconfirmed, "by_projection": 1}
    if mg.failed:
        x = mg.point
        if x is None:
            x = exact_chebyshev(pd.polys[r])[0]
        pair = (int(I[mg.row]), int(K[mg.row]))
        wit = [float(v) for v in x] if np.all(np.isfinite(x)) else None
        return mg.value, Failure(r, f"no admissible input: input rows {pair[0]} (lower) and "
                                 f"{pair[1]} (upper) conflict by {-mg.value:.3e} (scaled "
                                 f"constraint units)", wit), notes
    return mg.value, None, notes
