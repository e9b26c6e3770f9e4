"""Chords of a polytope along a line: the building block of ray shooting and
hit-and-run sampling (used by the synthesis' covering pre-check and by verify's
sampled cross-checks)."""

from __future__ import annotations

import numpy as np

from .tolerances import RAY_PARALLEL_TOL

__all__ = ["chord_limits", "chord_limits_many"]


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


def chord_limits_many(A, b, X, D):
    """:func:`chord_limits` for many lines at once: rows of ``X`` (points inside) and ``D``
    (directions), shape ``(k, n)``; returns arrays ``tmin, tmax`` of shape ``(k,)``."""
    # products summed coordinate by coordinate with elementwise operations: exact IEEE
    # results independent of memory alignment (BLAS and einsum kernels may sum in an
    # alignment-dependent order), so every process gets the same bits
    AD = np.zeros((D.shape[0], A.shape[0]))
    AX = np.zeros_like(AD)
    for i in range(A.shape[1]):
        AD += D[:, i, None] * A[None, :, i]
        AX += X[:, i, None] * A[None, :, i]
    slack = b[None, :] - AX
    with np.errstate(divide="ignore", invalid="ignore"):
        T = slack / AD
    tmax = np.min(np.where(AD > RAY_PARALLEL_TOL, T, np.inf), axis=1, initial=np.inf)
    tmin = np.max(np.where(AD < -RAY_PARALLEL_TOL, T, -np.inf), axis=1, initial=-np.inf)
    return tmin, tmax
