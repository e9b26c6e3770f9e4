"""Basic operations on single polytopes: emptiness, Chebyshev ball, minimal form,
intersection, containment, bounding box, affine maps, overlap.

All functions take and return :class:`~pwactl.geometry.polytope.Polytope`
and never modify their arguments.  Tolerance semantics are stated in each
docstring; the names refer to :mod:`pwactl.geometry.tolerances`.
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError
from .lp import INFEASIBLE, OPTIMAL, UNBOUNDED, solve_lp
from .polytope import Polytope
from .tolerances import BIG, CONTAIN_TOL, DUPLICATE_TOL, EMPTY_TOL, MIN_RADIUS, REDUNDANT_TOL

__all__ = ["chebyshev_ball", "is_empty", "is_full_dim", "minimal", "intersect", "contains",
           "bounding_box", "affine_image", "preimage", "overlaps", "empty_polytope",
           "remove_duplicate_rows"]


def empty_polytope(n: int) -> Polytope:
    """The canonical empty set in R^n: ``0 x <= -1``."""
    return Polytope(np.zeros((1, n)), np.array([-1.0]), normalise=False)


def _has_false_zero_row(P: Polytope) -> bool:
    return bool(np.any((np.abs(P.A).max(axis=1, initial=0.0) == 0.0) & (P.b < 0)))


def chebyshev_ball(P: Polytope):
    """Centre and radius of the largest ball inside ``P``.

    Solves ``max r  s.t.  A x + r <= b,  r <= BIG`` (rows have unit norm).
    The radius is negative when ``P`` is empty (it is then the largest ``r``
    such that shrinking by ``r`` ... i.e. minus the infeasibility depth),
    ~0 for a lower-dimensional set, and ``inf`` when the ball is unbounded
    (the LP hits ``BIG``).

    Returns
    -------
    centre : numpy.ndarray, shape (n,)
    radius : float
    """
    n = P.dim
    if _has_false_zero_row(P):
        return np.full(n, np.nan), -np.inf
    if P.n_rows == 0:
        return np.zeros(n), np.inf
    A = np.hstack([P.A, np.ones((P.n_rows, 1))])
    c = np.zeros(n + 1)
    c[-1] = -1.0
    lb = np.full(n + 1, -BIG)
    ub = np.full(n + 1, BIG)
    res = solve_lp(c, A, P.b, lb=lb, ub=ub)
    if res.status != OPTIMAL:  # bounded LP, always feasible: anything else is a solver fault
        res = solve_lp(c, A, P.b, lb=lb, ub=ub, backend="highs")
        if res.status != OPTIMAL:
            raise GeometryError(f"Chebyshev LP returned {res.status} (bounded LP, cannot happen)")
    r = float(res.x[-1])
    if r >= 0.5 * BIG or np.any(np.abs(res.x[:-1]) >= 0.5 * BIG):
        return res.x[:-1], np.inf
    return res.x[:-1], r


def is_empty(P: Polytope) -> bool:
    """True when ``P`` has no point: the Chebyshev radius is below ``-EMPTY_TOL``.

    Lower-dimensional sets (radius ~ 0) count as non-empty.
    """
    return chebyshev_ball(P)[1] < -EMPTY_TOL


def is_full_dim(P: Polytope) -> bool:
    """True when ``P`` contains a ball of radius greater than ``MIN_RADIUS``."""
    return chebyshev_ball(P)[1] > MIN_RADIUS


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


def minimal(P: Polytope) -> Polytope:
    """Minimal H-representation: no duplicate, scaled-duplicate or redundant row.

    A row ``a x <= b_i`` is removed when ``max a x`` over the remaining rows
    (capped at ``b_i + 1`` to keep the LP bounded) is ``<= b_i + REDUNDANT_TOL``:
    this removes strongly and weakly redundant rows (the latter touch ``P``
    only in a lower-dimensional face).  An empty ``P`` gives the canonical
    empty polytope; rows of a lower-dimensional ``P`` that define its affine
    hull are kept.
    """
    n = P.dim
    if is_empty(P):
        return empty_polytope(n)
    Q = remove_duplicate_rows(P)
    A, b = Q.A, Q.b
    keep = np.ones(A.shape[0], dtype=bool)
    for i in range(A.shape[0]):
        keep[i] = False
        others = keep.copy()
        Ai = np.vstack([A[others], A[i:i + 1]])
        bi = np.append(b[others], b[i] + 1.0)
        res = solve_lp(-A[i], Ai, bi)
        if res.status == OPTIMAL and -res.fun <= b[i] + REDUNDANT_TOL:
            continue  # redundant: stays removed
        if res.status == INFEASIBLE:  # cannot happen for a non-empty P; be safe
            raise GeometryError("redundancy LP infeasible on a non-empty polytope")
        keep[i] = True
    return Polytope(A[keep], b[keep], normalise=False)


def contains(P: Polytope, Q: Polytope, tol: float = CONTAIN_TOL) -> bool:
    """True when ``Q ⊆ P`` up to ``tol``: ``max a_i x`` over ``Q`` is ``<= b_i + tol``
    for every row of ``P``.  An empty ``Q`` is contained in everything."""
    if is_empty(Q):
        return True
    for a, bi in zip(P.A, P.b):
        res = solve_lp(-a, Q.A, Q.b)
        if res.status == UNBOUNDED:
            return False
        if res.status != OPTIMAL:
            return True if res.status == INFEASIBLE else False
        if -res.fun > bi + tol:
            return False
    return True


def bounding_box(P: Polytope):
    """Tightest axis-aligned box ``(lo, hi)`` around ``P`` (entries ±inf where unbounded).

    An empty ``P`` gives ``lo = +inf, hi = -inf``.
    """
    n = P.dim
    if is_empty(P):
        return np.full(n, np.inf), np.full(n, -np.inf)
    lo = np.empty(n)
    hi = np.empty(n)
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        r = solve_lp(e, P.A, P.b)
        lo[j] = r.fun if r.status == OPTIMAL else -np.inf
        r = solve_lp(-e, P.A, P.b)
        hi[j] = -r.fun if r.status == OPTIMAL else np.inf
    return lo, hi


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
