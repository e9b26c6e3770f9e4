"""The law's input at many states, compiled (numba): the gain ``F x + G`` and, for a clipped
law, the clip to the region's bounds, in one pass over each state, parallel over the
states, with no temporary of one value per (state, bound) (the numpy version took 14 s and
about 1 GB for 10^6 states of the powertrain) nor the (N, m, n) gather of the gains."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["law_kernel"]


@njit(cache=True, nogil=True, parallel=True)
def _law(F, G, bF, bG, side, offsets, region, X, clipped):
    N, n, m = X.shape[0], X.shape[1], G.shape[1]
    out = np.empty((N, m))
    for i in prange(N):
        r = region[i]
        for q in range(m):
            v = G[r, q]  # the order of the exported C and of the numpy path: G, then F_j x_j
            for j in range(n):
                v += F[r, q, j] * X[i, j]
            out[i, q] = v
        if clipped:
            lo, hi = -np.inf, np.inf
            for k in range(offsets[r], offsets[r + 1]):
                v = bG[k]
                for j in range(n):
                    v += bF[k, j] * X[i, j]
                if side[k] < 0:
                    lo = max(lo, v)
                else:
                    hi = min(hi, v)
            out[i, 0] = min(max(out[i, 0], lo), hi)
    return out


def law_kernel(law, region, X):
    """:func:`pwactl.law.table.law_inputs` of ``law`` at the states ``X`` (N, n) in the
    regions ``region`` (N,): (N, m)."""
    f64 = np.float64
    b = law.bounds
    n = X.shape[1]
    return _law(np.ascontiguousarray(law.F, dtype=f64), np.ascontiguousarray(law.G, dtype=f64),
                np.ascontiguousarray(b.F if b is not None else np.zeros((0, n)), dtype=f64),
                np.ascontiguousarray(b.G if b is not None else np.zeros(0), dtype=f64),
                np.ascontiguousarray(b.side if b is not None else np.zeros(0), dtype=np.int8),
                np.ascontiguousarray(b.offsets if b is not None else np.zeros(1), dtype=np.int64),
                np.ascontiguousarray(region, dtype=np.int64), np.ascontiguousarray(X, dtype=f64),
                b is not None)
