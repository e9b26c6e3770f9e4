"""One-step decrease: every region of layer j maps, under its mode and its affine
law, into the target (j = 1) or into the union of regions of strictly lower
layers (j > 1).  Together with coverage this proves that every state of K_N
reaches the target within its layer index.

For region ``R`` with closed loop ``x+ = M x + t`` (``M = A + B F``, possibly
singular) nothing is projected: the image lies in a polytope ``Q`` iff
``max_{x in R} q_k'(M x + t) <= b_k`` for every row of ``Q`` (LPs over ``R``),
and it lies in a union ``∪ Q_i`` iff ``R ⊆ ∪ {x : M x + t ∈ Q_i}`` — a covering
test on the preimages, done by :func:`pwactl.geometry.covers`.  The cheap
single-set test against the stored successor piece is tried first; only when
it fails is the union tested.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import intersect, preimage
from pwactl.geometry.tolerances import CONTAIN_TOL

from .context import max_over, union_tools
from .report import Failure

__all__ = ["decrease_items", "decrease_evaluate", "image_margin"]


def decrease_items(ctx, phase):
    """One item per law region."""
    return list(range(len(ctx.phases[phase].polys)))


def image_margin(P, M, t, Q):
    """Worst slack of ``M x + t ∈ Q`` over ``x ∈ P`` and the maximiser."""
    margin, _row, x = max_over(P, Q.A @ M, Q.b - Q.A @ t)
    return margin, x


def decrease_evaluate(ctx, phase, r):
    """Region ``r``'s image lies in the target (layer 1) or in the union of the
    regions of lower layers and the target (layer > 1)."""
    pd = ctx.phases[phase]
    j = int(pd.law.layer[r])
    M, t = pd.M[r], pd.t[r]
    if not np.all(np.isfinite(M)):
        return -np.inf, Failure(r, "no dynamics for the region (bad mode index)")
    if j < 1:
        return -np.inf, Failure(r, f"layer index {j} < 1")
    P = pd.polys[r]
    target = pd.phase.target
    if j == 1:
        margin, x = image_margin(P, M, t, target)
        if margin < -CONTAIN_TOL:
            return margin, Failure(r, f"image leaves the target by {-margin:.3e}", _wit(x))
        return margin, None
    succ = pd.successor_set(r)
    if succ is not None:
        margin, x = image_margin(P, M, t, succ)
        if margin >= -CONTAIN_TOL:
            return margin, None
    # the union of lower layers (and the target): cover R by the preimages
    covers, uncovered_point = union_tools()
    cands = [target] + [pd.polys[k] for k in pd.lower(j)]
    pre = [intersect(P, preimage(Q, M, t)) for Q in cands]
    if covers(P, pre):
        return 0.0, None
    w = uncovered_point(P, pre)
    msg = (f"image not inside the union of layers < {j} and the target"
           + ("" if succ is not None else " (stored successor index names no piece)"))
    f = Failure(r, msg, _wit(w), other=int(pd.law.successor[r]))
    if w is None:
        return -np.inf, f
    xp = M @ np.asarray(w) + t
    depth = max(float(np.min(Q.b - Q.A @ xp, initial=np.inf)) for Q in cands)
    return min(depth, -CONTAIN_TOL), f


def _wit(x):
    return None if x is None else [float(v) for v in np.asarray(x).reshape(-1)]
