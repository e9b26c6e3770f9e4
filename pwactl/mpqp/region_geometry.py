"""Compiled (numba) per-region work of the mp-QP solver that needs no LP.

* :func:`polygon_facets` — the half-plane intersection sweep giving the minimal
  rows of a bounded polygon (two parameters), the scalar loop of
  :func:`pwactl.mpqp.regions.reduce_rows` for ``n = 2``;
* :func:`first_containing` — the first region (of a stacked, growing list)
  whose closure contains a point, the look-up the explorer does before every QP.

Both do, in the same floating-point operations, what the former numpy/Python
code did; they only remove the interpreter's cost per operation.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["polygon_facets", "first_containing", "assemble_region", "coincidence", "ray_facets",
           "violates", "gap_along", "has_opposite", "chebyshev_lp", "ray_hit", "farkas_boundary",
           "active_set_law_kernel", "facets_to_skip", "qp_point_feasible", "law_matches",
           "region_rows", "licq_bracket", "probe_step", "touch"]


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
    the caller decides by LPs.  See :func:`pwactl.mpqp.regions.reduce_rows`.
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
    :func:`pwactl.mpqp.regions.build_region`): ``λ = Lθ + l >= 0``, the inactive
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
def coincidence(rows, rhs, order, lo, hi, rel_tol, red_tol):
    """Coincident-row counts and the parallel-row filter of
    :func:`pwactl.mpqp.regions._coincidence` (``order``: ``argsort(rhs)``, stable).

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


@njit(cache=True, nogil=True)
def farkas_boundary(A_unit, act, idx, tol):
    """For each constraint ``idx[q]`` (inactive), whether its unit row is a combination
    ``Σ_j c_j A_j`` of the active unit rows ``act`` (residual norm ``<= tol``) with every
    ``c_j <= tol`` — the certificate of :meth:`pwactl.mpqp.explore.Explorer._skipped_facets`.
    The active rows must be linearly independent (LICQ); they are orthonormalised by modified
    Gram-Schmidt (``A_act = T Q``) and ``c`` solves ``T' c = Q a``."""
    s = act.shape[0]
    nz = A_unit.shape[1]
    Q = np.empty((s, nz))
    T = np.zeros((s, s))
    out = np.zeros(idx.shape[0], np.bool_)
    for i in range(s):
        for t in range(nz):
            Q[i, t] = A_unit[act[i], t]
        for j in range(i):
            v = 0.0
            for t in range(nz):
                v += Q[j, t] * Q[i, t]
            T[i, j] = v
            for t in range(nz):
                Q[i, t] -= v * Q[j, t]
        nrm = 0.0
        for t in range(nz):
            nrm += Q[i, t] * Q[i, t]
        nrm = np.sqrt(nrm)
        if not nrm > 0.0:
            return out                       # dependent active rows: certify nothing
        T[i, i] = nrm
        for t in range(nz):
            Q[i, t] /= nrm
    g = np.empty(s)
    c = np.empty(s)
    r = np.empty(nz)
    for q in range(idx.shape[0]):
        for t in range(nz):
            r[t] = A_unit[idx[q], t]
        for k in range(s):
            v = 0.0
            for t in range(nz):
                v += Q[k, t] * A_unit[idx[q], t]
            g[k] = v
            for t in range(nz):
                r[t] -= v * Q[k, t]
        res = 0.0
        for t in range(nz):
            res += r[t] * r[t]
        if not np.sqrt(res) <= tol:
            continue
        ok = True
        for k in range(s - 1, -1, -1):
            v = g[k]
            for j in range(k + 1, s):
                v -= T[j, k] * c[j]
            c[k] = v / T[k, k]
            if not c[k] <= tol:
                ok = False
                break
        out[q] = ok
    return out


@njit(cache=True, nogil=True)
def active_set_law_kernel(G, B, AHF, b, AHf, AHinv, z0K, z0k, act):
    """The KKT solution of the (LICQ) active set ``act`` of
    :func:`pwactl.mpqp.regions.active_set_law`: ``S = G[act, act]`` (positive definite) is
    factored by Cholesky and ``S X = [B_act + AHF_act, b_act + AHf_act]`` solved, then
    ``L = -X[:, :-1]``, ``l = -X[:, -1]``, ``K = z0K - H⁻¹A_act' L``, ``k = z0k - H⁻¹A_act' l``,
    ``P = -AHF - G[:, act] L - B``, ``p = b + AHf + G[:, act] l``.

    Returns ``(ok, K, k, L, l, P, p)``; ``ok`` is False when the Cholesky factorisation
    breaks down (a pivot not positive), and then the caller uses numpy's solver.
    """
    s = act.shape[0]
    m, nth = B.shape
    nz = z0K.shape[0]
    C = np.zeros((s, s))
    for i in range(s):
        for j in range(i + 1):
            v = G[act[i], act[j]]
            for t in range(j):
                v -= C[i, t] * C[j, t]
            if i == j:
                if not v > 0.0:
                    return (False, z0K, z0k, np.zeros((s, nth)), np.zeros(s), B, b)
                C[i, i] = np.sqrt(v)
            else:
                C[i, j] = v / C[j, j]
    X = np.empty((s, nth + 1))
    for i in range(s):
        for t in range(nth):
            X[i, t] = B[act[i], t] + AHF[act[i], t]
        X[i, nth] = b[act[i]] + AHf[act[i]]
    for col in range(nth + 1):              # C C' x = rhs
        for i in range(s):
            v = X[i, col]
            for t in range(i):
                v -= C[i, t] * X[t, col]
            X[i, col] = v / C[i, i]
        for i in range(s - 1, -1, -1):
            v = X[i, col]
            for t in range(i + 1, s):
                v -= C[t, i] * X[t, col]
            X[i, col] = v / C[i, i]
    L = np.empty((s, nth))
    l = np.empty(s)
    for i in range(s):
        for t in range(nth):
            L[i, t] = -X[i, t]
        l[i] = -X[i, nth]
    K = np.empty((nz, nth))
    k = np.empty(nz)
    for r in range(nz):
        for t in range(nth):
            v = 0.0
            for i in range(s):
                v += AHinv[act[i], r] * L[i, t]
            K[r, t] = z0K[r, t] - v
        v = 0.0
        for i in range(s):
            v += AHinv[act[i], r] * l[i]
        k[r] = z0k[r] - v
    P = np.empty((m, nth))
    p = np.empty(m)
    for r in range(m):
        for t in range(nth):
            v = 0.0
            for i in range(s):
                v += G[r, act[i]] * L[i, t]
            P[r, t] = -AHF[r, t] - v - B[r, t]
        v = 0.0
        for i in range(s):
            v += G[r, act[i]] * l[i]
        p[r] = b[r] + AHf[r] + v
    return True, K, k, L, l, P, p


@njit(cache=True, nogil=True)
def facets_to_skip(rows, rhs, kind, index, done, theta_A, theta_b, A_unit, act, rel_tol, bnd_tol,
                   kind_primal):
    """Facets of a region with nothing to explore beyond: rows on a facet hyperplane of Θ
    (normal within ``rel_tol``, offset within ``rel_tol (1 + |rhs|)``), and rows of inactive
    constraints (``kind == kind_primal``, not ``done``) certified on the boundary of the feasible
    parameter set by :func:`farkas_boundary`.  Returns ``(skip, n_feasible_boundary)``."""
    m, n = rows.shape
    nT = theta_b.shape[0]
    skip = np.zeros(m, np.bool_)
    for r in range(m):
        for i in range(nT):
            v = 0.0
            for t in range(n):
                v += theta_A[i, t] * rows[r, t]
            if v >= 1.0 - rel_tol and abs(theta_b[i] - rhs[r]) <= rel_tol * (1.0 + abs(rhs[r])):
                skip[r] = True
                break
    cnt = 0
    for r in range(m):
        if kind[r] == kind_primal and not skip[r] and not done[r]:
            cnt += 1
    if cnt == 0:
        return skip, 0
    prim = np.empty(cnt, np.int64)
    idx = np.empty(cnt, np.int64)
    q = 0
    for r in range(m):
        if kind[r] == kind_primal and not skip[r] and not done[r]:
            prim[q] = r
            idx[q] = index[r]
            q += 1
    ok = farkas_boundary(A_unit, act, idx, bnd_tol)
    nb = 0
    for q in range(cnt):
        if ok[q]:
            skip[prim[q]] = True
            nb += 1
    return skip, nb


@njit(cache=True, nogil=True)
def qp_point_feasible(A, x, bu, tol):
    """Whether ``A x - bu <= tol (1 + |bu|)(1 + max|x|)`` in every row (the acceptance test of a
    QP solution in :meth:`pwactl.mpqp.explore.Explorer.qp_at`)."""
    m, n = A.shape
    xm = 0.0
    for t in range(n):
        if abs(x[t]) > xm:
            xm = abs(x[t])
    for i in range(m):                       # a NaN makes the comparison False
        v = 0.0
        for t in range(n):
            v += A[i, t] * x[t]
        if not v - bu[i] <= tol * (1.0 + abs(bu[i])) * (1.0 + xm):
            return False
    return True


@njit(cache=True, nogil=True)
def law_matches(K, k, L, l, theta, z, zscale):
    """Whether the law of an active set reproduces the QP solution at θ: ``L θ + l >= -zscale``
    in every multiplier and ``|K θ + k - z| <= zscale`` in every variable (the cheap KKT filter of
    :meth:`pwactl.mpqp.explore.Explorer._candidates`)."""
    s, n = L.shape
    for i in range(s):
        v = l[i]
        for t in range(n):
            v += L[i, t] * theta[t]
        if v < -zscale:
            return False
    for i in range(K.shape[0]):
        v = k[i]
        for t in range(n):
            v += K[i, t] * theta[t]
        if not abs(v - z[i]) <= zscale:
            return False
    return True


@njit(cache=True, nogil=True)
def region_rows(act, L, l, P, p, theta_A, theta_b, scale_row, rscale_row, absG, rel_tol, lo, hi,
                drop_far, red_tol):
    """The first part of :func:`pwactl.mpqp.regions.build_region` in one call: the rows of
    :func:`assemble_region` scaled to unit norm; when ``drop_far``, rows (not of Θ) that no point
    of the box ``[lo, hi]`` reaches (``max_box row θ < rhs - red_tol``) dropped; the parallel-row
    filter and coincidence counts of :func:`coincidence` (rows sorted by ``rhs``, stable).
    (The Chebyshev ball stays a separate call: a cached kernel of another module called from
    here breaks numba's cache when the callee is also called directly.)

    Returns ``(empty, degenerate, rows, rhs, kind, index, coinc)`` (``empty``: a violated
    constant row, nothing else meaningful).
    """
    empty, degenerate, rows, rhs, kind, index = assemble_region(
        act, L, l, P, p, theta_A, theta_b, scale_row, rscale_row, absG, rel_tol)
    m, n = rows.shape
    coinc = np.zeros(0, np.int64)
    if empty:
        return True, False, rows, rhs, kind, index, coinc
    keep = np.ones(m, np.bool_)
    for i in range(m):
        s = 0.0
        for t in range(n):
            s += rows[i, t] * rows[i, t]
        nrm = np.sqrt(s)
        for t in range(n):
            rows[i, t] /= nrm
        rhs[i] /= nrm
        if drop_far and kind[i] != 2:
            top = 0.0
            for t in range(n):
                top += max(rows[i, t] * hi[t], rows[i, t] * lo[t])
            if top < rhs[i] - red_tol:
                keep[i] = False
    sel = np.flatnonzero(keep)
    rows, rhs, kind, index = rows[sel], rhs[sel], kind[sel], index[sel]
    order = np.argsort(rhs, kind="mergesort")
    coinc, keep = coincidence(rows, rhs, order, lo, hi, rel_tol, red_tol)
    sel = np.flatnonzero(keep)
    rows, rhs, kind, index, coinc = rows[sel], rhs[sel], kind[sel], index[sel], coinc[sel]
    return False, degenerate, rows, rhs, kind, index, coinc


@njit(cache=True, nogil=True)
def _shifted_cholesky_ok(M, shift):
    """Whether the Cholesky factorisation of ``M - shift I`` (symmetric) has only positive pivots."""
    s = M.shape[0]
    C = np.zeros((s, s))
    for i in range(s):
        for j in range(i + 1):
            v = M[i, j] - (shift if i == j else 0.0)
            for t in range(j):
                v -= C[i, t] * C[j, t]
            if i == j:
                if not v > 0.0:
                    return False
                C[i, i] = np.sqrt(v)
            else:
                C[i, j] = v / C[j, j]
    return True


@njit(cache=True, nogil=True)
def licq_bracket(A_unit, act, tol):
    """The LICQ test of :func:`pwactl.mpqp.regions.licq_holds` (smallest eigenvalue of the
    Gram matrix ``U U'`` of the unit rows ``U = A_unit[act]`` above ``tol``) where it is clear:
    1 when ``U U' - 2 tol I`` has a Cholesky factor (smallest eigenvalue > 2 tol), 0 when
    ``U U' - tol/2 I`` has none (< tol/2), -1 in between (the caller asks ``eigvalsh``).  The
    round-off of both factorisations (~1e-15 for unit rows) is far below ``tol/2``."""
    s = act.shape[0]
    nz = A_unit.shape[1]
    M = np.empty((s, s))
    for i in range(s):
        for j in range(i + 1):
            v = 0.0
            for t in range(nz):
                v += A_unit[act[i], t] * A_unit[act[j], t]
            M[i, j] = v
            M[j, i] = v
    if _shifted_cholesky_ok(M, 2.0 * tol):
        return 1
    if not _shifted_cholesky_ok(M, 0.5 * tol):
        return 0
    return -1


@njit(cache=True, nogil=True)
def probe_step(p, a, eps, theta_A, theta_b, rows, rhs, start, nreg, tol):
    """A facet step of the explorer's ``_neighbour``: ``θ = p + eps a``; returns ``(hit, θ)`` with
    ``hit = -3`` when θ violates Θ (``theta_A θ <= theta_b + tol``), else the first of the ``nreg``
    stacked regions containing it (:func:`first_containing`), or -1 (none: a QP decides)."""
    n = p.shape[0]
    th = np.empty(n)
    for t in range(n):
        th[t] = p[t] + eps * a[t]
    if violates(theta_A, theta_b, th, tol):
        return -3, th
    if nreg == 0:
        return -1, th
    return first_containing(rows, rhs, start, nreg, th, tol), th


@njit(cache=True, nogil=True)
def touch(rows, rhs, p, a, beta, tol, rel_tol):
    """How a region ``rows θ <= rhs`` found across the facet ``a θ = beta`` at ``p`` meets it:
    ``(gap, opposite, opposite_at_gap)`` -- :func:`gap_along` from ``p`` along ``a``, and
    :func:`has_opposite` for the hyperplane ``beta`` and for ``beta + gap``."""
    g = gap_along(rows, rhs, p, a, tol)
    opp = has_opposite(rows, rhs, a, beta, tol, rel_tol)
    opp_g = has_opposite(rows, rhs, a, beta + g, tol, rel_tol) if np.isfinite(g) else False
    return g, opp, opp_g
