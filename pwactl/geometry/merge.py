"""Merging a union of polytopes into fewer convex pieces, and convexity of a union.

The envelope test (Bemporad, Fukuda & Torrisi, "Convexity recognition of the
union of polyhedra", 2001): for polytopes ``P₁..P_k`` in minimal form, the
*envelope* is the intersection of those rows of each ``Pᵢ`` that are valid
for every other ``Pⱼ``.  It always contains the union, and the union is
convex exactly when ``env \\ ∪Pᵢ`` is empty — then ``env`` is the hull.

Tolerance semantics: a row is *valid* for ``Pⱼ`` when ``max a x`` over
``Pⱼ`` is ``<= b + MERGE_TOL``; ``env \\ ∪Pᵢ`` counts as empty when it has
no piece of Chebyshev radius ``> MERGE_TOL`` (see
:mod:`pwactl.geometry.setdiff`).  So a merge never adds more than slivers of
inscribed radius ``MERGE_TOL`` to the union.  Pieces that are not full
dimensional (radius ``<= MIN_RADIUS``) are dropped by :func:`merge_union`
(they change the union only by a null set).
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError
from .lp import OPTIMAL, solve_lp_ineq
from .operations import bounding_box, chebyshev_ball, intersect, minimal
from .polytope import Polytope
from .setdiff import covers
from .tolerances import MERGE_TOL, MIN_RADIUS

__all__ = ["merge_union", "is_convex_union", "envelope"]


def _valid_rows(P: Polytope, Q: Polytope):
    """Mask of rows of ``P`` valid for ``Q`` (``max_Q a x <= b + MERGE_TOL``)."""
    ok = np.zeros(P.n_rows, dtype=bool)
    if Q.n_rows == 0:
        return ok
    QA, Qb = np.array(Q.A), np.array(Q.b)
    # rows Q has itself (same normal, b_Q <= b_P) are valid without an LP
    G = P.A @ Q.A.T
    same = np.any((G >= 1.0 - 1e-9) & (Q.b[None, :] <= P.b[:, None] + MERGE_TOL), axis=1)
    for i in range(P.n_rows):
        if same[i]:
            ok[i] = True
            continue
        res = solve_lp_ineq(-P.A[i], QA, Qb)
        ok[i] = res.status == OPTIMAL and -res.fun <= P.b[i] + MERGE_TOL
    return ok


def envelope(polys) -> Polytope:
    """The envelope of ``polys`` (minimal forms assumed): rows of each valid for all others.

    Always a superset of the union; see the module docstring for tolerances.
    """
    polys = list(polys)
    if not polys:
        raise GeometryError("envelope of no polytopes")
    rows, rhs = [], []
    for i, P in enumerate(polys):
        mask = np.ones(P.n_rows, dtype=bool)
        for j, Q in enumerate(polys):
            if i != j and np.any(mask):
                mask &= _valid_rows(P, Q)
        rows.append(P.A[mask])
        rhs.append(P.b[mask])
    return Polytope(np.vstack(rows), np.concatenate(rhs), normalise=False)


def is_convex_union(polys):
    """Is ``∪ polys`` convex?  Returns ``(True, hull)`` or ``(False, None)``.

    ``hull`` is the envelope in minimal form.  Empty and lower-dimensional
    members (radius ``<= MIN_RADIUS``) are ignored; if nothing is left the
    answer is ``(True, <empty polytope>)``.  Tolerances: see the module
    docstring (``MERGE_TOL``).
    """
    polys = list(polys)
    if not polys:
        raise GeometryError("is_convex_union needs at least one polytope")
    n = polys[0].dim
    full = [minimal(P) for P in polys if chebyshev_ball(P)[1] > MIN_RADIUS]
    if not full:
        return True, minimal(Polytope(np.zeros((1, n)), np.array([-1.0]), normalise=False))
    if len(full) == 1:
        return True, full[0]
    env = envelope(full)
    if covers(env, full, min_radius=MERGE_TOL):
        return True, minimal(env)
    return False, None


def _try_pair(P, Q):
    """Hull of ``P ∪ Q`` when it is convex (both minimal, full-dimensional), else None."""
    if chebyshev_ball(intersect(P, Q))[1] < -MERGE_TOL:
        return None  # they do not even touch
    okP = _valid_rows(P, Q)
    okQ = _valid_rows(Q, P)
    env = Polytope(np.vstack([P.A[okP], Q.A[okQ]]), np.concatenate([P.b[okP], Q.b[okQ]]),
                   normalise=False)
    if covers(env, [P, Q], min_radius=MERGE_TOL):
        return minimal(env)
    return None


def merge_union(polys, assume_minimal: bool = False) -> list[Polytope]:
    """Greedily merge pairs whose union is convex; returns fewer pieces with the same union.

    Parameters
    ----------
    polys : iterable of Polytope
        Same dimension; may overlap.  Empty and lower-dimensional members
        (radius ``<= MIN_RADIUS``) are dropped.
    assume_minimal : bool
        Skip the initial :func:`minimal` of every member (the envelope test
        needs minimal forms; pass True only if they are).

    Returns
    -------
    list of Polytope
        Minimal forms.  Only pairs whose bounding boxes meet (within
        ``MERGE_TOL``) are tried; a pair that failed is not retried unless
        one of them has since grown by a merge.  The union is preserved up to
        the ``MERGE_TOL`` slivers described in the module docstring.
    """
    items = []
    for P in polys:
        if chebyshev_ball(P)[1] > MIN_RADIUS:
            items.append(P if assume_minimal else minimal(P))
    if len(items) <= 1:
        return items
    boxes = [bounding_box(P) for P in items]
    lo = np.array([bx[0] for bx in boxes])
    hi = np.array([bx[1] for bx in boxes])
    ids = list(range(len(items)))  # identity of the current content of each slot
    next_id = len(items)
    alive = np.ones(len(items), dtype=bool)
    failed = set()
    changed = True
    while changed:
        changed = False
        for i in range(len(items)):
            if not alive[i]:
                continue
            j = 0
            while j < len(items):
                if j == i or not alive[j] or not alive[i]:
                    j += 1
                    continue
                key = (min(ids[i], ids[j]), max(ids[i], ids[j]))
                if key in failed or not (np.all(lo[i] <= hi[j] + MERGE_TOL)
                                         and np.all(lo[j] <= hi[i] + MERGE_TOL)):
                    j += 1
                    continue
                hull = _try_pair(items[i], items[j])
                if hull is None:
                    failed.add(key)
                    j += 1
                    continue
                items[i] = hull
                lo[i] = np.minimum(lo[i], lo[j])
                hi[i] = np.maximum(hi[i], hi[j])
                ids[i] = next_id
                next_id += 1
                alive[j] = False
                changed = True
                j = 0  # the grown piece may now merge with pieces tried before
    return [items[k] for k in range(len(items)) if alive[k]]
