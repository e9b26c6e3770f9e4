"""The covering search of verify's set checks, with a bound on its work.

``P ⊆ ∪ Qs`` is decided by the depth-first split of geometry's covering test
(:mod:`pwactl.geometry.setdiff`: at every piece, re-filter the ``Qs`` by box
and overlap, try single-``Q`` containment, else split by the ``Q`` that
overlaps the piece most), written here as a generator of the *uncovered*
leaf pieces so that one walk both proves a cover and proposes holes, and with
a cap on the pieces it visits.  Same semantics as :func:`covers`: pieces of
Chebyshev radius ``<= MIN_RADIUS`` count as covered.

Work bound.  One search visits at most ``cover_visit_cap(len(Qs))`` =
``COVER_VISITS_PER_SET * (len(Qs) + 1)`` pieces (each visit: one Chebyshev
LP, at most one overlap LP per remaining candidate, and the LPs of one
split), so a check's work grows with the number of regions and pieces it
looks at, never with the combinatorics of a wrong cover (a damaged file's
layers make the split tree explode).  A search that reaches the cap raises
:class:`WorkBoundReached`; the callers then either try the next, more
decisive stage (shortcuts) or report the item as *undecided* -- a failure of
the check without a witness, never a pass.  The figure: on the good powertrain
result no search uses more than 12 % of its cap (``docs/verify.md``).
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import bounding_box, chebyshev_ball, contains
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.setdiff import BoxedPiece, overlapping, split_outside
from pwactl.geometry.tolerances import CONTAIN_TOL, MIN_RADIUS

__all__ = ["COVER_VISITS_PER_SET", "cover_visit_cap", "WorkBoundReached", "Search",
           "bounded_covers"]

#: Pieces one covering search may visit per candidate set (plus one): the time bound of
#: verify's covering checks (see the module docstring and docs/verify.md).
COVER_VISITS_PER_SET = 400


def cover_visit_cap(n_sets):
    """Most pieces a covering search over ``n_sets`` candidate sets visits."""
    return COVER_VISITS_PER_SET * (int(n_sets) + 1)


class WorkBoundReached(RuntimeError):
    """A covering search visited its cap of pieces without deciding."""


class Search:
    """One bounded walk over ``P \\ ∪ Qs``.

    Iterate :meth:`uncovered` for the uncovered leaf pieces (Polytopes of radius
    ``> min_radius``, depth first); ``visits`` counts the pieces visited so far.
    """

    def __init__(self, P: Polytope, Qs, min_radius=MIN_RADIUS, cap=None):
        self.P = P
        self.Qs = list(Qs)
        self.min_radius = min_radius
        self.cap = cover_visit_cap(len(self.Qs)) if cap is None else int(cap)
        self.visits = 0

    @property
    def load(self):
        """Pieces visited as a fraction of the cap (at most 1; a check reports the largest
        of its items as the note ``cover_load_max``)."""
        return min(self.visits, self.cap) / self.cap

    def uncovered(self):
        if chebyshev_ball(self.P)[1] <= self.min_radius:
            return
        cands = []
        for Q in self.Qs:
            lo, hi = bounding_box(Q)
            if np.all(lo <= hi):
                cands.append((Q, lo, hi))
        yield from self._walk(BoxedPiece(self.P), cands)

    def _walk(self, piece, cands):
        self.visits += 1
        if self.visits > self.cap:
            raise WorkBoundReached(f"covering search visited {self.cap} pieces without deciding")
        x0, r = chebyshev_ball(piece.poly)
        if r <= self.min_radius:
            return
        mr = self.min_radius
        P = piece.poly
        live = overlapping(P, piece.lo, piece.hi, x0, r, cands, mr)
        if not live:
            yield P
            return
        for _, Q, lo, hi in live:
            if np.all(lo <= piece.lo + CONTAIN_TOL) and np.all(piece.hi <= hi + CONTAIN_TOL) \
                    and contains(Q, P):
                return
        live.sort(key=lambda t: -t[0])  # split by the Q that overlaps the piece most
        Q = live[0][1]
        rest = [(Q2, lo, hi) for _, Q2, lo, hi in live[1:]]
        for R in split_outside(P, Q, mr, piece.lo, piece.hi):
            yield from self._walk(BoxedPiece(R), rest)


def bounded_covers(P, Qs, cap=None):
    """``(answer, load)``: ``answer`` True when ``P ⊆ ∪ Qs`` (up to slivers), False when
    not, None when the search reached its cap (undecided); ``load`` the fraction of the
    cap it used (:attr:`Search.load`)."""
    s = Search(P, Qs, cap=cap)
    try:
        hole = next(s.uncovered(), None)
    except WorkBoundReached:
        return None, s.load
    return hole is None, s.load
