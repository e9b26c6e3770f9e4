"""The reported volume of K_N matches an independent estimate.

The synthesis stores, per step, ``volume_fraction`` = vol(K_j ∩ X) / vol(X) and
how it was obtained (``volume_method``, e.g. ``"mc:20000:seed=0"`` — Monte
Carlo with 20 000 uniform states of X).  The last row's claim is re-estimated
here with the same estimator (uniform states of X by rejection from its
bounding box, membership in the target or any law region), with at least as
many states and an independent seed, and the two are compared within
``VOLUME_SIGMAS`` combined standard errors (binomial, plus a floor of one
state's weight so a fraction of exactly 0 or 1 is not over-confident).
For ``"exact"`` claims only the estimate's own error counts.
"""

from __future__ import annotations

import numpy as np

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
    lo, hi = bbox(P)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return None
    out, have = [], 0
    while have < count:
        Z = rng.uniform(lo, hi, size=(max(count, 1000), P.dim))
        Z = Z[P.contains_points(Z, 0.0)]
        out.append(Z)
        have += len(Z)
    return np.vstack(out)[:count]


def estimate_fraction(pd, count, rng):
    """Monte Carlo estimate of vol((target ∪ regions) ∩ X) / vol(X) with ``count`` states."""
    X = pd.phase.X
    Z = _uniform_in(X, count, rng)
    if Z is None:
        return None
    inside = pd.phase.target.contains_points(Z, 0.0)
    for r, P in enumerate(pd.polys):
        todo = ~inside
        if not np.any(todo):
            break
        box = np.all((Z >= pd.lo[r]) & (Z <= pd.hi[r]), axis=1) & todo
        if np.any(box):
            idx = np.flatnonzero(box)
            inside[idx[P.contains_points(Z[idx], 0.0)]] = True
    return float(np.mean(inside))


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
    est = estimate_fraction(pd, count, np.random.default_rng(_SEED))
    if est is None:
        return -np.inf, Failure(-1, "state constraint set X is unbounded", what="set")
    p = min(max(0.5 * (est + claimed), 1.0 / count), 1.0 - 1.0 / count)
    var = p * (1 - p) / count + (p * (1 - p) / n_claim if n_claim else 0.0)
    allowed = VOLUME_SIGMAS * np.sqrt(var)
    margin = allowed - abs(est - claimed)
    if margin < 0:
        return margin, Failure(-1, f"reported volume fraction {claimed:.4f} ({method}) but "
                               f"re-estimated {est:.4f} ± {allowed:.4f}", what="set")
    return margin, None, {"claimed": claimed, "estimated": est, "method": method}
