"""Volume of a polytope: exact in low dimension, a Monte-Carlo estimate otherwise.

``exact``: qhull ``ConvexHull`` of the vertices (:func:`vertices`); used by
``auto`` for bounded full-dimensional sets of dimension ``<= 6``.
``mc``: uniform samples in the bounding box; the estimate is the box volume
times the fraction of samples inside ``P`` (``CONTAIN_TOL`` slack), with
standard error ``vol(box) sqrt(max(p (1 - p), 1/N) / N)`` (the floor keeps the
error honest when every or no sample hits).  Empty and
lower-dimensional sets (Chebyshev radius ``<= MIN_RADIUS``) have volume 0;
unbounded full-dimensional ones ``inf``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import GeometryError
from .operations import bounding_box, chebyshev_ball
from .polytope import Polytope
from .tolerances import MIN_RADIUS
from .vertices import vertices

__all__ = ["volume", "volume_estimate", "VolumeEstimate"]

EXACT_MAX_DIM = 6


@dataclass(frozen=True)
class VolumeEstimate:
    """A volume with its standard error (0 for exact) and the method used."""

    value: float
    stderr: float
    method: str


def volume_estimate(P: Polytope, method: str = "auto", rng=None, samples: int = 20000):
    """Volume of ``P`` as a :class:`VolumeEstimate` (see the module docstring)."""
    if method not in ("auto", "exact", "mc"):
        raise GeometryError(f"volume: unknown method {method!r} (auto, exact or mc)")
    n = P.dim
    r = chebyshev_ball(P)[1]
    if r <= MIN_RADIUS:
        return VolumeEstimate(0.0, 0.0, "exact")
    lo, hi = bounding_box(P)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return VolumeEstimate(np.inf, 0.0, "exact")
    if method == "exact" or (method == "auto" and n <= EXACT_MAX_DIM):
        if n == 1:
            return VolumeEstimate(float(hi[0] - lo[0]), 0.0, "exact")
        from scipy.spatial import ConvexHull

        return VolumeEstimate(float(ConvexHull(vertices(P)).volume), 0.0, "exact")
    rng = np.random.default_rng(0) if rng is None else rng
    X = rng.uniform(lo, hi, size=(samples, n))
    p = float(np.mean(P.contains_points(X)))
    box = float(np.prod(hi - lo))
    return VolumeEstimate(box * p, box * np.sqrt(max(p * (1 - p), 1.0 / samples) / samples), "mc")


def volume(P: Polytope, method: str = "auto", rng=None, samples: int = 20000) -> float:
    """Volume of ``P`` (float); see :func:`volume_estimate` for the error and method."""
    return volume_estimate(P, method=method, rng=rng, samples=samples).value
