"""The reported volume of the layers matches an independent estimate.

What is claimed (one definition, the synthesis'
:class:`pwactl.reach.progress.VolumeEstimator`): per step ``j``,
``volume_fraction`` = vol(X ∩ (L_1 ∪ ... ∪ L_j)) / vol(X), where ``L_i`` is the
union of the stored pieces of layer ``i``; the target (layer 0) counts only
where a layer's piece covers it.  So a result whose target nothing reaches
claims 0, whatever the target's own volume.  ``volume_method`` says how it was
obtained (``"mc:20000:seed=0"``: Monte Carlo with 20 000 uniform states of the
bounding box of X, those in X kept).

The last row's claim is re-estimated here by independent code with the same
definition (uniform states of X by rejection from its bounding box, each tested
against every stored piece of layers >= 1 whose box holds it), with at least as
many states and another seed, and the two are compared within
``VOLUME_SIGMAS`` combined standard errors (binomial, plus a floor of one
state's weight so a fraction of exactly 0 or 1 is not over-confident; the
claim's states are those of its box that fell in X).  For ``"exact"`` claims
only the estimate's own error counts.  That the law realises these layers is
the ``coverage`` check's claim, not this one's.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.tolerances import LOCATE_BOX_MARGIN

from .context import bbox
from .report import Failure

__all__ = ["volume_items", "volume_evaluate", "estimate_fraction", "VOLUME_SIGMAS"]

#: Combined standard errors allowed between the claimed and the re-estimated fraction.
VOLUME_SIGMAS = 5.0
_MIN_SAMPLES = 20000
_SEED = 20240611


def _claim(pd):
    if pd.layers is None or not pd.layers.diagnostics:
        return None
    row = pd.layers.diagnostics[-1]
    return float(row.volume_fraction), str(row.volume_method)


def volume_items(ctx, phase):
    """One item when the phase reports a volume."""
    return ["volume"] if _claim(ctx.phases[phase]) is not None else []


def _uniform_in(P, count, rng):
    """``count`` uniform states of ``P`` by rejection from its box, and the fraction of
    box states accepted (None, nan when ``P`` is unbounded)."""
    lo, hi = bbox(P)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return None, float("nan")
    out, have, drawn = [], 0, 0
    while have < count:
        Z = rng.uniform(lo, hi, size=(max(count, 1000), P.dim))
        drawn += len(Z)
        Z = Z[P.contains_points(Z, 0.0)]
        out.append(Z)
        have += len(Z)
    return np.vstack(out)[:count], have / drawn


def _layer_pieces(pd):
    """The stored pieces of layers >= 1 (what the claim counts)."""
    if pd.layers is None:
        return []
    return [pc.polytope for layer in pd.layers.layers[1:] for pc in layer]


def estimate_fraction(pd, count, rng):
    """Monte Carlo estimate of vol(X ∩ ∪ pieces of layers >= 1) / vol(X) with ``count``
    states, and the fraction of X's box that X fills (None, nan when X is unbounded)."""
    Z, accepted = _uniform_in(pd.phase.X, count, rng)
    if Z is None:
        return None, accepted
    inside = np.zeros(len(Z), dtype=bool)
    for P in _layer_pieces(pd):
        todo = ~inside
        if not np.any(todo):
            break
        lo, hi = bbox(P)
        box = np.all((Z >= lo - LOCATE_BOX_MARGIN) & (Z <= hi + LOCATE_BOX_MARGIN), axis=1) & todo
        if np.any(box):
            idx = np.flatnonzero(box)
            inside[idx[P.contains_points(Z[idx], 0.0)]] = True
    return float(np.mean(inside)), accepted


def _claimed_samples(method):
    parts = method.split(":")
    if parts[0] == "mc" and len(parts) > 1:
        try:
            return int(parts[1])
        except ValueError:
            return None
    return None


def volume_evaluate(ctx, phase, _item):
    """Compare the last step's ``volume_fraction`` with a fresh estimate."""
    pd = ctx.phases[phase]
    claimed, method = _claim(pd)
    n_claim = _claimed_samples(method)
    if method != "exact" and n_claim is None:
        return -np.inf, Failure(-1, f"unknown volume method {method!r}", what="set")
    count = max(_MIN_SAMPLES, n_claim or 0)
    est, accepted = estimate_fraction(pd, count, np.random.default_rng(_SEED))
    if est is None:
        return -np.inf, Failure(-1, "state constraint set X is unbounded", what="set")
    # the claim drew n_claim states in X's box and kept those in X
    n_x = max(1.0, n_claim * accepted) if n_claim else 0.0
    p = min(max(0.5 * (est + claimed), 1.0 / count), 1.0 - 1.0 / count)
    var = p * (1 - p) / count + (p * (1 - p) / n_x if n_x else 0.0)
    allowed = VOLUME_SIGMAS * np.sqrt(var)
    margin = allowed - abs(est - claimed)
    notes = {"claimed": claimed, "estimated": est, "method": method}
    if margin < 0:
        return margin, Failure(-1, f"reported volume fraction {claimed:.4f} ({method}) of the "
                               f"layers' pieces but re-estimated {est:.4f} ± {allowed:.4f}",
                               what="set"), notes
    return margin, None, notes
