"""LP-based checks the spec validator runs on its polytopes.

Small, self-contained LPs through :func:`pwactl.geometry.solve_lp`:
Chebyshev balls (emptiness / interior), boundedness, containment with a
violating point, overlap with interior, and the search for a hole in a
union of polytopes (a witness point in ``R minus union(D_i)``).  Every
"found" answer comes with a witness point for the error message.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry import Polytope, solve_lp
from pwactl.geometry.tolerances import BIG, CONTAIN_TOL, MIN_RADIUS

__all__ = ["chebyshev", "has_interior", "unbounded_direction", "violated_row", "overlap_witness",
           "hole_witness", "intersect"]


def intersect(*polys):
    """Intersection of polytopes of one dimension (rows stacked, nothing removed)."""
    return Polytope(np.vstack([p.A for p in polys]), np.concatenate([p.b for p in polys]),
                    normalise=False)


def chebyshev(P):
    """Centre and radius of the largest ball in ``P`` (radius capped at ``BIG``).

    Returns
    -------
    centre : numpy.ndarray or None
        None when the LP is infeasible (a false zero row).
    radius : float
        Negative when ``P`` is empty (the most violated row's depth), ``-inf``
        when infeasible.
    """
    n = P.dim
    norms = np.linalg.norm(P.A, axis=1)
    A = np.hstack([P.A, norms[:, None]])
    c = np.zeros(n + 1)
    c[-1] = -1.0
    lb = np.full(n + 1, -np.inf)
    ub = np.full(n + 1, np.inf)
    lb[-1], ub[-1] = -BIG, BIG
    # Keep x finite for sets unbounded in some direction.
    lb[:n], ub[:n] = -BIG, BIG
    res = solve_lp(c, A, P.b, lb=lb, ub=ub)
    if not res.optimal:
        return None, -np.inf
    return res.x[:n], float(res.x[-1])


def has_interior(P):
    """True when ``P`` contains a ball of radius ``MIN_RADIUS``."""
    return chebyshev(P)[1] > MIN_RADIUS


def unbounded_direction(P):
    """First coordinate direction in which ``P`` is unbounded, as ``(index, sign)``, or None."""
    n = P.dim
    for i in range(n):
        for sign in (1.0, -1.0):
            c = np.zeros(n)
            c[i] = -sign
            res = solve_lp(c, P.A, P.b)
            if res.status == "unbounded" or (res.optimal and abs(res.x[i]) >= BIG):
                return i, sign
    return None


def violated_row(P, Q):
    """A row of ``Q`` that ``P`` (non-empty) exceeds, for the check ``P subset Q``.

    Returns
    -------
    None or (k, x)
        ``k`` the index of a row of ``Q`` with ``max_{x in P} a_k x > b_k +
        CONTAIN_TOL`` and ``x`` the maximiser (a point of ``P`` outside ``Q``).
    """
    for k in range(Q.n_rows):
        res = solve_lp(-Q.A[k], P.A, P.b)
        if res.status == "unbounded":
            return k, None
        if res.optimal and Q.A[k] @ res.x > Q.b[k] + CONTAIN_TOL:
            return k, res.x
    return None


def overlap_witness(P, Q):
    """Centre of a ball of radius > ``MIN_RADIUS`` in ``P ∩ Q``, or None."""
    centre, r = chebyshev(intersect(P, Q))
    return centre if r > MIN_RADIUS else None


def hole_witness(R, pieces):
    """A point of ``R`` (with a ball of radius ``MIN_RADIUS`` around it) in no piece.

    Set-difference recursion: ``R minus D`` is split along ``D``'s rows into
    ``R ∩ {a_1 x <= b_1, ..., a_{k-1} x <= b_{k-1}, a_k x >= b_k}``; each part
    is checked against the remaining pieces.  Parts without interior are
    dropped (shared boundaries between pieces are not holes).

    Returns
    -------
    numpy.ndarray or None
    """
    centre, r = chebyshev(R)
    if r <= MIN_RADIUS:
        return None
    live = [D for D in pieces if overlap_witness(R, D) is not None]
    if not live:
        return centre
    D, rest = live[0], live[1:]
    for k in range(D.n_rows):
        part = Polytope(np.vstack([R.A, D.A[:k], -D.A[k:k + 1]]),
                        np.concatenate([R.b, D.b[:k], -D.b[k:k + 1]]), normalise=False)
        w = hole_witness(part, rest)
        if w is not None:
            return w
    return None
