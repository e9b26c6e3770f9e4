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

from pwactl.geometry.chords import chord_limits_many
from pwactl.geometry.tolerances import SAMPLE_MARGIN

__all__ = ["sample_points", "has_uncovered_sample", "SAMPLES"]

#: Points tried per pre-check.
SAMPLES = 96
#: Independent hit-and-run chains of :func:`sample_points`.
CHAINS = 4


def sample_points(A, b, centre, count=SAMPLES, seed=0):
    """Points of ``{x : A x <= b}`` (bounded, ``centre`` interior): the centre, about half
    near the boundary on random rays from the centre, the rest from ``CHAINS`` independent
    hit-and-run walks started at the centre (all vectorised over rays and chains)."""
    rng = np.random.default_rng(seed)
    n = A.shape[1]
    n_rays = (count + 1) // 2
    D = rng.standard_normal((n_rays, n))
    D /= np.linalg.norm(D, axis=1)[:, None]
    _, tmax = chord_limits_many(A, b, np.broadcast_to(centre, D.shape), D)
    ok = np.isfinite(tmax)
    frac = rng.uniform(0.9, 1.0, n_rays)
    pts = [centre[None, :], centre + (frac[ok] * tmax[ok])[:, None] * D[ok]]
    walk = count - n_rays
    chains = min(CHAINS, max(walk, 1))
    X = np.repeat(centre[None, :], chains, axis=0)
    for _ in range(-(-walk // chains)):
        D = rng.standard_normal((chains, n))
        D /= np.linalg.norm(D, axis=1)[:, None]
        tmin, tmax = chord_limits_many(A, b, X, D)
        ok = np.isfinite(tmin) & np.isfinite(tmax)
        step = rng.uniform(np.where(ok, tmin, 0.0), np.where(ok, tmax, 0.0))
        X = np.where(ok[:, None], X + step[:, None] * D, X)
        pts.append(X[ok])
    return np.vstack(pts)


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
