"""A quick, LP-free pre-check of the covering test: sampled witness points.

Deciding ``P ⊆ ∪Qᵢ`` exactly (:func:`pwactl.geometry.setdiff.covers`) can
take thousands of LPs when the ``Qᵢ`` overlap ``P`` in a nested way — and
in a growing layer sequence a new piece is usually *not* covered, with the
uncovered part a shell near its boundary.  So before the exact test we look
for a witness: points of ``P`` from a seeded hit-and-run walk and from rays
of the Chebyshev centre towards the boundary.  A point at least
``SAMPLE_MARGIN`` inside ``P`` and ``SAMPLE_MARGIN`` outside every ``Qᵢ``
proves "not covered" at once.  Finding none proves nothing and the exact
test runs.  The sampling is seeded per call, so answers are deterministic.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.chords import chord_limits
from pwactl.geometry.tolerances import SAMPLE_MARGIN

__all__ = ["sample_points", "has_uncovered_sample", "SAMPLES"]

#: Points tried per pre-check.
SAMPLES = 96


def sample_points(A, b, centre, count=SAMPLES, seed=0):
    """Points of ``{x : A x <= b}`` (bounded, ``centre`` interior): half near the boundary
    on random rays from the centre, half from a hit-and-run walk."""
    rng = np.random.default_rng(seed)
    n = A.shape[1]
    pts = [centre]
    x = centre.copy()
    for k in range(count):
        d = rng.standard_normal(n)
        d /= np.linalg.norm(d)
        if k % 2 == 0:
            _, tmax = chord_limits(A, b, centre, d)
            if np.isfinite(tmax):
                pts.append(centre + rng.uniform(0.9, 1.0) * tmax * d)
        else:
            tmin, tmax = chord_limits(A, b, x, d)
            if np.isfinite(tmin) and np.isfinite(tmax):
                x = x + rng.uniform(tmin, tmax) * d
                pts.append(x.copy())
    return np.array(pts)


def has_uncovered_sample(A, b, centre, polys, seed=0, count=SAMPLES) -> bool:
    """True when a sampled point of ``{A x <= b}`` lies outside every polytope of ``polys``
    (both by ``SAMPLE_MARGIN``): then the set is certainly not covered by them."""
    X = sample_points(A, b, centre, count, seed)
    X = X[np.all(X @ A.T <= b - SAMPLE_MARGIN, axis=1)]
    for P in polys:
        if X.shape[0] == 0:
            return False
        if P.n_rows == 0:
            return False
        X = X[np.max(X @ P.A.T - P.b, axis=1) > SAMPLE_MARGIN]
    return X.shape[0] > 0
