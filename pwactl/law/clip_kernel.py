"""The law's input at many states, compiled (numba): the gain ``F x + G`` and, for a clipped
law, the clip to the region's bounds, in one pass over each state, parallel over the
states, with no temporary of one value per (state, bound) (the numpy version took 14 s and
about 1 GB for 10^6 states of the powertrain) nor the (N, m, n) gather of the gains."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["law_kernel"]


#: Loops over the state's coordinates run to this constant (``j < n`` guarded), then on to
#: ``n``: LLVM unrolls a constant trip count, and the bounds' loop ran 3x faster than with
#: ``range(n)`` (docs/online.md).  The sums keep their order.
UNROLL = 8


@njit(cache=True, nogil=True, inline="always")
def _affine(F, G, k, X, i):
    """``G[k] + F[k, 0] X[i, 0] + ... + F[k, n-1] X[i, n-1]``, summed in that order."""
    n = X.shape[1]
    v = G[k]
    for j in range(UNROLL):
        if j < n:
            v += F[k, j] * X[i, j]
    for j in range(UNROLL, n):
        v += F[k, j] * X[i, j]
    return v


@njit(cache=True, nogil=True, parallel=True)
def _law(F, G, bF, bG, offsets, mid, region, X, clipped):
    """Bounds of region ``r``: lower rows ``offsets[r]:mid[r]``, upper ``mid[r]:offsets[r+1]``
    (sorted so, no branch on the side per row)."""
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
            for k in range(offsets[r], mid[r]):
                lo = max(lo, _affine(bF, bG, k, X, i))
            for k in range(mid[r], offsets[r + 1]):
                hi = min(hi, _affine(bF, bG, k, X, i))
            out[i, 0] = min(max(out[i, 0], lo), hi)
    return out


def law_kernel(law, region, X):
    """:func:`pwactl.law.table.law_inputs` of ``law`` at the states ``X`` (N, n) in the
    regions ``region`` (N,): (N, m)."""
    f64 = np.float64
    b = law.bounds
    n = X.shape[1]
    if b is not None:
        off = np.asarray(b.offsets, dtype=np.int64)
        owner = np.repeat(np.arange(off.size - 1), np.diff(off))
        side = np.asarray(b.side)
        order = np.lexsort((side > 0, owner))  # per region: lower bounds, then upper
        bF, bG = b.F[order], b.G[order]
        mid = off[:-1] + np.bincount(owner[side < 0], minlength=off.size - 1)
    else:
        bF, bG, off, mid = np.zeros((0, n)), np.zeros(0), np.zeros(1, np.int64), np.zeros(0, np.int64)
    return _law(np.ascontiguousarray(law.F, dtype=f64), np.ascontiguousarray(law.G, dtype=f64),
                np.ascontiguousarray(bF, dtype=f64), np.ascontiguousarray(bG, dtype=f64),
                np.ascontiguousarray(off, dtype=np.int64), np.ascontiguousarray(mid, dtype=np.int64),
                np.ascontiguousarray(region, dtype=np.int64), np.ascontiguousarray(X, dtype=f64),
                b is not None)
