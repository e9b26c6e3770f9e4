"""Basic operations on single polytopes: minimal form, intersection, containment, affine
maps, overlap; emptiness, the Chebyshev ball and the bounding box come from
:mod:`pwactl.geometry.ball_box` (re-exported here).

All functions take and return :class:`~pwactl.geometry.polytope.Polytope`
and never modify their arguments.  Tolerance semantics are stated in each
docstring; the names refer to :mod:`pwactl.geometry.tolerances`.
"""

from __future__ import annotations

import numpy as np

from .ball_box import (_has_false_zero_row, bounding_box, chebyshev_ball, clear_box_cache,
                       is_empty, is_full_dim)
from .errors import GeometryError
from .lp import INFEASIBLE, OPTIMAL, UNBOUNDED, solve_lp_ineq
from .polytope import Polytope
from .tolerances import CONTAIN_TOL, DUPLICATE_TOL, EMPTY_TOL, MIN_RADIUS, REDUNDANT_TOL, VERTEX_TOL

# minimal(): qhull vertex filter for the rows the rays left undecided (when that many, this low-D)
_VERTEX_FILTER_MIN = 24
_VERTEX_FILTER_MAX_DIM = 5
_VERTEX_ROUNDS = 2
_RAY_NORMALS = 48  # rays along at most this many row normals (sampled) ...
_RAY_RANDOM = 64  # ... plus min(2m, this) random directions (half that above _RAY_NORMALS rows)

__all__ = ["chebyshev_ball", "is_empty", "is_full_dim", "minimal", "intersect", "contains",
           "bounding_box", "affine_image", "preimage", "overlaps", "empty_polytope",
           "remove_duplicate_rows", "clear_box_cache", "inset_rhs", "erode_by_box"]


def empty_polytope(n: int) -> Polytope:
    """The canonical empty set in R^n: ``0 x <= -1``."""
    return Polytope(np.zeros((1, n)), np.array([-1.0]), normalise=False)


def intersect(*polys: Polytope) -> Polytope:
    """Intersection (rows stacked; not reduced — call :func:`minimal` if needed)."""
    if not polys:
        raise GeometryError("intersect needs at least one polytope")
    n = polys[0].dim
    if any(p.dim != n for p in polys):
        raise GeometryError("intersect: polytopes of different dimensions")
    return Polytope(np.vstack([p.A for p in polys]), np.concatenate([p.b for p in polys]),
                    normalise=False)


def remove_duplicate_rows(P: Polytope) -> Polytope:
    """Drop rows whose normal equals another's (within ``DUPLICATE_TOL`` per component),
    keeping the tightest; scaled duplicates are caught because rows are normalised."""
    if P.n_rows <= 1:
        return P
    key = np.round(P.A / DUPLICATE_TOL).astype(np.int64) if DUPLICATE_TOL > 0 else P.A
    order = np.lexsort(np.vstack([P.b, key.T[::-1]]))
    A, b = P.A[order], P.b[order]
    k = key[order]
    keep = np.ones(len(order), dtype=bool)
    same = np.all(k[1:] == k[:-1], axis=1)
    keep[1:] = ~same  # sorted by normal then b ascending: the first of each group is tightest
    return Polytope(A[keep], b[keep], normalise=False)


def _ray_exits(A, s, D, alive):
    """Exit row of each ray ``x0 + t d`` (columns of ``D``) from ``{A x <= b}``, or -1.

    ``s = b - A x0 > 0`` are the slacks at the interior point ``x0``; only
    rows in the boolean mask ``alive`` are considered.  An exit is reported
    only when it is *certified*: every other alive row has slack greater than
    ``10 REDUNDANT_TOL`` at the exit point, so stepping out of the exit row by
    that amount stays inside all other rows — the row is irredundant in the
    sense of :func:`minimal`.  No LP is solved.
    """
    AD = A @ D
    good = AD > 1e-12
    good &= alive[:, None]
    # s / AD where the ray approaches the row, inf elsewhere (no division by small numbers)
    T = np.full(AD.shape, np.inf)
    np.divide(s[:, None], AD, out=T, where=good)
    hit = np.argmin(T, axis=0)
    cols = np.arange(D.shape[1])
    tmin = T[hit, cols]
    ok = tmin < np.inf
    tmin[~ok] = 0.0
    slack = s[:, None] - tmin[None, :] * AD
    slack[hit, cols] = np.inf
    slack[~alive] = np.inf
    ok &= slack.min(axis=0) > 10.0 * REDUNDANT_TOL
    return np.where(ok, hit, -1)


def _vertex_redundant(AC, bC, x0, Au, bu):
    """Rows ``Au x <= bu`` implied by ``C = {AC x <= bC}``, decided from C's qhull vertices.

    Returns ``(mask, V, viol)``: a boolean mask over the rows of ``Au``
    (True = redundant for C, hence for any subset of C), the vertices and
    ``V Au' - bu``; or None when the filter does not apply: C
    unbounded, qhull failing, or a vertex outside C by more than
    ``VERTEX_TOL``.  A row is redundant when ``max_v a v <= beta +
    REDUNDANT_TOL - VERTEX_TOL`` over the vertices (stricter than the LP rule).
    ``x0`` must be strictly inside C.
    """
    from scipy.spatial import HalfspaceIntersection
    from scipy.spatial import QhullError

    if AC.shape[0] <= AC.shape[1] or np.min(bC - AC @ x0) <= 0.0:
        return None
    try:
        with np.errstate(all="ignore"):
            hs = HalfspaceIntersection(np.hstack([AC, -bC[:, None]]), x0)
        V = hs.intersections
        dual_off = hs.dual_equations[:, -1]
    except (QhullError, ValueError):
        return None
    if V.size == 0 or not np.all(np.isfinite(V)) or not np.all(dual_off < -1e-9):
        return None  # C unbounded (the origin is not inside the dual hull) or broken output
    if np.max(V @ AC.T - bC) > VERTEX_TOL:
        return None
    viol = V @ Au.T - bu  # (vertices, rows)
    return viol.max(axis=0) <= REDUNDANT_TOL - VERTEX_TOL, V, viol


def minimal(P: Polytope) -> Polytope:
    """Minimal H-representation: no duplicate, scaled-duplicate or redundant row.

    A row ``a x <= b_i`` is removed when ``max a x`` over the remaining rows
    (capped at ``b_i + 1`` to keep the LP bounded) is ``<= b_i + REDUNDANT_TOL``:
    this removes strongly and weakly redundant rows (the latter touch ``P``
    only in a lower-dimensional face).  Rows whose normals agree within
    ``DUPLICATE_TOL`` are collapsed first (tightest kept).  An empty ``P``
    (Chebyshev radius below ``-EMPTY_TOL``) gives the canonical empty
    polytope; rows of a lower-dimensional ``P`` that define its affine hull
    are kept.

    Notes
    -----
    When the Chebyshev radius exceeds ``MIN_RADIUS`` this is Clarkson's
    algorithm: rays from the Chebyshev centre (along every row normal and
    random directions) certify irredundant rows without LPs
    (:func:`_ray_exits`); each undecided row then gets an LP over the
    certified rows only (small LPs) — if it is redundant there it is
    redundant in ``P``; otherwise the ray towards the LP optimum certifies a
    new row.  Where a ray exit is not certified (ties at lower-dimensional
    faces) and for thin or unbounded-ball sets, the plain LP over all
    remaining rows decides.

    When many rows are left undecided by the rays (at least
    ``_VERTEX_FILTER_MIN``, dimension 2..``_VERTEX_FILTER_MAX_DIM``), up to
    ``_VERTEX_ROUNDS`` qhull rounds run first: the vertices of the polytope
    ``C`` of the certified rows (bounded, containing ``P``) decide every row
    they all satisfy with margin (``max_v a v <= b_i + REDUNDANT_TOL -
    VERTEX_TOL``: redundant for ``C``, hence for ``P``, no LP), and a ray from
    the centre through the vertex violating each remaining row most
    certifies further facets.  The filter is skipped when ``C`` is unbounded
    or qhull's vertices fail the check ``A_C v <= b_C + VERTEX_TOL``.
    """
    n = P.dim
    if P.n_rows == 0:
        return P
    if _has_false_zero_row(P):
        return empty_polytope(n)
    Q = remove_duplicate_rows(P)
    x0, r = chebyshev_ball(Q)
    if r < -EMPTY_TOL:
        return empty_polytope(n)
    A = np.array(Q.A)
    b = np.array(Q.b)
    m = A.shape[0]
    if m == 1:
        return Q
    keep = np.ones(m, dtype=bool)  # not (yet) found redundant
    if not (np.isfinite(r) and r > MIN_RADIUS):
        for i in range(m):
            keep[i] = not _redundant_in(A, b, keep, i)
        return Polytope(A[keep], b[keep], normalise=False)
    s = b - A @ x0
    rng = np.random.default_rng(0)
    normals = A.T if m <= _RAY_NORMALS else A[rng.choice(m, _RAY_NORMALS, replace=False)].T
    D = np.hstack([normals, rng.standard_normal(
        (n, min(2 * m, _RAY_RANDOM if m <= _RAY_NORMALS else _RAY_RANDOM // 2)))])
    certified = np.zeros(m, dtype=bool)
    hits = _ray_exits(A, s, D, keep)
    certified[hits[hits >= 0]] = True
    for _ in range(_VERTEX_ROUNDS):  # qhull vertex rounds: drop implied rows, aim rays at violating vertices
        und = np.flatnonzero(~certified & keep)
        if und.size < _VERTEX_FILTER_MIN or not 2 <= n <= _VERTEX_FILTER_MAX_DIM:
            break
        out = _vertex_redundant(A[certified], b[certified], x0, A[und], b[und])
        if out is None:
            break
        red, V, viol = out
        keep[und[red]] = False
        live = ~red
        if not np.any(live):
            break
        # ray from x0 through the vertex violating each undecided row most: its exit is a facet
        Dv = (V[np.argmax(viol[:, live], axis=0)] - x0).T
        hits = _ray_exits(A, s, Dv, keep)
        new = hits[(hits >= 0)]
        new = new[~certified[new]]
        if new.size == 0:
            break
        certified[new] = True
    # certified rows live in the head of a buffer; the row under test goes right after them
    Abuf = np.empty((m + 1, n))
    bbuf = np.empty(m + 1)
    idx = np.flatnonzero(certified)
    c = idx.size
    Abuf[:c] = A[idx]
    bbuf[:c] = b[idx]
    for i in np.flatnonzero(~certified & keep):
        while not certified[i]:
            Abuf[c] = A[i]
            bbuf[c] = b[i] + 1.0
            res = solve_lp_ineq(-A[i], Abuf[:c + 1], bbuf[:c + 1])
            if res.status == OPTIMAL and -res.fun <= b[i] + REDUNDANT_TOL:
                keep[i] = False  # redundant already for the certified rows
                break
            if res.status != OPTIMAL:  # cannot happen (bounded, feasible); decide the plain way
                keep[i] = not _redundant_in(A, b, keep, i)
                break
            k = _ray_exit(A, s, res.x - x0, keep)
            if k < 0 or certified[k]:  # uncertified exit: plain LP over all remaining rows
                keep[i] = not _redundant_in(A, b, keep, i)
                break
            certified[k] = True
            Abuf[c] = A[k]
            bbuf[c] = b[k]
            c += 1
    return Polytope(A[keep], b[keep], normalise=False)


def _ray_exit(A, s, d, alive):
    """:func:`_ray_exits` for one direction ``d`` (same certification rule)."""
    ad = A.dot(d)
    good = ad > 1e-12
    good &= alive
    t = np.full(ad.shape, np.inf)
    np.divide(s, ad, out=t, where=good)
    k = int(np.argmin(t))
    tk = t[k]
    if not tk < np.inf:
        return -1
    slack = s - tk * ad
    slack[k] = np.inf
    slack[~alive] = np.inf
    return k if slack.min() > 10.0 * REDUNDANT_TOL else -1


def _redundant_in(A, b, keep, i):
    """Plain redundancy LP: is row ``i`` implied by the other rows in ``keep``?"""
    mask = keep.copy()
    mask[i] = True
    Ai = A[mask]
    bi = b[mask].copy()
    bi[int(np.count_nonzero(mask[:i]))] = b[i] + 1.0
    res = solve_lp_ineq(-A[i], Ai, bi)
    if res.status == INFEASIBLE:
        raise GeometryError("redundancy LP infeasible on a non-empty polytope")
    return res.status == OPTIMAL and -res.fun <= b[i] + REDUNDANT_TOL


def contains(P: Polytope, Q: Polytope, tol: float = CONTAIN_TOL) -> bool:
    """True when ``Q ⊆ P`` up to ``tol``: ``max a_i x`` over ``Q`` is ``<= b_i + tol``
    for every row of ``P``.  An empty ``Q`` (radius below ``-EMPTY_TOL``) is
    contained in everything.  Rows of ``P`` that ``Q`` has too (same normal
    within ``DUPLICATE_TOL``-level agreement, ``b_Q <= b_P + tol``) need no
    LP; a Chebyshev centre of ``Q`` outside ``P`` (by more than ``tol``)
    answers False at once."""
    x0, r = chebyshev_ball(Q)
    if r < -EMPTY_TOL:
        return True
    if P.n_rows == 0:
        return True
    if np.isfinite(r) and np.any(P.A @ x0 > P.b + tol):
        return False
    todo = np.ones(P.n_rows, dtype=bool)
    if Q.n_rows:
        G = P.A @ Q.A.T
        same = (G >= 1.0 - 1e3 * DUPLICATE_TOL) & (Q.b[None, :] <= P.b[:, None] + tol)
        todo &= ~np.any(same, axis=1)
    if not np.any(todo):
        return True
    if Q.n_rows == 0:
        return False
    QA = np.array(Q.A)
    Qb = np.array(Q.b)
    for i in np.flatnonzero(todo):
        res = solve_lp_ineq(-P.A[i], QA, Qb)
        if res.status == UNBOUNDED:
            return False
        if res.status != OPTIMAL:
            return res.status == INFEASIBLE
        if -res.fun > P.b[i] + tol:
            return False
    return True


def inset_rhs(A, b, distance, scale=None):
    """Right-hand sides of ``{x : A x <= b}`` moved in by ``distance``: every facet shifted
    inwards by that Euclidean distance, measured in the coordinates ``z`` with
    ``x = c + scale * z`` (``scale`` None: in ``x`` itself)."""
    A = np.asarray(A, dtype=np.float64)
    if distance <= 0.0:
        return np.asarray(b, dtype=np.float64)
    rows = A if scale is None else A * np.asarray(scale, dtype=np.float64)[None, :]
    return np.asarray(b, dtype=np.float64) - distance * np.linalg.norm(rows, axis=1)


def erode_by_box(A, b, lo, hi):
    """Right-hand sides of the Pontryagin difference ``{x : A x <= b} ⊖ [lo, hi]``: the
    states ``x`` with ``x + w`` inside for every ``w`` of the box (``lo <= 0 <= hi``
    componentwise).  Exact for a polytope minus a box: row ``a`` loses the box's support
    ``max_w a'w``."""
    A = np.asarray(A, dtype=np.float64)
    support = np.maximum(A * np.asarray(lo, dtype=np.float64)[None, :],
                         A * np.asarray(hi, dtype=np.float64)[None, :]).sum(axis=1)
    return np.asarray(b, dtype=np.float64) - support


def preimage(P: Polytope, M, t=None) -> Polytope:
    """``{x : M x + t ∈ P}`` for any ``M`` (k x n) with ``P`` in R^k."""
    M = np.asarray(M, dtype=np.float64)
    if M.ndim != 2 or M.shape[0] != P.dim:
        raise GeometryError(f"preimage: M must have {P.dim} rows, got {M.shape}")
    t = np.zeros(P.dim) if t is None else np.asarray(t, dtype=np.float64).reshape(-1)
    return Polytope(P.A @ M, P.b - P.A @ t)


def affine_image(P: Polytope, M, t=None) -> Polytope:
    """``{M x + t : x ∈ P}`` for an invertible square ``M``.

    For a singular or non-square ``M`` use :func:`pwactl.geometry.projection.affine_image_general`
    (lift and project).
    """
    M = np.asarray(M, dtype=np.float64)
    if M.shape != (P.dim, P.dim):
        raise GeometryError(f"affine_image: M must be {P.dim}x{P.dim}, got {M.shape}")
    t = np.zeros(P.dim) if t is None else np.asarray(t, dtype=np.float64).reshape(-1)
    cond = np.linalg.cond(M)
    if not np.isfinite(cond) or cond > 1e12:
        raise GeometryError("affine_image: M is (numerically) singular; lift and project instead")
    Minv = np.linalg.inv(M)
    AM = P.A @ Minv
    return Polytope(AM, P.b + AM @ t)


def overlaps(P: Polytope, Q: Polytope) -> bool:
    """True when ``P ∩ Q`` has interior (Chebyshev radius > ``MIN_RADIUS``)."""
    return chebyshev_ball(intersect(P, Q))[1] > MIN_RADIUS
