"""Compiled (numba) per-region work of the mp-QP solver that needs no LP.

* :func:`polygon_facets` — the half-plane intersection sweep giving the minimal
  rows of a bounded polygon (two parameters), the scalar loop of
  :func:`pwactl.law.mpqp_regions.reduce_rows` for ``n = 2``;
* :func:`first_containing` — the first region (of a stacked, growing list)
  whose closure contains a point, the look-up the explorer does before every QP.

Both do, in the same floating-point operations, what the former numpy/Python
code did; they only remove the interpreter's cost per operation.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["polygon_facets", "first_containing"]


@njit(cache=True, nogil=True)
def _vertex(ax, ay, bb, i, j):
    det = ax[i] * ay[j] - ay[i] * ax[j]
    if det == 0.0:
        return False, 0.0, 0.0
    return True, (bb[i] * ay[j] - ay[i] * bb[j]) / det, (ax[i] * bb[j] - bb[i] * ax[j]) / det


@njit(cache=True, nogil=True)
def _inside(ax, ay, bb, i, j, k, red_tol):
    """The vertex of rows ``i, j`` lies strictly inside row ``k`` (parallel rows count as inside)."""
    ok, vx, vy = _vertex(ax, ay, bb, i, j)
    return (not ok) or ax[k] * vx + ay[k] * vy < bb[k] - red_tol


@njit(cache=True, nogil=True)
def polygon_facets(rows, rhs, order, rel_tol, red_tol, min_radius):
    """Minimal rows of the bounded polygon ``rows θ <= rhs`` (unit rows, 2-D).

    ``order`` sorts the rows by the angle of their normals (stable).  Returns
    ``(ok, keep)``; ``ok`` is False when the sweep's result cannot be trusted
    (fewer than three edges, a parallel vertex pair, a row violated at a vertex
    by more than ``red_tol``, an edge not longer than ``min_radius``), and then
    the caller decides by LPs.  See :func:`pwactl.law.mpqp_regions.reduce_rows`.
    """
    m = rows.shape[0]
    keep = np.zeros(m, np.bool_)
    if m < 3:
        return False, keep
    ax = rows[:, 0].copy()
    ay = rows[:, 1].copy()
    bb = rhs.copy()
    dq = np.empty(m, np.int64)
    h, t = 0, 0                       # deque dq[h:t]
    for kk in range(m):
        k = order[kk]
        if t > h and ax[dq[t - 1]] * ax[k] + ay[dq[t - 1]] * ay[k] >= 1.0 - rel_tol:   # same direction
            if bb[k] >= bb[dq[t - 1]]:
                continue
            t -= 1
        while t - h >= 2 and not _inside(ax, ay, bb, dq[t - 2], dq[t - 1], k, red_tol):
            t -= 1
        while t - h >= 2 and not _inside(ax, ay, bb, dq[h], dq[h + 1], k, red_tol):
            h += 1
        dq[t] = k
        t += 1
    while t - h >= 3 and not _inside(ax, ay, bb, dq[t - 2], dq[t - 1], dq[h], red_tol):
        t -= 1
    while t - h >= 3 and not _inside(ax, ay, bb, dq[h], dq[h + 1], dq[t - 1], red_tol):
        h += 1
    nv = t - h
    if nv < 3:
        return False, keep
    V = np.empty((nv, 2))
    for s in range(nv):
        ok, vx, vy = _vertex(ax, ay, bb, dq[h + s], dq[h + (s + 1) % nv])
        if not ok:
            return False, keep
        V[s, 0] = vx
        V[s, 1] = vy
    if not np.all(np.isfinite(V)):
        return False, keep
    for s in range(nv):             # every input row holds at every vertex
        for j in range(m):
            if V[s, 0] * ax[j] + V[s, 1] * ay[j] - bb[j] > red_tol:
                return False, keep
    for s in range(nv):             # edge dq[s] runs V[s-1] -> V[s]
        p = (s - 1) % nv
        ex = V[s, 0] - V[p, 0]
        ey = V[s, 1] - V[p, 1]
        if not np.sqrt(ex * ex + ey * ey) > min_radius:
            return False, keep
    for s in range(nv):
        keep[dq[h + s]] = True
    return True, keep


@njit(cache=True, nogil=True)
def first_containing(rows, rhs, start, nreg, theta, tol):
    """Index of the first of the ``nreg`` stacked regions (region ``r`` owns rows
    ``start[r]:start[r+1]``) with ``rows θ <= rhs + tol``, or -1."""
    n = theta.shape[0]
    for r in range(nreg):
        ok = True
        for i in range(start[r], start[r + 1]):
            v = 0.0
            for j in range(n):
                v += rows[i, j] * theta[j]
            if v > rhs[i] + tol:
                ok = False
                break
        if ok:
            return r
    return -1


@njit(cache=True, nogil=True)
def assemble_region(act, L, l, P, p, theta_A, theta_b, scale_row, rscale_row, absG, rel_tol):
    """The unreduced rows of the critical region of active set ``act`` (see
    :func:`pwactl.law.mpqp_regions.build_region`): ``λ = Lθ + l >= 0``, the inactive
    primal rows ``P θ <= p``, Θ's rows; numerically constant rows are dropped (a violated
    one makes the region empty, one at zero makes it degenerate).  The rows are not
    normalised here (the caller does, in numpy, so the rows are bit for bit those of
    the former numpy code).

    Returns ``(empty, degenerate, rows, rhs, kind, index)`` with ``kind`` 0 = multiplier,
    1 = primal row, 2 = row of Θ.
    """
    m = P.shape[0]
    nth = theta_A.shape[1]
    nT = theta_b.shape[0]
    ns = act.shape[0]
    inactive = np.ones(m, np.bool_)
    for i in range(ns):
        inactive[act[i]] = False
    tot = m + nT
    rows = np.empty((tot, nth))
    rhs = np.empty(tot)
    kind = np.empty(tot, np.int64)
    index = np.empty(tot, np.int64)
    scale = np.empty(tot)
    rscale = np.empty(tot)
    absL = np.zeros(ns)
    absl = np.empty(ns)
    for i in range(ns):
        for t in range(nth):
            rows[i, t] = -L[i, t]
            absL[i] += abs(L[i, t])
        rhs[i] = l[i]
        absl[i] = abs(l[i])
        kind[i] = 0
        index[i] = act[i]
        scale[i] = scale_row[act[i]] + absL[i]
        rscale[i] = rscale_row[act[i]] + absl[i]
    q = ns
    for i in range(m):
        if not inactive[i]:
            continue
        for t in range(nth):
            rows[q, t] = P[i, t]
        rhs[q] = p[i]
        kind[q] = 1
        index[q] = i
        s1 = 0.0
        s2 = 0.0
        for u in range(ns):
            g = absG[i, act[u]]
            s1 += g * absL[u]
            s2 += g * absl[u]
        scale[q] = scale_row[i] + s1
        rscale[q] = rscale_row[i] + s2
        q += 1
    for i in range(nT):
        for t in range(nth):
            rows[q, t] = theta_A[i, t]
        rhs[q] = theta_b[i]
        kind[q] = 2
        index[q] = i
        scale[q] = scale_row[m + i]
        rscale[q] = rscale_row[m + i]
        q += 1
    keep = np.ones(tot, np.bool_)
    degenerate = False
    for i in range(tot):
        s = 0.0
        for t in range(nth):
            s += rows[i, t] * rows[i, t]
        if np.sqrt(s) <= rel_tol * (1.0 + scale[i]):      # numerically constant row
            zs = rel_tol * (1.0 + rscale[i])
            if rhs[i] < -zs:
                return True, False, rows[:0], rhs[:0], kind[:0], index[:0]
            if rhs[i] <= zs:
                degenerate = True
            keep[i] = False
    sel = np.flatnonzero(keep)
    return False, degenerate, rows[sel], rhs[sel], kind[sel], index[sel]


@njit(cache=True, nogil=True)
def facet_frame(rows, rhs, a, beta, rel_tol):
    """Arrays of :class:`pwactl.law.mpqp_regions.FacetFrame`: the facet ``{rows θ <= rhs,
    a θ = beta}`` as ``θ = p0 + V y``, ``Ry y <= by`` (``V``: the Householder reflection taking
    e_0 to ±a without its first column).  Rows parallel to ``a`` (``|Ry| <= rel_tol``) are
    left out; ``empty`` tells whether one of them excludes the hyperplane.

    Returns ``(empty, p0, V, Ry, by, nrm)``.
    """
    m, n = rows.shape
    p0 = beta * a
    V = np.empty((n, n - 1))
    if n > 1:
        u = a.copy()
        u[0] += 1.0 if a[0] >= 0.0 else -1.0
        uu = 0.0
        for t in range(n):
            uu += u[t] * u[t]
        k = 2.0 / uu
        for i in range(n):
            for j in range(1, n):
                V[i, j - 1] = (1.0 if i == j else 0.0) - k * (u[i] * u[j])
    Ry = np.empty((m, n - 1))
    by = np.empty(m)
    nrm = np.empty(m)
    keep = np.ones(m, np.bool_)
    empty = False
    for i in range(m):
        s = 0.0
        for t in range(n):
            s += rows[i, t] * p0[t]
        by[i] = rhs[i] - s
        q = 0.0
        for j in range(n - 1):
            v = 0.0
            for t in range(n):
                v += rows[i, t] * V[t, j]
            Ry[i, j] = v
            q += v * v
        nrm[i] = np.sqrt(q)
        if nrm[i] <= rel_tol:
            keep[i] = False
            if by[i] < -rel_tol * (1.0 + abs(rhs[i])):
                empty = True
    sel = np.flatnonzero(keep)
    return empty, p0, V, Ry[sel], by[sel], nrm[sel]


@njit(cache=True, nogil=True)
def coincidence(rows, rhs, order, lo, hi, rel_tol, red_tol):
    """Coincident-row counts and the parallel-row filter of
    :func:`pwactl.law.mpqp_regions._coincidence` (``order``: ``argsort(rhs)``, stable).

    Returns ``(coinc, keep)``.
    """
    m, n = rows.shape
    par = np.zeros((m, m), np.bool_)
    coinc = np.zeros(m, np.int64)
    npar = np.zeros(m, np.int64)
    for i in range(m):
        for j in range(m):
            s = 0.0
            for t in range(n):
                s += rows[i, t] * rows[j, t]
            if s >= 1.0 - rel_tol:
                par[i, j] = True
                npar[i] += 1
                if abs(rhs[i] - rhs[j]) <= rel_tol * (1.0 + abs(rhs[i])):
                    coinc[i] += 1
    keep = np.ones(m, np.bool_)
    for q in range(m):
        j = order[q]
        if npar[j] <= 1:
            continue
        for g in range(m):
            if g == j or not par[j, g] or not keep[g] or rhs[g] > rhs[j]:
                continue
            worst = rhs[g]
            for t in range(n):
                d = rows[j, t] - rows[g, t]
                worst += max(d * hi[t], d * lo[t])
            if worst <= rhs[j] + red_tol:
                keep[j] = False
                break
    return coinc, keep


@njit(cache=True, nogil=True)
def ray_facets(rows, rhs, centre, min_radius):
    """Rows proved to be facets by the ray from ``centre`` along their normal: its hit
    point on row ``i``'s hyperplane satisfies every other row with slack > ``min_radius``."""
    m, n = rows.shape
    s = np.empty(m)
    for i in range(m):
        v = 0.0
        for t in range(n):
            v += rows[i, t] * centre[t]
        s[i] = rhs[i] - v
    facet = np.zeros(m, np.bool_)
    for i in range(m):
        ok = True
        for j in range(m):
            if j == i:
                continue
            dot = 0.0
            for t in range(n):
                dot += rows[i, t] * rows[j, t]
            if not s[j] - s[i] * dot > min_radius:
                ok = False
                break
        facet[i] = ok
    return facet


@njit(cache=True, nogil=True)
def violates(rows, rhs, x, tol):
    """Whether ``rows x > rhs + tol`` in some row."""
    m, n = rows.shape
    for i in range(m):
        v = 0.0
        for t in range(n):
            v += rows[i, t] * x[t]
        if v > rhs[i] + tol:
            return True
    return False


@njit(cache=True, nogil=True)
def gap_along(rows, rhs, p, a, tol):
    """How far beyond ``p`` along ``a`` the closure of ``rows θ <= rhs`` starts: 0 when
    ``p`` is in it (within ``tol``), ``inf`` when the ray never enters."""
    m, n = rows.shape
    g = 0.0
    hit = False
    for i in range(m):
        v = 0.0
        for t in range(n):
            v += rows[i, t] * p[t]
        v -= rhs[i]
        if v > tol:
            na = 0.0
            for t in range(n):
                na += rows[i, t] * a[t]
            if na >= 0:
                return np.inf
            q = v / -na
            if not hit or q > g:
                g = q
            hit = True
    return g


@njit(cache=True, nogil=True)
def has_opposite(rows, rhs, a, beta, tol, rel_tol):
    """Whether some row is ``-a θ <= -beta`` (normal within ``rel_tol``, offset within
    ``tol (1 + |beta|)``)."""
    m, n = rows.shape
    for i in range(m):
        v = 0.0
        for t in range(n):
            v += rows[i, t] * a[t]
        if v <= -1.0 + rel_tol and abs(rhs[i] + beta) <= tol * (1.0 + abs(beta)):
            return True
    return False


@njit(cache=True, nogil=True)
def chebyshev_lp(rows, rhs, big):
    """The Chebyshev-ball LP of ``rows θ <= rhs`` (unit rows) as ``min c'x, A x <= b`` in
    ``x = (θ, r)``: rows ``a θ + r <= b`` and ``r <= big``.  Returns ``(c, A, b)``."""
    m, n = rows.shape
    A = np.zeros((m + 1, n + 1))
    b = np.empty(m + 1)
    for i in range(m):
        for t in range(n):
            A[i, t] = rows[i, t]
        A[i, n] = 1.0
        b[i] = rhs[i]
    A[m, n] = 1.0
    b[m] = big
    c = np.zeros(n + 1)
    c[n] = -1.0
    return c, A, b


@njit(cache=True, nogil=True)
def ray_hit(rows, rhs, centre, r):
    """Where the ray from ``centre`` along row ``r``'s normal meets that row's hyperplane,
    and the smallest slack of the other rows there (``inf`` when there are none)."""
    m, n = rows.shape
    v = 0.0
    for t in range(n):
        v += rows[r, t] * centre[t]
    s = rhs[r] - v
    p = np.empty(n)
    for t in range(n):
        p[t] = centre[t] + s * rows[r, t]
    low = np.inf
    for i in range(m):
        if i == r:
            continue
        v = 0.0
        for t in range(n):
            v += rows[i, t] * p[t]
        if rhs[i] - v < low:
            low = rhs[i] - v
    return p, low
