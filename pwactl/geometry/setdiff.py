"""Set difference ``P \\ ∪Qᵢ``, the covering test ``P ⊆ ∪Qᵢ`` and its witness.

Semantics (all three functions agree)
-------------------------------------
Only full-dimensional sets count: a piece whose Chebyshev radius is at most
``min_radius`` (default ``MIN_RADIUS``) is treated as empty.  So
:func:`set_difference` returns only pieces with radius ``> min_radius``
(thinner slivers of ``P \\ ∪Qᵢ`` — e.g. gaps narrower than ``2 MIN_RADIUS``
between neighbouring ``Qᵢ`` — are dropped), :func:`covers` is True exactly
when that list would be empty, and :func:`uncovered_point` returns a point
of a non-dropped piece.  Two sets *overlap* when their intersection has
Chebyshev radius ``> min_radius``.  Bounding-box comparisons use the slack
``CONTAIN_TOL``.

Algorithm
---------
``P \\ Q`` for one convex ``Q = {a_j x <= β_j, j = 1..m}`` is the disjoint
union of ``P ∩ {a_1 x <= β_1, …, a_{j-1} x <= β_{j-1}, a_j x >= β_j}``.
The covering test recurses on those pieces and, at every piece, first
re-filters the ``Qᵢ`` by bounding boxes and by the overlap LP, then tries
single-``Qᵢ`` containment (bounding-box prefilter, then LPs), and only then
splits by the ``Qᵢ`` overlapping the piece most.  It stops at the first
uncovered piece and never builds the whole difference.
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError
from .operations import bounding_box, chebyshev_ball, contains, intersect, minimal
from .polytope import Polytope
from .tolerances import CONTAIN_TOL, MIN_RADIUS

__all__ = ["set_difference", "covers", "uncovered_point", "overlap_radius", "polytopes_overlap",
           "overlapping", "split_outside", "BoxedPiece"]

_MINIMAL_ABOVE = 40  # a piece with more rows than this is reduced before it is split further


def overlap_radius(P: Polytope, Q: Polytope) -> float:
    """Chebyshev radius of ``P ∩ Q`` (negative when disjoint, ``inf`` when unbounded)."""
    return chebyshev_ball(intersect(P, Q))[1]


def polytopes_overlap(P: Polytope, Q: Polytope, min_radius: float = MIN_RADIUS) -> bool:
    """True when ``P ∩ Q`` has interior: Chebyshev radius ``> min_radius``.

    Same answer as :func:`pwactl.geometry.operations.overlaps` for the
    default ``min_radius``; a bounding-box test is not worth its LPs for a
    single pair, so this is the one-LP test.
    """
    return overlap_radius(P, Q) > min_radius


class BoxedPiece:
    """A polytope with its bounding box (computed when not given)."""

    __slots__ = ("poly", "lo", "hi")

    def __init__(self, poly, lo=None, hi=None):
        self.poly = poly
        if lo is None:
            lo, hi = bounding_box(poly)
        self.lo, self.hi = lo, hi


def _boxes_meet(lo1, hi1, lo2, hi2):
    return bool(np.all(lo1 <= hi2 + CONTAIN_TOL) and np.all(lo2 <= hi1 + CONTAIN_TOL))


def _box_inside(lo_in, hi_in, lo_out, hi_out):
    return bool(np.all(lo_out <= lo_in + CONTAIN_TOL) and np.all(hi_in <= hi_out + CONTAIN_TOL))


def _box_range(A, lo, hi):
    """``(min, max)`` of each row ``a x`` over the box ``[lo, hi]`` (±inf where unbounded)."""
    lo = np.maximum(lo, -1e300)  # ±inf -> ±1e300: 0 * bound stays 0, a * bound stays huge
    hi = np.minimum(hi, 1e300)
    Ap = np.maximum(A, 0.0)
    An = np.minimum(A, 0.0)
    return Ap @ lo + An @ hi, Ap @ hi + An @ lo


def _thin_against(A, b, lo, hi, width):
    """True when some unit row ``a x <= beta`` has ``a x >= beta - width`` on all of the box:
    then the box's set ∩ {A x <= b} lies in a slab of that width (radius ``<= width / 2``)."""
    if A.shape[0] == 0:
        return False
    low, _ = _box_range(A, lo, hi)
    return bool(np.any(low >= b - width))


def split_outside(R: Polytope, Q: Polytope, min_radius, lo=None, hi=None):
    """Pieces (radius ``> min_radius``) of ``R \\ Q``: pairwise interior-disjoint polytopes.

    ``lo, hi`` (optional) is an outer box of ``R``: a row whose range over it
    shows that a candidate lies in a slab of width ``min_radius`` (radius at
    most ``min_radius / 2``) needs no Chebyshev LP.
    """
    pieces = []
    A, b = R.A, R.b
    if lo is not None:
        low, high = _box_range(Q.A, lo, hi)
    for i, (a, beta) in enumerate(zip(Q.A, Q.b)):
        # cand = R ∩ {a x >= beta}: thin when max a x over R's box is <= beta + min_radius
        if lo is None or high[i] > beta + min_radius:
            cand = Polytope(np.vstack([A, -a[None, :]]), np.append(b, -beta), normalise=False)
            if chebyshev_ball(cand)[1] > min_radius:
                if cand.n_rows > _MINIMAL_ABOVE:
                    cand = minimal(cand)
                pieces.append(cand)
        A = np.vstack([A, a[None, :]])
        b = np.append(b, beta)
        if lo is not None and low[i] >= beta - min_radius:
            break  # the rest lies in the slab beta - min_radius <= a x <= beta: thin
        if chebyshev_ball(Polytope(A, b, normalise=False))[1] <= min_radius:
            break  # what is left of R lies inside Q (or is thin)
    return pieces


def _prepare(P, Qs):
    P = P if isinstance(P, Polytope) else Polytope(*P)
    Qs = list(Qs)
    for Q in Qs:
        if Q.dim != P.dim:
            raise GeometryError(f"set difference: dimension {Q.dim} differs from P's {P.dim}")
    return P, Qs


def set_difference(P: Polytope, Qs, min_radius: float = MIN_RADIUS) -> list[Polytope]:
    """``P \\ ∪Qᵢ`` as a list of pairwise interior-disjoint polytopes (minimal form).

    Parameters
    ----------
    P : Polytope
    Qs : iterable of Polytope
        Same dimension as ``P``; may overlap each other, be empty, thin or unbounded.
    min_radius : float
        Pieces with Chebyshev radius ``<= min_radius`` are dropped (default
        ``MIN_RADIUS``), so only full-dimensional pieces are returned and a
        lower-dimensional or empty ``P`` gives ``[]``.

    Returns
    -------
    list of Polytope
        Each piece lies in ``P`` and outside the interior of every ``Qᵢ``;
        together with ``P ∩ ∪Qᵢ`` they cover ``P`` up to the dropped slivers.
    """
    P, Qs = _prepare(P, Qs)
    if chebyshev_ball(P)[1] <= min_radius:
        return []
    pieces = [BoxedPiece(P)]
    for Q in Qs:
        qlo, qhi = bounding_box(Q)
        if not np.all(qlo <= qhi):
            continue  # empty Q
        Qm = None
        new = []
        for piece in pieces:
            if not _boxes_meet(piece.lo, piece.hi, qlo, qhi) or \
                    overlap_radius(piece.poly, Q) <= min_radius:
                new.append(piece)
                continue
            if Qm is None:
                Qm = minimal(Q)
            new.extend(BoxedPiece(R) for R in split_outside(piece.poly, Qm, min_radius))
        pieces = new
        if not pieces:
            break
    return [minimal(p.poly) for p in pieces]


def overlapping(P, lo_p, hi_p, x0, r, cands, min_radius):
    """The candidates ``[(Q, lo, hi)]`` that overlap ``P`` (box ``lo_p..hi_p``, Chebyshev
    ball ``x0, r``) with interior: ``[(radius or a lower bound of it, Q, lo, hi)]``.

    Overlap pre-tests without LPs: a row of ``Q`` (of ``P``) whose range over ``P``'s
    (``Q``'s) box is within ``min_radius`` of its bound proves ``radius(P ∩ Q) <=
    min_radius / 2`` (no overlap); a Chebyshev centre of ``P`` with margin ``> min_radius``
    in ``Q`` proves overlap (radius at least the smaller of the two).  Otherwise the
    overlap LP.
    """
    if cands:  # vectorised bounding-box prefilter
        LO = np.array([c[1] for c in cands])
        HI = np.array([c[2] for c in cands])
        meet = np.all(LO <= hi_p + CONTAIN_TOL, axis=1) & np.all(lo_p <= HI + CONTAIN_TOL, axis=1)
        cands = [cands[k] for k in np.flatnonzero(meet)]
    live = []
    for Q, lo, hi in cands:
        if _thin_against(Q.A, Q.b, lo_p, hi_p, min_radius) or \
                _thin_against(P.A, P.b, lo, hi, min_radius):
            continue
        mq = float(np.min(Q.b - Q.A @ x0)) if Q.n_rows and np.isfinite(r) else -np.inf
        if min(r, mq) > min_radius:
            live.append((min(r, mq), Q, lo, hi))  # a lower bound of the overlap radius
            continue
        rq = overlap_radius(P, Q)
        if rq > min_radius:
            live.append((rq, Q, lo, hi))
    return live


def _first_uncovered(piece: BoxedPiece, cands, min_radius):
    """An uncovered sub-piece of ``piece`` (radius > min_radius) or None; ``cands`` = [(Q, lo, hi)]
    (the overlaps by :func:`overlapping`)."""
    x0, r = chebyshev_ball(piece.poly)
    if r <= min_radius:
        return None
    P = piece.poly
    live = overlapping(P, piece.lo, piece.hi, x0, r, cands, min_radius)
    if not live:
        return piece
    for _, Q, lo, hi in live:
        if _box_inside(piece.lo, piece.hi, lo, hi) and contains(Q, P):
            return None
    live.sort(key=lambda t: -t[0])  # split by the Q that overlaps the piece most
    _, Q, _, _ = live[0]
    rest = [(Q2, lo, hi) for _, Q2, lo, hi in live[1:]]
    for R in split_outside(P, Q, min_radius, piece.lo, piece.hi):
        w = _first_uncovered(BoxedPiece(R), rest, min_radius)
        if w is not None:
            return w
    return None


def _uncovered_piece(P, Qs, min_radius):
    P, Qs = _prepare(P, Qs)
    if chebyshev_ball(P)[1] <= min_radius:
        return P, Qs, None
    cands = []
    for Q in Qs:
        lo, hi = bounding_box(Q)
        if np.all(lo <= hi):
            cands.append((Q, lo, hi))
    return P, Qs, _first_uncovered(BoxedPiece(P), cands, min_radius)


def covers(P: Polytope, Qs, min_radius: float = MIN_RADIUS) -> bool:
    """True when ``P ⊆ ∪Qᵢ`` up to slivers of radius ``<= min_radius``.

    Exactly ``set_difference(P, Qs, min_radius) == []`` but without building
    the difference (see the module docstring for the recursion and its
    prefilters).  An empty or lower-dimensional ``P`` is covered by anything.
    """
    return _uncovered_piece(P, Qs, min_radius)[2] is None


def uncovered_point(P: Polytope, Qs, min_radius: float = MIN_RADIUS, rng=None):
    """A point of ``P`` outside every ``Qᵢ``, or None when :func:`covers` is True.

    The point comes from an uncovered piece (radius ``> min_radius``): its
    Chebyshev centre, or, if that lies in some (thin) ``Qᵢ``, the first of 64
    random points of the piece's inscribed ball that lies outside every
    ``Qᵢ`` by more than ``CONTAIN_TOL`` in at least one row.  If none does
    (only possible when thin ``Qᵢ`` crowd the piece), the centre is returned.
    """
    P, Qs, piece = _uncovered_piece(P, Qs, min_radius)
    if piece is None:
        return None
    x0, r = chebyshev_ball(piece.poly)
    if not np.isfinite(r):
        r = 1.0
    rng = np.random.default_rng(0) if rng is None else rng
    trial = [x0]
    for _ in range(64):
        d = rng.standard_normal(P.dim)
        d *= 0.9 * r * rng.uniform() ** (1.0 / P.dim) / max(np.linalg.norm(d), 1e-300)
        trial.append(x0 + d)
    for x in trial:
        if not any(Q.contains_point(x) for Q in Qs):
            return x
    return x0
