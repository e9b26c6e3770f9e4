"""A fast sufficient test that a polytope is covered by a family of polytopes:
every facet of a member that lies inside the polytope is covered from its
outer side by the other members (a covering test one dimension lower, and
in practice one containment test per facet).

Used by the coverage check on the law's own regions of a layer piece (the
critical regions of the piece's mp-QP, which partition it, mostly facet to facet);
when the test does not pass, the caller runs the full covering test, which
decides and confirms holes.  A pass here is final, so the test must be sound.

Why it is sound
---------------
Let ``P`` be a full-dimensional convex polytope and ``U = R_1 ∪ ... ∪ R_m``
closed polytopes with ``int R_1 ∩ int P ≠ ∅``.  For a facet ``F`` of ``R_i``
on the hyperplane ``H = {a x = β}`` (``a`` the outward unit normal) call
``R_k`` *outside-adjacent* when it has points with ``a x > β``; then for every
``z`` in the relative interior of ``R_k ∩ H`` and every direction ``d`` with
``a d > 0``, ``z + εd ∈ R_k`` for small ``ε > 0`` (``R_k`` contains the cone
from the relatively open disc around ``z`` to a point beyond ``H``).

Claim: if every facet ``F`` of every ``R_i`` either lies in a facet hyperplane
of ``P`` (``P ⊆ {a x <= β}``) or is covered by ``∪ (R_k ∩ H)`` over the
outside-adjacent ``R_k``, then ``P ⊆ U``.  Otherwise take ``y`` in the open set
``int P \\ U`` and ``x ∈ int R_1 ∩ int P``, in general position; the segment
from ``x`` to ``y`` (direction ``d``) lies in ``int P``; at its first exit
point ``z`` from ``U`` it leaves some ``R_i`` through the relative interior of
a facet ``F`` (general position) with ``a d > 0``, and ``z ∉ ∂P``, so ``F`` is
not on a facet hyperplane of ``P`` and is covered; then (general position again)
``z`` is in the relative interior of some ``R_k ∩ H`` with ``R_k``
outside-adjacent, hence ``z + εd ∈ R_k ⊆ U`` — contradicting the exit at ``z``.

Numerics: a facet ``F`` is covered when it lies in one ``R_k ∩ H``
(:func:`pwactl.geometry.operations.contains` in the ``n - 1`` coordinates of
``H``, ``CONTAIN_TOL``) or, failing that, when
:func:`pwactl.verify.cover_search.bounded_covers` says so (slivers of radius
``<= MIN_RADIUS`` ignored, the same semantics as the full covering test; a
search that reaches its work bound counts as "not shown").
Facets of Chebyshev radius ``<= MIN_RADIUS`` in ``H`` (redundant rows, thin
facets) and facets whose hyperplane bounds ``P`` within ``CONTAIN_TOL``
(one LP: ``max_P a x <= β + CONTAIN_TOL``) are skipped.  "Outside-adjacent"
is established by the member's Chebyshev centre (radius ``> MIN_RADIUS``,
checked inside it) lying strictly beyond ``H``, or else by an LP
(``max a x > β + MIN_RADIUS`` over the member); members for which neither is
shown are not used (conservative).
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.lp import OPTIMAL, solve_lp
from pwactl.geometry.operations import chebyshev_ball, contains
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import (CONTAIN_TOL, DUPLICATE_TOL, MIN_RADIUS,
                                        SECTION_PARALLEL_TOL)

__all__ = ["facets_cover", "hyperplane_section"]

_SAME = 1.0 - 1e3 * DUPLICATE_TOL  # normals this parallel are "the same hyperplane" (a hint only)


def _basis(a):
    """Orthonormal basis (n, n-1) of the complement of the unit vector ``a``."""
    q, _ = np.linalg.qr(np.column_stack([a, np.eye(a.size)]))
    return q[:, 1:a.size]


def hyperplane_section(R: Polytope, x0, N, Y, skip=None, outer=True):
    """``R ∩ H`` with ``H = {x0 + N y}``, as a polytope in ``y``, for ``|y| <= Y``.

    Rows whose normal is nearly parallel to ``H``'s (``|c N| < SECTION_PARALLEL_TOL``)
    are not normalised (their ``y`` part is round-off); on ``|y| <= Y`` their value
    is ``c x0 ± |c N| Y``.  ``outer=True`` (the covering set): such a row is
    dropped when it holds there within ``CONTAIN_TOL``, otherwise the section is
    refused (None: not used, conservative).  ``outer=False`` (the facet): such a
    row is dropped (the facet only grows, conservative) unless it excludes all
    of it, when the result is ``"empty"``.  Row ``skip`` (the facet's own row,
    identically tight on ``H``) is left out.
    """
    C = R.A @ N
    d = R.b - R.A @ x0
    nc = np.linalg.norm(C, axis=1)
    par = nc < SECTION_PARALLEL_TOL
    if skip is not None:
        par[skip] = False
    keep = ~par
    if skip is not None:
        keep[skip] = False
    if outer:
        if np.any(d[par] < nc[par] * Y - CONTAIN_TOL):
            return None
    elif np.any(d[par] < -nc[par] * Y - CONTAIN_TOL):
        return "empty"
    return Polytope(C[keep], d[keep])


def _bounds_P(P, a, beta):
    """True when ``P ⊆ {a x <= β + CONTAIN_TOL}`` (one LP over ``P``)."""
    res = solve_lp(-a, P.A, P.b)
    return res.status == OPTIMAL and -res.fun <= beta + CONTAIN_TOL


def facets_cover(P: Polytope, members, boxes):
    """Sufficient test of ``P ⊆ ∪ members`` (see the module docstring).

    Parameters
    ----------
    P : Polytope
        Full-dimensional.
    members : list of Polytope
    boxes : (lo, hi) arrays of shape (len(members), n)
        Boxes containing the members (widened by the caller); used only to
        pick which members are tried against a facet.

    Returns
    -------
    bool
        True: covered (up to slivers of radius ``<= MIN_RADIUS``).  False: not
        shown (the full covering test must decide).
    """
    if not members:
        return False
    lo, hi = boxes
    balls = [chebyshev_ball(R) for R in members]
    full = np.array([np.isfinite(r) and r > MIN_RADIUS and
                     float(np.max(R.A @ c - R.b, initial=-np.inf)) < 0
                     for R, (c, r) in zip(members, balls)])
    if not np.any(full):
        return False
    C = np.array([c if ok else np.full(P.dim, np.nan) for (c, _r), ok in zip(balls, full)])
    if not np.any(np.max(C[full] @ P.A.T - P.b, axis=1) < 0):
        return False  # no member meets the interior of P (as shown by its centre)
    idx = np.flatnonzero(full)
    for i in idx:
        R = members[i]
        meet = np.all((lo <= hi[i] + CONTAIN_TOL) & (hi >= lo[i] - CONTAIN_TOL), axis=1) & full
        meet[i] = False
        near = np.flatnonzero(meet)
        for row in range(R.n_rows):
            if not _facet_covered(P, members, C, near, R, row, (lo[i], hi[i])):
                return False
    return True


def _facet_covered(P, members, C, near, R, row, box):
    a, beta = R.A[row], R.b[row]
    lo_i, hi_i = box
    Y = float(np.linalg.norm(np.maximum(np.abs(lo_i - beta * a), np.abs(hi_i - beta * a))))
    beyond = near[C[near] @ a > beta] if near.size else near
    # order: members with the opposite row first (the facet-to-facet neighbour)
    if beyond.size:
        opp = np.array([bool(np.any((members[k].A @ a <= -_SAME) &
                                    (np.abs(members[k].b + beta) <= 1e3 * CONTAIN_TOL)))
                        for k in beyond])
        beyond = np.concatenate([beyond[opp], beyond[~opp]])
    x0 = beta * a
    N = _basis(a)
    F = hyperplane_section(R, x0, N, Y, skip=row, outer=False)
    if isinstance(F, str):
        return True  # the section is empty: no facet on this row
    sections = []
    for k in beyond:
        S = hyperplane_section(members[k], x0, N, Y)
        if S is None:
            continue
        if contains(S, F):
            return True
        sections.append(S)
    c, r = chebyshev_ball(F)
    if not r > MIN_RADIUS:
        return True  # redundant row or a thin facet (a sliver)
    if _bounds_P(P, a, beta):
        return True  # the facet lies on the boundary of P
    # members straddling H with their centre on the inner side: beyond H by an LP
    rest = np.setdiff1d(near, beyond)
    for k in rest:
        Rk = members[k]
        res = solve_lp(-a, Rk.A, Rk.b)
        if res.status != OPTIMAL or -res.fun <= beta + MIN_RADIUS:
            continue
        S = hyperplane_section(Rk, x0, N, Y)
        if S is None:
            continue
        if contains(S, F):
            return True
        sections.append(S)
    if not sections:
        return False
    from .cover_search import bounded_covers

    return bool(bounded_covers(F, sections)[0])  # undecided (work bound): not shown
