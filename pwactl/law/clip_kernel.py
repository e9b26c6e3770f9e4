"""The clipped law's bounds at many states, compiled (numba): one pass over each state's
rows, parallel over the states, with no temporary of one value per (state, bound), which
took the numpy version 14 s and about 1 GB for 10^6 states of the powertrain."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["clip_kernel"]


@njit(cache=True, nogil=True, parallel=True)
def _clip(bF, bG, side, offsets, region, X, U):
    out = U.copy()
    for i in prange(X.shape[0]):
        r = region[i]
        lo, hi = -np.inf, np.inf
        for k in range(offsets[r], offsets[r + 1]):
            v = bG[k]  # the order of the exported C and of the numpy path: G, then F_j x_j
            for j in range(X.shape[1]):
                v += bF[k, j] * X[i, j]
            if side[k] < 0:
                lo = max(lo, v)
            else:
                hi = min(hi, v)
        out[i, 0] = min(max(U[i, 0], lo), hi)
    return out


def clip_kernel(bounds, region, X, U):
    """``U`` (N, 1) clipped to the bounds of ``region`` (N,) at ``X`` (N, n)."""
    f64 = np.float64
    return _clip(np.ascontiguousarray(bounds.F, dtype=f64),
                 np.ascontiguousarray(bounds.G, dtype=f64),
                 np.ascontiguousarray(bounds.side, dtype=np.int8),
                 np.ascontiguousarray(bounds.offsets, dtype=np.int64),
                 np.ascontiguousarray(region, dtype=np.int64),
                 np.ascontiguousarray(X, dtype=f64), np.ascontiguousarray(U, dtype=f64))
