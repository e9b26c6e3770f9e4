"""Chebyshev ball and bounding box of a polytope: the two LP-based extents of
``pwactl.geometry`` (``is_empty`` / ``is_full_dim`` are the ball's radius against the
tolerances), correct also in badly scaled coordinates.

DAQP solves first; where its answer is not certified at the set's scale (a thin slab
spanning hundreds of units in state coordinates), the LPs are solved again by HiGHS in a
translated and scaled frame, mapped back exactly (see :func:`chebyshev_ball` and
:func:`bounding_box`).  Re-exported by :mod:`pwactl.geometry.operations`.
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError
from .lp import OPTIMAL, solve_lp, solve_lp_ineq
from .polytope import Polytope
from .tolerances import (BIG, BOX_SCALED_TRUST_TOL, CHEB_BAND_REL, CHEB_FRAME_SCALE,
                         CHEB_RESOLVE_TOL, EMPTY_TOL, FRAME_FLAT_REL, MIN_RADIUS)

__all__ = ["chebyshev_ball", "is_empty", "is_full_dim", "bounding_box", "clear_box_cache",
           "ball_and_box_in_frame"]


def _has_false_zero_row(P: Polytope) -> bool:
    return bool(np.any((np.abs(P.A).max(axis=1, initial=0.0) == 0.0) & (P.b < 0)))


def _cheb_lp(A, b, w=1.0):
    """The Chebyshev LP ``max r  s.t.  A x + w r <= b,  r <= BIG`` (``w``: the rows' norms in
    the metric of the ball, a vector or 1 for unit rows), as ``(c, M, rhs)`` for
    :func:`solve_lp_ineq` (variables ``(x, r)``)."""
    m, n = A.shape
    M = np.empty((m + 1, n + 1))
    M[:m, :n] = A
    M[:m, n] = w
    M[m, :n] = 0.0
    M[m, n] = 1.0
    rhs = np.empty(m + 1)
    rhs[:m] = b
    rhs[m] = BIG
    c = np.zeros(n + 1)
    c[n] = -1.0
    return c, M, rhs


def _solve_cheb(A, b):
    res = solve_lp_ineq(*_cheb_lp(A, b))
    return res if res.status == OPTIMAL else _highs_cheb(A, b)


def _highs_cheb(A, b, w=1.0):
    """The Chebyshev LP by HiGHS; bounded and always feasible: anything but optimal is a
    solver fault."""
    res = solve_lp(*_cheb_lp(A, b, w), backend="highs")
    if res.status != OPTIMAL:
        raise GeometryError(f"Chebyshev LP returned {res.status} (bounded LP, cannot happen)")
    return res


def _cheb_unit(A, res):
    """``|g|_1 / s``: DAQP's Chebyshev radius is certified to the band ``|g|_1 E / s``.

    By weak duality, for multipliers ``lam >= 0`` (rows, then the ``r <= BIG`` row) with
    residual ``g = A' lam`` and ``s = sum(lam)``, every ball ``(x, r)`` in ``P`` has
    ``r <= (b' lam + BIG lam_BIG - g' x) / s``, i.e. at most ``|g|_1 |x|_inf / s`` above DAQP's
    value; DAQP's ``g`` is its proximal term (~1e-6 |x|).  ``|x|`` over the set is estimated by
    ``E = max(1, |x_DAQP|_inf, axis-row bounds)`` in :func:`chebyshev_ball` -- an estimate, not
    a bound: a set without axis rows whose far part DAQP's point does not see can escape it.
    0 when HiGHS answered.
    """
    if res.backend != "daqp" or res.dual is None or res.dual.shape[0] != A.shape[0] + 1:
        return 0.0
    lam = res.dual
    s = float(lam.sum())
    return np.inf if s <= 0.0 else float(np.abs(lam[:-1] @ A).sum()) / s


def _scaling_frame(P: Polytope, lo, hi):
    """``(x0, D)`` with ``x = x0 + D y`` putting ``P`` roughly into ``[-1, 1]^n``, from an axis box
    when every coordinate is bounded by ``±e_j`` rows, else from DAQP's (approximate) box LPs
    (:func:`_frame_of_box`)."""
    if not np.all(np.isfinite(lo) & np.isfinite(hi)):  # (lo, hi): the axis rows' bounds
        lo, hi = _box_lps(np.array(P.A), np.array(P.b))[:2]
    return _frame_of_box(lo, hi)


def _frame_of_box(lo, hi):
    """``(x0, D)``: the centre and half-widths of the box ``[lo, hi]``.  A coordinate with no
    finite extent keeps ``x0_j = 0, D_j = 1``; a flat one (half-width at most
    ``FRAME_FLAT_REL`` times the box's scale) keeps ``x0_j`` and ``D_j = 1``."""
    n = len(lo)
    x0 = np.zeros(n)
    D = np.ones(n)
    with np.errstate(all="ignore"):
        half = 0.5 * np.abs(hi - lo)
        mid = 0.5 * (hi + lo)
    fin = np.isfinite(half) & np.isfinite(mid)
    x0[fin] = mid[fin]
    scale = max(1.0, float(np.abs(mid[fin]).max(initial=0.0)),
                float(half[fin].max(initial=0.0)))
    wide = fin & (half > FRAME_FLAT_REL * scale)
    D[wide] = half[wide]
    return x0, D


def _framed(P: Polytope, x0, D):
    """Rows of ``P`` in ``y`` (``x = x0 + D y``), each scaled by ``1 / |a_i D|``, and those
    factors."""
    Ay = P.A * D[None, :]
    by = P.b - P.A @ x0
    w = np.linalg.norm(Ay, axis=1)
    w[w == 0.0] = 1.0
    return Ay / w[:, None], by / w, w


def _cheb_in_frame(P: Polytope, x0, D):
    """Chebyshev ball of ``P`` in the ORIGINAL metric, solved by HiGHS in ``y``: ``max r`` s.t.
    ``(a_i D) y + r <= b_i - a_i x0`` with each row divided by ``|a_i D|`` (the coefficient of
    ``r`` becomes ``1 / |a_i D|``), so the LP HiGHS sees has unit rows and ``|y| <~ 1``.
    Returns ``(centre, radius)`` in ``x``."""
    Ay, by, w = _framed(P, x0, D)
    n = Ay.shape[1]
    res = solve_lp(*_cheb_lp(Ay, by, 1.0 / w), backend="highs")
    if res.status != OPTIMAL:  # the frame did not help: HiGHS in the original coordinates
        res = _highs_cheb(P.A, P.b)
        return res.x[:n], float(res.x[n])
    return x0 + D * res.x[:n], float(res.x[n])


def chebyshev_ball(P: Polytope):
    """Centre and radius of the largest ball inside ``P``.

    Solves ``max r  s.t.  A x + r <= b,  r <= BIG`` (rows have unit norm).
    The radius is negative when ``P`` is empty (it is then the largest ``r``
    such that shrinking by ``r`` ... i.e. minus the infeasibility depth),
    ~0 for a lower-dimensional set, and ``inf`` when the ball is unbounded
    (the LP hits ``BIG``).

    Notes
    -----
    DAQP solves first.  Its "optimal" radius is certified only to a band
    ``|g|_1 E / sum(lam)`` (:func:`_cheb_unit`: its stationarity residual,
    ~1e-6 |x|, times the scale ``E`` of the coordinates).  In well-scaled
    coordinates that is its usual accuracy; in state units (a slab 1e-6 thin
    spanning hundreds of units) the radius can come out wrong in sign.  So
    when ``E = max(1, |x_DAQP|, axis-row bounds)`` exceeds ``CHEB_FRAME_SCALE``
    and the band exceeds ``CHEB_BAND_REL |r|`` (the radius, e.g. its sign, is
    not known at this scale), the LP is solved again by HiGHS in
    ``x = x0 + D y`` (``x0``, ``D``: centre and half-widths of the axis rows'
    box, else of DAQP's approximate box), rows renormalised, still for the
    ball in the ORIGINAL metric (:func:`_cheb_in_frame`).  That answer
    replaces DAQP's only when the radii differ by more than
    ``CHEB_RESOLVE_TOL``; otherwise DAQP's answer stands bit for bit.  The
    cost in well-scaled coordinates is two vector reductions per call; the
    powertrain synthesis re-solves none of its ~14 700 calls.  ``E`` is an
    estimate, not a bound: a badly scaled set with no axis rows whose far
    part DAQP's point does not see can still escape the check.

    Returns
    -------
    centre : numpy.ndarray, shape (n,)
    radius : float
    """
    n = P.dim
    if _has_false_zero_row(P):
        return np.full(n, np.nan), -np.inf
    m = P.n_rows
    if m == 0:
        return np.zeros(n), np.inf
    res = _solve_cheb(P.A, P.b)
    r = float(res.x[-1])
    x = res.x[:-1]
    Ex = float(np.abs(x).max())
    if r >= 0.5 * BIG or Ex >= 0.5 * BIG:
        return x, np.inf
    # the scale E = max(1, |x|, axis-row bounds) is at most max(1, |x|, |b|): the cheap test first
    Eb = max(Ex, float(np.abs(P.b).max()))
    if Eb > CHEB_FRAME_SCALE:
        unit = _cheb_unit(P.A, res)
        if CHEB_BAND_REL * abs(r) <= unit * Eb:
            lo, hi = _axis_bounds(P)
            bnd = np.abs(np.concatenate([lo, hi]))
            E = max(1.0, Ex, float(bnd[np.isfinite(bnd)].max(initial=0.0)))
            if E > CHEB_FRAME_SCALE and CHEB_BAND_REL * abs(r) <= unit * E:
                xc, rc = _cheb_in_frame(P, *_scaling_frame(P, lo, hi))
                if np.all(np.isfinite(xc)) and abs(rc - r) > CHEB_RESOLVE_TOL:
                    return xc, rc
    return res.x[:-1], r


def is_empty(P: Polytope) -> bool:
    """True when ``P`` has no point: the Chebyshev radius is below ``-EMPTY_TOL``.

    Lower-dimensional sets (radius ~ 0) count as non-empty.
    """
    return chebyshev_ball(P)[1] < -EMPTY_TOL


def is_full_dim(P: Polytope) -> bool:
    """True when ``P`` contains a ball of radius greater than ``MIN_RADIUS``."""
    return chebyshev_ball(P)[1] > MIN_RADIUS


_BOX_CACHE: dict = {}  # id(P) -> (P, lo, hi); holds P so that its id cannot be reused
_BOX_CACHE_SIZE = 1024


def _axis_rows(A):
    """Mask of the rows of ``A`` that are ``±e_j``."""
    return (np.abs(A).max(axis=1, initial=0.0) == 1.0) & (np.count_nonzero(A, axis=1) == 1)


def _axis_bounds(P: Polytope, rows=None):
    """``(lo, hi)`` from the rows of ``P`` that are ``±e_j`` (``rows``, their mask; ±inf where
    there is no such row)."""
    n = P.dim
    hi = np.full(n, np.inf)
    lo = np.full(n, -np.inf)
    if rows is None:
        rows = _axis_rows(P.A)
    if not rows.any():
        return lo, hi
    A, b = P.A[rows], P.b[rows]
    j = np.argmax(np.abs(A), axis=1)
    up = A[np.arange(A.shape[0]), j] > 0
    np.minimum.at(hi, j[up], b[up])
    np.maximum.at(lo, j[~up], -b[~up])
    return lo, hi


def _axis_box(P: Polytope):
    """``(lo, hi)`` read off the rows when every row of ``P`` is ``±e_j`` (else None)."""
    absA = np.abs(P.A)  # the cheap test first: most polytopes fail it at once
    if not (np.all((absA == 0.0) | (absA == 1.0)) and np.all(np.count_nonzero(P.A, axis=1) == 1)):
        return None
    return _axis_bounds(P, np.ones(P.n_rows, dtype=bool))


def clear_box_cache():
    """Forget the cached bounding boxes (call at the start of a unit of work whose LP count
    must not depend on what ran before in the same process)."""
    _BOX_CACHE.clear()


def bounding_box(P: Polytope):
    """Tightest axis-aligned box ``(lo, hi)`` around ``P`` (entries ±inf where unbounded).

    An empty ``P`` (Chebyshev radius below ``-EMPTY_TOL``) gives
    ``lo = +inf, hi = -inf``.  A box (every row ``±e_j``) with ``lo <= hi``
    is read off its rows (exact, no LP); otherwise ``2n`` LPs.  Results are
    cached per polytope object (polytopes are immutable), so repeated calls
    on the same pieces — e.g. the covering tests of synthesis — are free;
    fresh arrays are returned each time.
    """
    key = id(P)
    hit = _BOX_CACHE.get(key)
    if hit is not None and hit[0] is P:
        return hit[1].copy(), hit[2].copy()
    lo, hi = _bounding_box(P)
    if len(_BOX_CACHE) >= _BOX_CACHE_SIZE:
        _BOX_CACHE.clear()
    _BOX_CACHE[key] = (P, lo.copy(), hi.copy())
    return lo, hi


def _box_lps(A, b):
    """DAQP's ``2n`` box LPs ``min ±x_j  s.t.  A x <= b`` on a non-empty set: ``(lo, hi, q, E)``.

    ``E = max(1, |lo|, |hi|)`` over the finite sides (the extent of the set) and ``q``
    the largest certified-band ratio ``|g|_1 E / (1 + |side|)`` over the DAQP-answered sides
    (``g = c + A' lam`` DAQP's stationarity residual: by weak duality the side is known to
    ``|g|_1 |x|_inf``).  ``q`` is computed only when ``E > CHEB_FRAME_SCALE``
    (else 0: DAQP is trusted in well-scaled coordinates, where its ``g ~ 1e-6 |x|`` makes
    ``q`` a few 1e-6 at most).
    """
    m, n = A.shape
    lo = np.empty(n)
    hi = np.empty(n)
    e = np.zeros(n)
    got = []
    for j in range(n):
        e[j] = 1.0
        r = solve_lp_ineq(e, A, b)
        if r.status == OPTIMAL:
            lo[j] = r.fun
            got.append((j, 1.0, r))
        else:
            lo[j] = -np.inf
        e[j] = -1.0
        r = solve_lp_ineq(e, A, b)
        if r.status == OPTIMAL:
            hi[j] = -r.fun
            got.append((j, -1.0, r))
        else:
            hi[j] = np.inf
        e[j] = 0.0
    if not got:
        return lo, hi, 0.0, 1.0
    # the finite sides bound |x| over the set (up to the LPs' accuracy)
    E = max(1.0, float(np.abs(lo).max()), float(np.abs(hi).max()))
    if E == np.inf:
        ext = np.abs(np.concatenate([lo, hi]))
        E = max(1.0, float(ext[np.isfinite(ext)].max(initial=0.0)))
    if E <= CHEB_FRAME_SCALE:
        return lo, hi, 0.0, E
    got = [t for t in got if t[2].backend == "daqp" and t[2].dual is not None
           and t[2].dual.shape[0] == m]
    if not got:
        return lo, hi, 0.0, E
    C = np.zeros((len(got), n))
    C[np.arange(len(got)), [j for j, _, _ in got]] = [sg for _, sg, _ in got]
    G = np.abs(C + np.array([r.dual for _, _, r in got]) @ A).sum(axis=1)
    side = np.abs(np.array([r.fun for _, _, r in got]))
    return lo, hi, float((G / (1.0 + side)).max()) * E, E


def _bounding_box(P: Polytope):
    """See :func:`bounding_box`.

    DAQP's box LPs are trusted when every side's certified band (weak duality with its
    stationarity residual ``g``: the side is known to ``|g|_1 E``, ``E`` the extent of the
    box found) is small and ``lo <= hi``: in coordinates where ``E <= CHEB_FRAME_SCALE``
    (well scaled) DAQP is trusted as it stands; at a larger scale (state units) the band must
    be below ``BOX_SCALED_TRUST_TOL (1 + |side|)``.  Otherwise the
    LPs are solved again by HiGHS in ``x = x0 + D y`` (``x0``, ``D`` the centre and
    half-widths of the axis rows' box, else of DAQP's box), where ``|y| <~ 1``, rows
    renormalised; the box maps back as ``x0 + D lo_y``, ``x0 + D hi_y``.  (DAQP in that frame
    is no better certified: its residual is ~1e-6 |y|; and HiGHS on the original state-unit
    LPs was seen off by 3e-5 at a scale of 500, where the framed LPs are right.)
    """
    n = P.dim
    if P.n_rows:
        box = _axis_box(P)
        if box is not None and np.all(box[0] <= box[1]):
            return box
    if is_empty(P):
        return np.full(n, np.inf), np.full(n, -np.inf)
    if P.n_rows == 0:
        return np.full(n, -np.inf), np.full(n, np.inf)
    A = np.array(P.A)
    b = np.array(P.b)
    lo, hi, q, E = _box_lps(A, b)
    if np.all(lo <= hi) and q <= BOX_SCALED_TRUST_TOL:  # q = 0 when E <= CHEB_FRAME_SCALE
        return lo, hi
    alo, ahi = _axis_bounds(P)
    axis = np.isfinite(alo) & np.isfinite(ahi)
    x0, D = _frame_of_box(np.where(axis, alo, lo), np.where(axis, ahi, hi))
    Ay, by, _ = _framed(P, x0, D)
    e = np.zeros(n)
    for j in range(n):
        e[j] = 1.0
        r = solve_lp(e, Ay, by, backend="highs")
        lo[j] = x0[j] + D[j] * r.fun if r.status == OPTIMAL else -np.inf
        e[j] = -1.0
        r = solve_lp(e, Ay, by, backend="highs")
        hi[j] = x0[j] - D[j] * r.fun if r.status == OPTIMAL else np.inf
        e[j] = 0.0
    return lo, hi


def ball_and_box_in_frame(P: Polytope, x0, D):
    """``(centre, radius, lo, hi)``: the Chebyshev ball of ``P`` (in the ORIGINAL metric) and
    its bounding box, solved in ``y`` with ``x = x0 + D y`` (``D > 0``), a frame the caller
    knows to be well scaled (a problem's own scaling): there DAQP's answers are certified
    as they stand, and a polytope of a badly scaled problem costs no HiGHS re-solve.  An
    unbounded ball, an empty region or a solver fault falls back to :func:`chebyshev_ball`
    (which certifies at the set's own scale)."""
    x0 = np.asarray(x0, dtype=np.float64)
    D = np.asarray(D, dtype=np.float64)
    A, b = P.A, P.b
    Py = Polytope(A * D, b - A @ x0, normalise=False)
    lo_y, hi_y = bounding_box(Py)
    n = P.dim
    res = solve_lp_ineq(*_cheb_lp(Py.A, Py.b, np.linalg.norm(A, axis=1)))
    if res.status == OPTIMAL and np.all(np.isfinite(res.x)) and res.x[n] < 0.5 * BIG:
        centre, radius = x0 + D * res.x[:n], float(res.x[n])
    else:
        centre, radius = chebyshev_ball(P)
    return centre, float(radius), x0 + D * lo_y, x0 + D * hi_y
