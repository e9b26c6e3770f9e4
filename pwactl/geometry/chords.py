"""Chords of a polytope along a line: the building block of ray shooting and
hit-and-run sampling (used by the synthesis' covering pre-check and by verify's
sampled cross-checks)."""

from __future__ import annotations

import numpy as np

from .tolerances import RAY_PARALLEL_TOL

__all__ = ["chord_limits"]


def chord_limits(A, b, x, d):
    """``(tmin, tmax)`` such that ``x + t d`` satisfies ``A y <= b`` exactly for
    ``tmin <= t <= tmax`` (``x`` inside).  Rows with ``|a d| <= RAY_PARALLEL_TOL``
    are ignored; ``±inf`` where the line leaves through no row."""
    ad = A @ d
    slack = b - A @ x
    with np.errstate(divide="ignore", invalid="ignore"):
        t = slack / ad
    tmax = np.min(t[ad > RAY_PARALLEL_TOL], initial=np.inf)
    tmin = np.max(t[ad < -RAY_PARALLEL_TOL], initial=-np.inf)
    return tmin, tmax
