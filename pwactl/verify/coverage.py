"""Set-level checks: coverage of the claimed controllable set, overlaps and the
layer order, and the hand-over between phases.

- coverage: every stored layer piece of layer j >= 1 lies in the union of the
  law's regions of layers <= j and the target (no holes, minimum time kept);
  every layer-0 piece lies in the target.  Fast path: the law's own regions of
  the piece (``layer == j``, ``piece == k``: the critical regions of its
  mp-QP, which partition it) are tried first with the facet test of
  :mod:`pwactl.verify.facet_cover` (a sound sufficient condition, one
  containment test per facet instead of a covering recursion); when it does
  not pass (the piece is not partitioned by its own regions alone, e.g. where
  lower layers cover parts of it), the piece is tested against its own
  regions, the target and the stored pieces of layers 1 .. j-1 that overlap
  it (few, large sets instead of hundreds of regions).  That pass is
  transitive, like decrease's successor shortcut: each of those lower pieces
  is itself covered by regions of its layer or below — this very check, by
  induction on the layer (layer-0 pieces: inside the target) — so a pass of
  every piece proves the claim, and a hole in a lower piece is reported at
  that piece.  Only when that does not pass either does the full covering
  test against every region of layers <= j whose box meets the piece and the
  target decide, and only it reports (confirmed) holes.  Notes count
  ``facet_test``, ``via_lower_pieces`` and ``full_test`` passes.
- overlaps: region pairs whose intersection has interior.  Same layer:
  reported (allowed).  A region placed before a region of a lower layer that
  it overlaps: failure — a first-hit search in the stored order would apply
  the higher layer's law there and lose minimum time.
- hand-over: X_set,this ⊆ K_N,next = target_next ∪ regions_next.

Holes are reported only at a witness checked by direct evaluation
(:func:`pwactl.verify.exact.confirmed_hole`): inside the piece (set) within
``VERIFY_TOL`` and outside every covering region / target by more than
``VERIFY_TOL`` (unit rows, scaled units).  An order-violating overlap is
reported only when the Chebyshev centre of the intersection, evaluated
directly, lies inside both regions by more than ``MIN_RADIUS``.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import chebyshev_ball, contains, intersect
from pwactl.geometry.setdiff import overlap_radius
from pwactl.geometry.tolerances import LOCATE_BOX_MARGIN, MIN_RADIUS

from .cover_search import bounded_covers
from .exact import confirmed_hole, exact_chebyshev, inside_depth, max_over, outside_depth
from .facet_cover import facets_cover
from .report import Failure

__all__ = ["coverage_items", "coverage_evaluate", "overlaps_items", "overlaps_evaluate",
           "handover_items", "handover_evaluate"]


def coverage_items(ctx, phase):
    """One item per stored layer piece: ``(layer, index)``."""
    pd = ctx.phases[phase]
    if pd.layers is None:
        return []
    return [(j, k) for j, layer in enumerate(pd.layers.layers) for k in range(len(layer))]


def _hole(P, cands):
    """Confirmed hole of ``P`` in ``∪ cands`` (:class:`~pwactl.verify.exact.Hole`)."""
    return confirmed_hole(P, cands, lambda x: outside_depth(x, cands))


def undecided_failure(index, what, hole, n_sets, other=-1):
    """The failure of an item whose covering search reached its work bound."""
    return Failure(index, f"not decided within the work bound: the covering search over "
                   f"{n_sets} sets reached its cap of {hole.cap} visited pieces "
                   f"without finding a confirmed hole or finishing the cover; the claim is "
                   f"not proved", None, what=what, other=other)


def coverage_evaluate(ctx, phase, item):
    """Piece ``item = (j, k)`` is covered by the law (layers <= j) and the target."""
    pd = ctx.phases[phase]
    j, k = item
    piece = pd.layers.layers[j][k].polytope
    target = pd.phase.target
    if j == 0:
        mg = max_over(piece, target.A, target.b)
        notes = {"unconfirmed": mg.unconfirmed}
        if mg.failed:
            return mg.value, Failure(k, f"target piece leaves the target by {-mg.value:.3e}",
                                     _wit(mg.point), what="piece"), notes
        return mg.value, None, notes
    own = pd.own_regions(j, k)
    load = 0.0
    if own.size:
        w = LOCATE_BOX_MARGIN  # boxes from fast LPs: widened (they only pick facet neighbours)
        if facets_cover(piece, [pd.polys[i] for i in own], (pd.lo[own] - w, pd.hi[own] + w)):
            return 0.0, None, {"unconfirmed": 0, "facet_test": 1}
    lo, hi = _box(piece)
    if j > 1:
        low = [pd.layers.layers[jj][kk].polytope for jj, kk in pd.lower_pieces(j, lo, hi)]
        low = [Q for Q in low if overlap_radius(piece, Q) > MIN_RADIUS]
        if low:
            ok, v = bounded_covers(piece, low + [pd.polys[i] for i in own] + [target])
            load = max(load, v)
            if ok:
                return 0.0, None, {"unconfirmed": 0, "via_lower_pieces": 1,
                                   "cover_load_max": load}
    near = pd.boxes_overlapping(lo, hi, np.flatnonzero(np.asarray(pd.law.layer) <= j))
    cands = [target] + [pd.polys[i] for i in near]
    h = _hole(piece, cands)
    notes = {"unconfirmed": h.unconfirmed, "cover_load_max": max(load, h.load)}
    if h.undecided:
        return -np.inf, undecided_failure(k, "piece", h, len(cands), other=j), notes
    if h.point is None:
        notes["full_test"] = 1
        return 0.0, None, notes
    return -h.depth, Failure(k, f"layer-{j} piece not covered by the law's regions of layers "
                             f"<= {j} and the target (hole; witness outside each by >= "
                             f"{h.depth:.3e})", _wit(h.point), what="piece", other=j), notes


def _box(P):
    from .context import bbox
    return bbox(P)


def overlaps_items(ctx, phase):
    """One item per law region (its pairs with later regions)."""
    return list(range(len(ctx.phases[phase].polys)))


def overlaps_evaluate(ctx, phase, r):
    """Overlaps of region ``r`` with later regions.

    Returns the margin ``MIN_RADIUS - radius`` of the first order-violating
    overlap in region order (``inf`` when none), a failure for it, and the
    number of same-layer overlaps (reported, allowed) as a note.
    """
    pd = ctx.phases[phase]
    layer = np.asarray(pd.law.layer)
    later = np.arange(r + 1, len(pd.polys))
    near = pd.boxes_overlapping(pd.lo[r], pd.hi[r], later)
    # only pairs that matter: same layer (reported) or a lower layer after r (order violation)
    near = near[layer[near] <= layer[r]]
    same = 0
    for q in near:
        I = intersect(pd.polys[r], pd.polys[q])
        c, rad = chebyshev_ball(I)
        if rad <= MIN_RADIUS:
            continue
        if layer[q] != layer[r]:  # a failure: confirm the radius exactly, at the evaluated centre
            c, rad = exact_chebyshev(I)
            if not np.all(np.isfinite(c)):
                continue
            rad = min(rad, -inside_depth(pd.polys[r], c), -inside_depth(pd.polys[q], c))
            if rad <= MIN_RADIUS:
                continue
        if layer[q] == layer[r]:
            same += 1
            continue
        # the first confirmed violation ends the item (work bound: a relabelled law makes
        # nearly every pair a violation, each confirmed by an exact LP)
        fail = Failure(r, f"region {r} (layer {layer[r]}) precedes region {q} (layer {layer[q]}) "
                       f"it overlaps (radius {rad:.3e}): first hit loses minimum time",
                       _wit(c), what="pair", other=int(q))
        return MIN_RADIUS - rad, fail, {"same_layer_overlaps": same}
    return np.inf, None, {"same_layer_overlaps": same}


def handover_items(ctx, phase):
    """One item when the phase names a next phase."""
    pd = ctx.phases[phase]
    return [pd.phase.hands_over_to] if pd.phase.hands_over_to else []


def handover_evaluate(ctx, phase, nxt):
    """X_set,this ⊆ target_next ∪ regions_next, with a witness when it fails."""
    pd = ctx.phases[phase]
    if nxt not in ctx.phases:
        return -np.inf, Failure(-1, f"hands over to {nxt!r}, which has no law in the file",
                                what="set")
    nd = ctx.phases[nxt]
    T = pd.phase.target
    if contains(nd.phase.target, T):
        return 0.0, None
    lo, hi = _box(T)
    cands = [nd.phase.target] + [nd.polys[i] for i in nd.boxes_overlapping(lo, hi)]
    h = _hole(T, cands)
    notes = {"unconfirmed": h.unconfirmed, "cover_load_max": h.load}
    if h.undecided:
        return -np.inf, undecided_failure(-1, "set", h, len(cands)), notes
    if h.point is None:
        return 0.0, None, notes
    return -h.depth, Failure(-1, f"target of {phase!r} not inside K_N of {nxt!r} (witness "
                             f"outside each of its sets by >= {h.depth:.3e})", _wit(h.point),
                             what="set"), notes


def _wit(x):
    if x is None:
        return None
    x = np.asarray(x, dtype=float).reshape(-1)
    return None if not np.all(np.isfinite(x)) else [float(v) for v in x]
