"""Exact margins: the LP kernel of verify's checks.

Tolerance semantics (every exact check)
---------------------------------------
All checks work in verify's scaled coordinates (:mod:`pwactl.verify.scaled`:
each state axis of the union of the phases' X is ``[-1, 1]``, likewise each
input axis).  A tested claim is a set of rows ``c'x <= d`` over a region ``P``
whose *value* ``c'x - d`` is already a well-scaled violation; :func:`max_over`
takes the rows as given and never re-normalises them:

- a row of a set in scaled state coordinates (domain, X, the target): unit
  norm, so the value is a distance in scaled state units;
- an input bound or mixed (x, u) constraint under the law ``u = F x + G``: the
  row ``[Cx Cu]`` has unit norm in the joint scaled (z, w) space and ``c =
  Cx + Cu F``, ``d = b - Cu G``, so the value is the constraint's own violation
  at ``(x, u(x))`` -- for a bound, a fraction of the input's half-range.
  (Normalising ``c`` instead turned round-off into O(1) "distances" where an
  input saturates and ``c = Cu F ~ 1e-11``.)
- an image row ``q'(M x + t) <= b_q`` of a successor set ``Q``: ``q`` has unit
  norm, so the value is the distance of the successor state from ``Q``'s facet,
  in scaled state units (a singular or contracting ``M`` does not inflate it).

A claim **fails** only when

1. the fast LP (DAQP) finds a margin below ``-VERIFY_TOL``, and
2. an exact re-solve with HiGHS (``backend="highs"``) gives a maximiser, which
   (pulled into the region if it lies outside it at all) is checked by
   direct evaluation: inside the region (every row within ``VERIFY_TOL``)
   and violating the tested row by more than ``VERIFY_TOL``.

The reported margin of a failure is the one evaluated at that witness.
A DAQP margin above ``-VERIFY_TOL`` is accepted only with a dual bound
(weak duality with DAQP's multipliers and the region's box, so an inexact or
slightly infeasible DAQP point can only make the check stricter); without
one, HiGHS decides.  Candidates HiGHS does not confirm count as
``unconfirmed`` (a note) and are not failures.  ``docs/verify.md`` lists the
units check by check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.lp import INFEASIBLE, OPTIMAL, UNBOUNDED, solve_lp
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import BIG, VERIFY_TOL

__all__ = ["Margin", "Hole", "confirmed_hole", "rows_certified", "max_over", "box_slack", "exact_chebyshev", "pull_inside",
           "inside_depth", "outside_depth", "VERIFY_TOL"]


@dataclass
class Margin:
    """Worst slack of a set of rows over a region.

    Attributes
    ----------
    value : float
        ``min_k (d_k - max_{x in P} c_k'x)``, rows as given (``+inf`` without
        rows, ``-inf`` when unbounded).
    row : int
        Row attaining it (-1 without rows).
    point : numpy.ndarray or None
        A maximiser of that row (the checked witness when ``failed``).
    failed : bool
        True only when confirmed exactly (see the module docstring).
    unconfirmed : int
        Candidate rows (DAQP margin < -VERIFY_TOL) that HiGHS did not confirm.
    """

    value: float
    row: int = -1
    point: np.ndarray | None = None
    failed: bool = False
    unconfirmed: int = 0


def exact_chebyshev(P: Polytope):
    """Chebyshev centre and radius of ``P`` by HiGHS (``-inf`` radius when empty)."""
    n, m = P.dim, P.n_rows
    if m == 0:
        return np.zeros(n), np.inf
    norms = np.linalg.norm(P.A, axis=1)
    A = np.hstack([P.A, norms[:, None]])
    ub = np.full(n + 1, np.inf)
    ub[n] = BIG
    c = np.zeros(n + 1)
    c[n] = -1.0
    res = solve_lp(c, A, P.b, ub=ub, backend="highs")
    if res.status == INFEASIBLE:  # only a false zero row makes this LP infeasible
        return np.full(n, np.nan), -np.inf
    x = res.x
    if x[n] >= 0.5 * BIG:
        return x[:n], np.inf
    return x[:n], float(x[n])


def inside_depth(P: Polytope, x):
    """``max_k (A_k x - b_k)``: <= 0 inside ``P`` (a distance: unit rows)."""
    if P.n_rows == 0:
        return -np.inf
    return float(np.max(P.A @ x - P.b))


def outside_depth(x, sets):
    """Distance-like depth by which ``x`` is outside *every* set: ``min_Q max_k (A_k x - b_k)``
    (> 0: outside all of them; ``+inf`` for no sets)."""
    return min((inside_depth(Q, x) for Q in sets), default=np.inf)


def pull_inside(P: Polytope, x, centre=None, radius=None):
    """``x`` moved towards the Chebyshev centre just far enough to satisfy every row of ``P``
    (in exact arithmetic): ``c + rho / (rho + v) (x - c)`` where ``v`` is the violation."""
    v = inside_depth(P, x)
    if v <= 0:
        return x
    if centre is None:
        centre, radius = exact_chebyshev(P)
    if not (np.isfinite(radius) and radius > 0 and np.all(np.isfinite(centre))):
        return x
    return centre + (radius / (radius + v)) * (x - centre)


def _dual_bound(P, c, res, box):
    """Upper bound of ``max c'x`` over ``P`` from the LP's multipliers (weak duality):
    ``c'x = lam'Ax - r'x <= lam'b + sum |r_i| B_i`` for any ``lam >= 0``, with
    ``r = A'lam - c`` and ``|x_i| <= B_i`` on the box.  DAQP's multipliers carry
    residuals of its own tolerance, so ``lam`` is re-fitted by non-negative least
    squares on their support (any ``lam >= 0`` gives a valid bound)."""
    from scipy.optimize import nnls

    lam = res.dual
    if lam is None or box is None or lam.shape[0] != P.n_rows:
        return np.inf
    lo, hi = box
    B = np.maximum(np.abs(lo), np.abs(hi)) + 1.0
    if not np.all(np.isfinite(B)):
        return np.inf
    best = np.inf
    J = np.flatnonzero(lam > 0)
    fits = [np.maximum(lam, 0.0)]
    if J.size:
        fit = np.zeros_like(lam)
        fit[J] = nnls(P.A[J].T, c)[0]
        fits.append(fit)
    for lm in fits:
        r = P.A.T @ lm - c
        best = min(best, float(lm @ P.b + np.abs(r) @ B))
    return best


def _fast_max(P, c):
    res = solve_lp(-c, P.A, P.b)
    return res


def box_slack(C, d, outer):
    """``d - max_{x in box} C x`` per row: lower bounds of the slacks over any set
    inside the box ``outer = (lo, hi)`` (``-inf`` where the box is unbounded)."""
    lo, hi = outer
    Cp, Cm = np.maximum(C, 0.0), np.minimum(C, 0.0)
    with np.errstate(invalid="ignore"):
        up = Cp @ np.where(np.isfinite(hi), hi, 0.0) + Cm @ np.where(np.isfinite(lo), lo, 0.0)
    unb = ((Cp > 0) & ~np.isfinite(hi)[None, :]).any(axis=1) | \
        ((Cm < 0) & ~np.isfinite(lo)[None, :]).any(axis=1)
    return np.where(unb, -np.inf, d - up)


def max_over(P: Polytope, C, d, box=None, tol=VERIFY_TOL, outer=None, stop_at_failure=True):
    """Worst slack of ``C x <= d`` (rows as given) over ``P``, failures confirmed exactly.

    Parameters
    ----------
    P : Polytope
        The region (unit rows).
    C, d : array_like
        Tested rows, in the unit the caller measures violations in (see the
        module docstring); not re-normalised.
    box : (lo, hi) or None
        A box containing ``P`` (for the dual certificate of a passing row);
        without it every row whose fast margin is not certified goes to HiGHS.
    tol : float
        ``VERIFY_TOL`` (see the module docstring).
    outer : (lo, hi) or None
        A box *certified* to contain ``P`` (:func:`pwactl.verify.context.certified_bbox`).
        Rows are then taken in the order of their box slack (:func:`box_slack`, a
        lower bound of the true slack) and the loop stops at the first row whose
        box slack is ``>= -tol`` and ``>=`` the worst margin found so far: every
        remaining row provably holds and cannot lower the margin, so the result
        is the one of the full loop, with far fewer LPs.

    stop_at_failure : bool
        Stop at the first row whose failure is confirmed (rows in the order of
        their box slack when ``outer`` is given: the likeliest violations
        first); the margin is then that row's, a certified violation, not
        necessarily the worst one.  False: every row, the worst margin.

    Returns
    -------
    Margin
    """
    C = np.atleast_2d(np.asarray(C, dtype=np.float64))
    d = np.asarray(d, dtype=np.float64).reshape(-1)
    out = Margin(np.inf)
    if C.shape[0] == 0:
        return out
    if P.n_rows == 0:
        if np.any(C):
            return Margin(-np.inf, int(np.flatnonzero(np.any(C, axis=1))[0]), None, True)
    cent = None
    confirmed = []
    order, sbox = range(C.shape[0]), None
    if outer is not None:
        sbox = box_slack(C, d, outer)
        order = np.argsort(sbox, kind="stable")
    for k in order:
        if confirmed and stop_at_failure:
            break  # a certified failure with its witness ends the claim (verify's time bound)
        if sbox is not None and sbox[k] >= -tol and sbox[k] >= out.value:
            break  # this row and all later ones hold and cannot lower the margin
        c = C[k]
        if not np.any(c):
            slack, x = d[k], None
            if slack < -tol:
                confirmed.append((slack, k, None))
            elif slack < out.value:
                out.value, out.row, out.point = slack, k, None
            continue
        res = _fast_max(P, c)
        if res.status == INFEASIBLE:  # empty region: the row holds vacuously (regions check fails)
            continue
        if res.status == OPTIMAL:
            slack = d[k] - float(c @ res.x)
            certified = d[k] - _dual_bound(P, c, res, box)
            if certified >= -tol:
                # weak duality proves the row; DAQP's point may lie outside the region by its
                # own tolerance, which a large row (a law gain ~1e3) magnifies past -tol: then
                # the certified bound is the margin
                slack = slack if slack >= -tol else certified
                if slack < out.value:
                    out.value, out.row, out.point = slack, k, res.x
                continue
        # candidate failure, uncertified pass or unbounded: the exact LP decides
        ex = solve_lp(-c, P.A, P.b, backend="highs")
        if ex.status == INFEASIBLE:
            continue
        if ex.status == UNBOUNDED:
            confirmed.append((-np.inf, k, None))
            continue
        if cent is None:
            cent = exact_chebyshev(P)
        x = pull_inside(P, ex.x, *cent)
        slack = d[k] - float(c @ x)
        if slack < -tol and inside_depth(P, x) <= tol:
            confirmed.append((slack, k, x))
            continue
        if res.status == OPTIMAL and d[k] - float(c @ res.x) < -tol:
            out.unconfirmed += 1
        slack = max(slack, d[k] - float(c @ ex.x))
        if slack < out.value:
            out.value, out.row, out.point = slack, k, x
    if confirmed:
        slack, k, x = min(confirmed, key=lambda t: t[0])
        return Margin(slack, k, x, True, out.unconfirmed)
    return out


def rows_certified(P: Polytope, C, d, box, outer, tol=VERIFY_TOL):
    """True when every row of ``C x <= d`` (within ``tol``) is *proved* over ``P`` without the
    exact LP: by the certified outer box's slack, or by DAQP with its weak-duality bound;
    False at the first row neither proves (nothing is confirmed: a pass-only test)."""
    C = np.atleast_2d(np.asarray(C, dtype=np.float64))
    d = np.asarray(d, dtype=np.float64).reshape(-1)
    sbox = box_slack(C, d, outer) if outer is not None else np.full(len(d), -np.inf)
    for k in np.argsort(sbox, kind="stable"):
        if sbox[k] >= -tol:
            return True  # this row and the later ones hold on the outer box
        res = _fast_max(P, C[k])
        if res.status != OPTIMAL or d[k] - _dual_bound(P, C[k], res, box) < -tol:
            return False
    return True


@dataclass
class Hole:
    """Outcome of :func:`confirmed_hole`.

    Attributes
    ----------
    point : numpy.ndarray or None
        A confirmed uncovered point (None: none found).
    depth : float
        Its depth outside every covering set (``-inf`` without a point).
    unconfirmed : int
        Uncovered pieces of the covering search whose trial points no check confirmed.
    undecided : bool
        The search reached its work bound (:mod:`pwactl.verify.cover_search`) before it
        either confirmed a hole or finished: the claim is neither proved nor refuted.
    visits : int
        Pieces the search visited.
    load : float
        ``visits`` as a fraction of the search's cap.
    cap : int
        The search's cap of visited pieces.
    """

    point: np.ndarray | None
    depth: float = -np.inf
    unconfirmed: int = 0
    undecided: bool = False
    visits: int = 0
    load: float = 0.0
    cap: int = 0


_TRIALS = 16  # random trial points per uncovered piece, after its Chebyshev centre


def confirmed_hole(P: Polytope, Qs, depth, tol=VERIFY_TOL, cap=None) -> Hole:
    """A confirmed point of ``P`` not covered by ``∪ Qs``, found by one bounded search.

    The covering search (:class:`pwactl.verify.cover_search.Search`) yields the
    uncovered pieces of ``P`` one by one; a hole is reported only at a point ``x``
    checked by direct evaluation: inside ``P`` within ``tol`` and ``depth(x) > tol``
    (the caller's distance outside every covering set).  Tried per piece: its exact
    Chebyshev centre, then ``_TRIALS`` seeded points of its inscribed ball.  The walk
    ends at the first confirmed point, when it has seen every uncovered piece (none
    confirmed: a cover up to ``tol``; ``unconfirmed`` counts those pieces), or at its
    work bound (``undecided``).
    """
    from .cover_search import Search, WorkBoundReached

    search = Search(P, Qs, cap=cap)
    rng = np.random.default_rng(0)
    unconfirmed = 0

    def check(x):
        if x is None or not np.all(np.isfinite(x)) or inside_depth(P, x) > tol:
            return None
        dx = depth(x)
        return dx if dx > tol else None

    try:
        for D in search.uncovered():
            c, r = exact_chebyshev(D)
            trials = [c]
            if np.isfinite(r) and r > 0 and np.all(np.isfinite(c)):
                for _ in range(_TRIALS):
                    v = rng.standard_normal(P.dim)
                    v *= 0.9 * r * rng.uniform() ** (1.0 / P.dim) / max(np.linalg.norm(v), 1e-300)
                    trials.append(c + v)
            for x in trials:
                dx = check(x)
                if dx is not None:
                    return Hole(np.asarray(x, dtype=np.float64), dx, unconfirmed,
                                visits=search.visits, load=search.load, cap=search.cap)
            unconfirmed += 1
    except WorkBoundReached:
        return Hole(None, -np.inf, unconfirmed, True, search.visits, search.load, search.cap)
    return Hole(None, -np.inf, unconfirmed, visits=search.visits, load=search.load, cap=search.cap)
