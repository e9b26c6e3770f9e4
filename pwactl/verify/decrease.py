"""One-step decrease: every region of layer j maps, under its mode and its affine
law, into the target (j = 1) or into the union of regions of strictly lower
layers (j > 1).  Together with coverage this proves that every state of K_N
reaches the target within its layer index.

For region ``R`` with closed loop ``x+ = M x + t`` (``M = A + B F``, possibly
singular) nothing is projected: the image lies in a polytope ``Q`` iff
``max_{x in R} q_k'(M x + t) <= b_k`` for every row of ``Q`` (LPs over ``R``;
``q_k`` is a unit row and ``q_k' M`` is not re-normalised, so the margin is the
distance of the successor state from ``Q``'s facet, in scaled state units of
``x+``: a singular or contracting ``M`` does not inflate round-off), and it lies in a union ``∪ Q_i`` iff
``R ⊆ ∪ {x : M x + t ∈ Q_i}`` — a covering test on the preimages, done by
:func:`pwactl.geometry.covers`.  The cheap single-set test against the stored
successor piece is tried first; only when it fails is the union tested.

Why the successor shortcut is enough (transitivity).  The law of region ``R``
(layer ``j``, ``successor = s``) steers into the stored layer piece
``S = pieces[j-1][s]``.  If ``M R + t ⊆ S`` (checked exactly, one LP per row
of ``S``) and ``S ⊆ target ∪ {regions of layers <= j-1}`` — which is exactly
what the ``coverage`` check establishes once per piece (and reports, with a
confirmed hole, when it fails) — then ``M R + t`` lies in the union of the
strictly lower layers and the target.  So a ``decrease`` pass through the
shortcut is conditional on ``coverage`` passing for that piece: the two
checks together prove the one-step decrease; a damaged piece cover is
reported by ``coverage`` (not twice).  The count of regions decided this way
is the note ``via_successor``.  When the image leaves ``S`` (or no successor
is stored), the same argument is tried with the union of all stored pieces of
layers ``1 .. j-1`` and the target (note ``via_lower_pieces``); only then does
the full union test over the lower-layer regions whose box meets the image's
box decide, and only it reports decrease failures.

A clipped law's input is piecewise affine on its region (gain clipped to its
bounds, then projected onto U(x)): its regions are decided by
:func:`pwactl.verify.clipped.clipped_decrease_evaluate` (into the stored
successor piece, exactly), not by the closed loop ``M x + t`` below.

A robust phase (``Phase.uncertainty``) is not checked here but by ``robust_decrease``
(:mod:`pwactl.verify.robust`: every vertex model, the worst disturbance).

A failure is reported only when confirmed (:mod:`pwactl.verify.exact`): for
a single set, by an exact HiGHS LP and its maximiser evaluated; for the union,
at a witness ``x`` inside ``R`` (within ``VERIFY_TOL``) whose successor
``M x + t`` lies outside every candidate set (target, lower-layer regions) by
more than ``VERIFY_TOL`` in each one's unit rows.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import intersect, preimage
from .clipped import clipped_decrease_evaluate, is_clipped
from .cover_search import bounded_covers
from .coverage import undecided_failure
from .exact import confirmed_hole, max_over, outside_depth, rows_certified
from .report import Failure

__all__ = ["decrease_items", "decrease_evaluate", "image_margin"]


def decrease_items(ctx, phase):
    """One item per law region of a nominal phase; a robust phase's decrease is the
    ``robust_decrease`` check (:mod:`pwactl.verify.robust`)."""
    pd = ctx.phases[phase]
    if getattr(pd.phase, "uncertainty", None) is not None:
        return []
    return list(range(len(pd.polys)))


def image_margin(P, M, t, Q, box=None, outer=None):
    """:class:`~pwactl.verify.exact.Margin` of ``M x + t ∈ Q`` over ``x ∈ P``
    (``outer``: a certified box of ``P``, see :func:`~pwactl.verify.exact.max_over`)."""
    return max_over(P, Q.A @ M, Q.b - Q.A @ t, box=box, outer=outer)


def decrease_evaluate(ctx, phase, r):
    """Region ``r``'s image lies in the target (layer 1) or in the union of the
    regions of lower layers and the target (layer > 1)."""
    pd = ctx.phases[phase]
    if is_clipped(pd):  # piecewise affine on the region: its own exact test
        return clipped_decrease_evaluate(ctx, phase, r)
    j = int(pd.law.layer[r])
    M, t = pd.M[r], pd.t[r]
    if not np.all(np.isfinite(M)):
        return -np.inf, Failure(r, "no dynamics for the region (bad mode index)")
    if j < 1:
        return -np.inf, Failure(r, f"layer index {j} < 1")
    P = pd.polys[r]
    target = pd.phase.target
    if j == 1:
        mg = image_margin(P, M, t, target, pd.box(r), pd.outer(r))
        notes = {"unconfirmed": mg.unconfirmed}
        if mg.failed:
            return mg.value, Failure(r, f"image leaves the target by {-mg.value:.3e}",
                                     _wit(mg.point)), notes
        return mg.value, None, notes
    succ = pd.successor_set(r)
    unconfirmed = 0
    if succ is not None:
        mg = image_margin(P, M, t, succ, pd.box(r), pd.outer(r))
        unconfirmed += mg.unconfirmed
        if not mg.failed:
            return mg.value, None, {"unconfirmed": unconfirmed, "via_successor": 1}
    # transitive stage: the image in the union of the stored pieces of layers 1 .. j-1 and the
    # target (few, large sets; each piece is covered by regions of its layer or below: the
    # coverage check) -- only a pass is taken from here
    ilo, ihi = _image_box(pd, r)
    load = 0.0
    if ilo is not None:
        low = [pd.layers.layers[jj][kk].polytope for jj, kk in pd.lower_pieces(j, ilo, ihi)]
        # the target or one lower piece holding the whole image (a pass-only test, ~1 LP per
        # other set): a law whose layer labels are wrong still maps into the stored pieces
        for Q in [target] + low:
            if rows_certified(P, Q.A @ M, Q.b - Q.A @ t, pd.box(r), pd.outer(r)):
                return 0.0, None, {"unconfirmed": unconfirmed, "via_lower_pieces": 1}
        if low:
            pre = [intersect(P, preimage(Q, M, t)) for Q in [target] + low]
            ok, load = bounded_covers(P, pre)
            if ok:
                return 0.0, None, {"unconfirmed": unconfirmed, "via_lower_pieces": 1,
                                   "cover_load_max": load}
    # the union of lower layers (and the target): cover R by the preimages of the regions
    # whose box meets the image's box (interval image of R's certified box); the others
    # cannot meet the image, so leaving them out changes neither the answer nor a witness
    cands = [target] + [pd.polys[k] for k in _near_image(pd, r, j)]
    pre = [intersect(P, preimage(Q, M, t)) for Q in cands]
    h = confirmed_hole(P, pre, lambda x: outside_depth(M @ x + t, cands))
    notes = {"unconfirmed": unconfirmed + h.unconfirmed, "cover_load_max": max(load, h.load)}
    if h.undecided:
        return -np.inf, undecided_failure(r, "region", h, len(pre)), notes
    if h.point is None:
        return 0.0, None, notes
    msg = (f"image not inside the union of layers < {j} and the target (successor outside "
           f"each by >= {h.depth:.3e})"
           + ("" if succ is not None else " (stored successor index names no piece)"))
    return -h.depth, Failure(r, msg, _wit(h.point), other=int(pd.law.successor[r])), notes


def _image_box(pd, r):
    """Box of ``M R + t`` (interval image of R's certified box), or (None, None)."""
    box = pd.outer(r)
    if box is None or not (np.all(np.isfinite(box[0])) and np.all(np.isfinite(box[1]))):
        return None, None
    c, h = 0.5 * (box[0] + box[1]), 0.5 * (box[1] - box[0])
    centre = pd.M[r] @ c + pd.t[r]
    half = np.abs(pd.M[r]) @ h
    return centre - half, centre + half


def _near_image(pd, r, j):
    """Regions of layers < ``j`` whose (widened) box meets the box of ``M R + t``."""
    lo, hi = _image_box(pd, r)
    if lo is None:
        return pd.lower(j)
    return pd.boxes_overlapping(lo, hi, pd.lower(j))


def _wit(x):
    return None if x is None else [float(v) for v in np.asarray(x).reshape(-1)]
