"""The compact law of a one-input phase: the one-step QP's minimiser, clipped.

For a piece ``S`` (mode ``i``, successor piece ``P`` moved in by the phase's
margin) and one input, the one-step QP of :mod:`pwactl.law.region_law` is

    min_w  ½ h w² + (f + F z) w   s.t.   a_r w <= b_r + B_r z   (every row r)

with ``h > 0``: a convex parabola in the scalar ``w`` over an interval.  Its
minimiser is the unconstrained one, ``w_u(z) = -(f + F z) / h``, clipped to the
interval the rows allow at ``z``:

    w*(z) = min( max(w_u(z), max_{a_r < 0} l_r(z)),  min_{a_r > 0} h_r(z) ),
    l_r(z), h_r(z) = (b_r + B_r z) / a_r,

exactly the mp-QP's optimiser at every ``z`` of ``S`` (where the interval is
non-empty, which is what ``S`` lying in the pre-set means), with no critical
regions: the law of a piece is one affine gain and the bounds of its rows.
The rows are the successor's (under the mode's dynamics) and the phase's
constraints.  The evaluation projects every law's input onto the admissible
inputs (docs/hdf5-layout.md, Evaluation semantics), so a bound that never
comes inside the input box on ``S`` by more than ``BOUND_PRUNE_TOL`` (one LP
over ``S``) is never the active one and is not stored; the input box's own
rows are such bounds.  A bound that another bound of the same side beats by
``BOUND_PRUNE_TOL`` everywhere on ``S`` (a lower bound below another one, an upper
bound above another one; one LP over ``S`` per pair) is never the active one either and is not stored (:func:`_undominated`).

Everything is computed in the scaled coordinates of
:class:`pwactl.scaling.Scaling`; the gain and the bounds are stored in the
user's units, like the region law's ``F`` and ``G``.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.lp import OPTIMAL, UNBOUNDED, solve_lp, solve_lp_ineq
from pwactl.geometry.errors import SolverError
from pwactl.geometry.operations import chebyshev_ball, minimal
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import BIG, BOUND_PRUNE_TOL, PAIR_CUT_CHECK, PAIR_CUT_TOL, REDUNDANT_TOL, VERTEX_MIN_RADIUS, ZERO_ROW_TOL

__all__ = ["clipped_piece_law", "input_box"]


def input_box(C, n):
    """``(w_lo, w_hi)``: the bounds of the scaled input that the input-only rows of the
    scaled joint constraints ``C`` give (one input; ±inf where none bounds it)."""
    Cx, Cu, c = C.A[:, :n], C.A[:, n], C.b
    scale = np.maximum(np.linalg.norm(C.A, axis=1), 1.0)
    only_u = (np.linalg.norm(Cx, axis=1) <= ZERO_ROW_TOL * scale) & (np.abs(Cu) > ZERO_ROW_TOL * scale)
    up = only_u & (Cu > 0)
    lo = only_u & (Cu < 0)
    w_hi = float(np.min(c[up] / Cu[up])) if np.any(up) else np.inf
    w_lo = float(np.max(c[lo] / Cu[lo])) if np.any(lo) else -np.inf
    return w_lo, w_hi, only_u


def _reaches(sign, coef, const, piece_z, limit):
    """Whether the bound ``coef z + const`` (upper when ``sign > 0``) comes inside the
    input limit ``limit`` somewhere on the scaled piece: one LP over the piece."""
    if not np.isfinite(limit):
        return True
    extreme = const
    if np.any(coef != 0.0):  # upper: min (coef z + const) ; lower: max (coef z + const)
        A, b = np.ascontiguousarray(piece_z.A), np.ascontiguousarray(piece_z.b)
        res = solve_lp_ineq(sign * coef, A, b)
        if res.status == OPTIMAL and sign * (limit - (sign * res.fun + const)) > BOUND_PRUNE_TOL:
            return True  # keeping a bound is always sound; only dropping one needs HiGHS
        # dropping is the unsafe direction: DAQP's optimum on badly scaled bounds (rows of
        # norm ~1e5 were seen off by 1.8) is not trusted for it
        res = solve_lp(sign * coef, A, b, backend="highs")
        if res.status != OPTIMAL:
            raise SolverError(f"bound LP over a law piece: status {res.status}")
        extreme = sign * res.fun + const
    return sign * (limit - extreme) > BOUND_PRUNE_TOL


def _undominated(coefs, consts, sides, piece_z):
    """Which bounds (``w <= coef z + const`` where ``side > 0``, ``>=`` where ``side < 0``)
    another bound does not dominate on the scaled piece: (q,) bool.

    Bound ``i`` is dominated by ``k`` of its side when ``s (b_i - b_k) >= BOUND_PRUNE_TOL``
    on the whole piece (``s = side``, ``b = coef z + const``: a lower bound below another,
    an upper bound above another): the clip is the same function at every state, also
    where the bounds admit no input.  Bounds the unconstrained minimiser dominates are
    kept: the stored bounds alone keep every state's successor in its piece, whatever the
    gain (``pwactl verify`` relies on this for a damaged gain), and an upper bound above
    the gain is still the active one where a lower bound exceeds it, which round-off
    leaves in the region.  Domination by that margin is a strict order, so every
    dominated bound is dropped at once (a chain of them ends at a kept one).  The piece's
    vertices (qhull) or DAQP may only keep a bound; a drop is decided by HiGHS, its status
    checked.
    """
    q = len(sides)
    keep = np.ones(q, dtype=bool)
    if q == 0:
        return keep
    A, b = np.ascontiguousarray(piece_z.A), np.ascontiguousarray(piece_z.b)
    V = _vertices(piece_z)
    for side in (-1, 1):
        idx = np.flatnonzero(sides == side)
        if idx.size == 0:
            continue
        # D[i, k] = s (b_k - b_i): max over the piece <= -tol means k dominates i
        Dc = side * (coefs[None, idx, :] - coefs[idx, None, :])
        Dd = side * (consts[None, idx] - consts[idx, None])
        if V is not None:
            screen = np.tensordot(Dc, V, axes=([2], [1])).max(axis=2) + Dd
        else:  # no trusted vertices: every pair goes to the LPs
            screen = np.full(Dd.shape, -np.inf)
        screen[np.arange(idx.size), np.arange(idx.size)] = np.inf
        for a in range(idx.size):
            for c in np.argsort(screen[a], kind="stable"):
                if screen[a, c] > -BOUND_PRUNE_TOL:
                    break  # at the vertices nothing beats this bound by the margin
                if V is None:
                    res = solve_lp_ineq(-Dc[a, c], A, b)
                    if res.status == OPTIMAL and -res.fun + Dd[a, c] > -BOUND_PRUNE_TOL:
                        continue
                res = solve_lp(-Dc[a, c], A, b, backend="highs")
                if res.status == UNBOUNDED:
                    continue
                if res.status != OPTIMAL:
                    raise SolverError(f"bound dominance LP over a law piece: status {res.status}")
                if -res.fun + Dd[a, c] <= -BOUND_PRUNE_TOL:
                    keep[idx[a]] = False
                    break
    return keep


def _vertices(P):
    """The vertices of the polytope ``P`` (qhull, from its Chebyshev centre), or None when
    they cannot be trusted (thin or unbounded ``P``, qhull error)."""
    from scipy.spatial import HalfspaceIntersection, QhullError

    centre, radius = chebyshev_ball(P)
    if not (np.isfinite(radius) and radius > VERTEX_MIN_RADIUS) or P.dim < 2:
        return None
    try:
        V = HalfspaceIntersection(np.hstack([P.A, -P.b[:, None]]), np.asarray(centre, float)
                                  ).intersections
    except (QhullError, ValueError):
        return None
    if V.shape[0] == 0 or not np.all(np.isfinite(V)) or np.abs(V).max() >= BIG:
        return None
    return V


def _feasible_part(theta, A, b, B, rows):
    """``theta`` cut to the states where the rows ``rows`` (indices into ``A w <= b + B z``)
    admit an input: each pair of a lower and an upper row adds its Fourier-Motzkin
    combination where it cuts ``theta`` (its largest value over ``theta``: at a vertex,
    qhull's, or by an LP where the vertices cannot be trusted).

    The piece is the pre-set of its successor, so this cuts off only what round-off left
    outside it: the redundancy LPs of the pre-set may drop a row that is non-redundant by
    ~1e-6 (scaled), and there the clipped input would leave the successor.  Keeping a cut is
    always sound, so only a clear verdict (HiGHS' where DAQP's is near) drops one."""
    a = A.reshape(-1)
    lower = np.array([r for r in rows if a[r] < 0], dtype=np.int64)
    upper = np.array([r for r in rows if a[r] > 0], dtype=np.int64)
    cuts, rhs = [], []
    if not (lower.size and upper.size):
        return theta
    ii, jj = (g.ravel() for g in np.meshgrid(lower, upper, indexing="ij"))
    # l_i <= h_j  <=>  (a_i B_j - a_j B_i) z <= a_j b_i - a_i b_j   (times -a_i a_j > 0)
    row = a[ii, None] * B[jj] - a[jj, None] * B[ii]
    bound = a[jj] * b[ii] - a[ii] * b[jj]
    norm = np.linalg.norm(row, axis=1)
    live = norm > ZERO_ROW_TOL * np.maximum(1.0, np.abs(bound))  # else: two input-only rows
    row, bound = row[live] / norm[live, None], bound[live] / norm[live]
    TA, Tb = np.ascontiguousarray(theta.A), np.ascontiguousarray(theta.b)
    V = _vertices(theta)
    if V is not None:  # a linear function's maximum over the piece is at a vertex
        value = (V @ row.T).max(axis=0) - bound
        keep = value > -PAIR_CUT_TOL
        cuts, rhs = list(row[keep]), list(bound[keep])
    else:  # no vertex enumeration (thin or unbounded piece): one LP per pair
        for k in range(len(row)):
            res = solve_lp_ineq(-row[k], TA, Tb)
            value = -res.fun - bound[k] if res.status == OPTIMAL else np.inf
            if -PAIR_CUT_CHECK < value <= -PAIR_CUT_TOL:
                res = solve_lp(-row[k], TA, Tb, backend="highs")
                if res.status != OPTIMAL:
                    raise SolverError(f"feasibility LP over a law piece: status {res.status}")
                value = -res.fun - bound[k]
            if value > -PAIR_CUT_TOL:
                cuts.append(row[k])
                rhs.append(bound[k])
    if not cuts:
        return theta
    return Polytope(np.vstack([theta.A] + cuts), np.concatenate([theta.b, rhs]), normalise=False)


def _irredundant(P):
    """``P`` without its redundant rows, each drop certified by HiGHS.

    :func:`~pwactl.geometry.operations.minimal` proposes the rows to keep (fast, DAQP and
    vertex filters); every row it drops is then checked against the kept rows alone by a
    HiGHS LP, ``max a_i z <= b_i + REDUNDANT_TOL``, and kept where that fails or the LP
    does not end optimal.  Keeping a row only shrinks the set, so one pass certifies every
    drop: the result lies within ``REDUNDANT_TOL`` of ``P``.  The pieces' depth-bounded
    approximations and the pair cuts leave most rows touching the region at a face only
    (powertrain contact: 553 rows, 92 irredundant)."""
    if P.n_rows == 0:
        return P
    M = minimal(P)
    if M.n_rows == 0 or M.n_rows >= P.n_rows or not np.all(np.isfinite(M.b)):
        return P  # empty, unbounded or nothing dropped: keep P as it is
    An = P.A / np.linalg.norm(P.A, axis=1)[:, None]
    bn = P.b / np.linalg.norm(P.A, axis=1)
    KA, Kb = np.ascontiguousarray(M.A), np.ascontiguousarray(M.b)
    kept_by_m = np.zeros(P.n_rows, dtype=bool)
    for r in range(M.n_rows):  # rows of P that minimal kept (its rows are P's, normalised)
        hit = np.flatnonzero((np.abs(An @ M.A[r] - 1.0) <= 1e-12)
                             & (np.abs(bn - M.b[r]) <= 1e-12 * max(1.0, abs(M.b[r]))))
        kept_by_m[hit[:1]] = True
    restore = []
    for i in np.flatnonzero(~kept_by_m):
        res = solve_lp(-An[i], KA, Kb, backend="highs")
        if res.status != OPTIMAL or -res.fun > bn[i] + REDUNDANT_TOL:
            restore.append(i)
    if restore:
        KA = np.vstack([KA, An[restore]])
        Kb = np.concatenate([Kb, bn[restore]])
    return Polytope(KA, Kb, normalise=False)


def clipped_piece_law(H, f, F, A, b, B, piece_z, C, n):
    """The clipped law of one piece in scaled coordinates.

    Parameters
    ----------
    H, f, F, A, b, B : numpy.ndarray
        The piece's one-step QP in the solver's form (``z = w``, ``θ = z``), from
        :func:`pwactl.law.region_law.scaled_one_step_mpqp`, one input.
    piece_z : Polytope
        The piece in scaled coordinates.
    C : Polytope
        The phase's joint constraints in scaled coordinates (for the input box).
    n : int

    Returns
    -------
    K, k : numpy.ndarray, shapes (1, n), (1,)
        The unconstrained minimiser ``w_u = K z + k``.
    bounds : tuple of numpy.ndarray
        ``(coef (q, n), const (q,), side (q,) int8)``: ``w <= coef z + const`` where
        ``side = +1``, ``w >= ...`` where ``side = -1``.
    region : Polytope
        ``piece_z`` where the stored bounds and the input box admit an input
        (:func:`_feasible_part`, its redundant rows dropped by
        :func:`_irredundant`): the law's region.
    """
    h = float(H.reshape(-1)[0])
    K = (-F.reshape(1, n) / h)
    k = (-np.asarray(f, dtype=np.float64).reshape(1) / h)
    w_lo, w_hi, _ = input_box(C, n)
    a = A.reshape(-1)
    scale = np.maximum(np.linalg.norm(np.hstack([A.reshape(-1, 1), B]), axis=1), 1.0)
    coefs, consts, sides, kept = [], [], [], []
    for r in np.flatnonzero(np.abs(a) > ZERO_ROW_TOL * scale):
        sign = 1 if a[r] > 0 else -1
        coef, const = B[r] / a[r], float(b[r] / a[r])
        if np.linalg.norm(B[r]) <= ZERO_ROW_TOL * scale[r]:
            kept.append(r)  # an input-only row: the projection onto U enforces it
        if _reaches(sign, coef, const, piece_z, w_hi if sign > 0 else w_lo):
            coefs.append(coef)
            consts.append(const)
            sides.append(sign)
            kept.append(r)
    coefs = np.array(coefs, dtype=np.float64).reshape(-1, n)
    consts, sides = np.array(consts, dtype=np.float64), np.array(sides, dtype=np.int8)
    live = _undominated(coefs, consts, sides, piece_z)
    bounds = (coefs[live], consts[live], sides[live])
    # the region's pair cuts from every bound that reaches, dominated or not: the region
    # stays the set where they all admit an input
    return K, k, bounds, _irredundant(_feasible_part(piece_z, A, b, B, sorted(set(kept))))
