"""Compiled (numba) small LPs of the mp-QP solver, each with a checked optimality certificate.

The mp-QP solver asks thousands of tiny LPs (a few parameters, tens of rows)
whose answer is only compared with a threshold: is row ``i`` of a region
redundant, does a row of the neighbour cut the facet just crossed.  Through
:func:`pwactl.geometry.lp.solve_lp_ineq` each costs ~15 µs of Python around a
~5 µs DAQP solve, plus the caller's glue; here one compiled call answers a
whole batch.

:func:`lp_max` is a primal active-set (gradient-projection) method started
from a feasible point: project ``c`` onto the null space of the working set,
step to the first blocking row, and at a stationary point drop the most
negative multiplier.  Its answer is accepted only with a certificate checked
at the end — the point satisfies every row within ``FEAS_TOL (1 + |b|)``, the
working-set multipliers are ``>= -MPQP_KERNEL_DUAL_TOL`` and reproduce ``c`` to
``MPQP_KERNEL_DUAL_TOL (1 + |c|)``, and the duality gap is within round-off — so
the status of every LP is checked; without a certificate (iteration limit,
dependent working set, no blocking row) the status is ``KERNEL_UNDECIDED`` and
the caller asks :func:`~pwactl.geometry.lp.solve_lp_ineq` instead.  Callers
also hand an answer within ``MPQP_KERNEL_MARGIN`` of its threshold back to the
status-checked DAQP path, so that a decision taken here is one the previous
(DAQP-only) solver took as well.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .compiled import KERNEL_OPTIMAL, KERNEL_UNDECIDED, TOLS

__all__ = ["KERNEL_OPTIMAL", "KERNEL_UNDECIDED", "TOLS", "lp_max", "redundancy_pass",
           "facet_cuts", "box_of", "box_sides", "point_accepted", "chebyshev_ball", "facet_frame",
           "facet_chebyshev_lp"]

_MAX_ITER_PER_ROW = 4  # iteration limit = 20 + this * rows (a pivot per row is typical)


@njit(cache=True, nogil=True)
def lp_max(c, A, b, skip, x0, eq, tols):
    """``max c'x  s.t.  A[j] x <= b[j]`` for ``j`` with ``skip[j] == False``, and
    ``A[eq] x = b[eq]`` when ``eq >= 0``, started from ``x0`` (feasible).

    ``tols`` is :data:`TOLS` (passed in: a cached compiled function would
    freeze module globals).  Returns ``(status, value, x)``; ``value`` is
    meaningful only when ``status`` is ``KERNEL_OPTIMAL``.
    """
    feas_tol, dual_tol, licq_tol, par_tol = tols[0], tols[1], tols[3], tols[4]
    m, n = A.shape
    x = x0.copy()
    W = np.empty(n + 1, np.int64)
    inW = np.zeros(m, np.bool_)
    k = 0
    if eq >= 0:
        W[0] = eq
        inW[eq] = True
        k = 1
    Q = np.empty((n + 1, n))
    T = np.zeros((n + 1, n + 1))
    g = np.empty(n + 1)
    lam = np.empty(n + 1)
    d = np.empty(n)
    cn = 0.0
    for t in range(n):
        cn += c[t] * c[t]
    cn = np.sqrt(cn)
    max_iter = 20 + _MAX_ITER_PER_ROW * m
    for _ in range(max_iter):
        # orthonormal basis Q of the working rows (modified Gram-Schmidt), A_W = T Q
        for i in range(k):
            row = W[i]
            for t in range(n):
                Q[i, t] = A[row, t]
            for j in range(i):
                s = 0.0
                for t in range(n):
                    s += Q[j, t] * Q[i, t]
                T[i, j] = s
                for t in range(n):
                    Q[i, t] -= s * Q[j, t]
            nrm = 0.0
            for t in range(n):
                nrm += Q[i, t] * Q[i, t]
            nrm = np.sqrt(nrm)
            if not nrm > np.sqrt(licq_tol):
                return KERNEL_UNDECIDED, 0.0, x      # working rows (nearly) dependent
            T[i, i] = nrm
            for t in range(n):
                Q[i, t] /= nrm
        for t in range(n):
            d[t] = c[t]
        for i in range(k):
            s = 0.0
            for t in range(n):
                s += Q[i, t] * c[t]
            g[i] = s
            for t in range(n):
                d[t] -= s * Q[i, t]
        dn = 0.0
        for t in range(n):
            dn += d[t] * d[t]
        dn = np.sqrt(dn)
        if k == n or dn <= dual_tol * (1.0 + cn):
            # stationary: multipliers from T' lam = g (upper triangular)
            for i in range(k - 1, -1, -1):
                s = g[i]
                for j in range(i + 1, k):
                    s -= T[j, i] * lam[j]
                lam[i] = s / T[i, i]
            q = -1
            worst = -dual_tol
            for i in range(k):
                if W[i] != eq and lam[i] < worst:
                    worst = lam[i]
                    q = i
            if q < 0:
                return _certify(c, A, b, skip, x, eq, W, k, lam, cn, feas_tol, dual_tol)
            inW[W[q]] = False
            for i in range(q, k - 1):
                W[i] = W[i + 1]
            k -= 1
            continue
        # ratio test along d
        step = np.inf
        jb = -1
        for j in range(m):
            if skip[j] or inW[j]:
                continue
            ad = 0.0
            ax = 0.0
            for t in range(n):
                ad += A[j, t] * d[t]
                ax += A[j, t] * x[t]
            if ad > par_tol * dn:
                s = b[j] - ax
                if s < 0.0:
                    s = 0.0
                tj = s / ad
                if tj < step:
                    step = tj
                    jb = j
        if jb < 0:
            return KERNEL_UNDECIDED, 0.0, x          # no blocking row: unbounded (or numerics)
        for t in range(n):
            x[t] += step * d[t]
        W[k] = jb
        inW[jb] = True
        k += 1
    return KERNEL_UNDECIDED, 0.0, x


@njit(cache=True, nogil=True)
def _certify(c, A, b, skip, x, eq, W, k, lam, cn, feas_tol, dual_tol):
    m, n = A.shape
    for j in range(m):
        if skip[j]:
            continue
        ax = 0.0
        for t in range(n):
            ax += A[j, t] * x[t]
        tol = feas_tol * (1.0 + abs(b[j]))
        if ax - b[j] > tol or (j == eq and b[j] - ax > tol):
            return KERNEL_UNDECIDED, 0.0, x
    # residual c - A_W' lam and duality gap lam'(b_W - A_W x)
    val = 0.0
    for t in range(n):
        val += c[t] * x[t]
    gap = 0.0
    lsum = 0.0
    for t in range(n):
        r = c[t]
        for i in range(k):
            r -= lam[i] * A[W[i], t]
        if abs(r) > dual_tol * (1.0 + cn):
            return KERNEL_UNDECIDED, 0.0, x
    for i in range(k):
        ax = 0.0
        for t in range(n):
            ax += A[W[i], t] * x[t]
        gap += lam[i] * (b[W[i]] - ax)
        lsum += abs(lam[i])
    if abs(gap) > feas_tol * (1.0 + lsum):
        return KERNEL_UNDECIDED, 0.0, x
    return KERNEL_OPTIMAL, val, x


@njit(cache=True, nogil=True)
def redundancy_pass(rows, rhs, keep, order, start, centre, relax, tol, tols):
    """Redundancy LPs of :func:`pwactl.mpqp.regions.reduce_rows` for the rows
    ``order[start:]`` in turn: row ``i`` goes (``keep[i] = False``) when
    ``max rows[i] θ`` over the kept rows, with row ``i`` relaxed by ``relax``,
    is ``<= rhs[i] + tol``.  ``keep`` is updated in place.

    Stops at the first row it cannot decide (no certificate, or the maximum
    within ``MPQP_KERNEL_REDUNDANT_MARGIN`` of the threshold) and returns ``(position, lps)``:
    ``position == len(order)`` when all are decided, else the index into
    ``order`` of the row the caller must decide by a status-checked LP.
    """
    m = rows.shape[0]
    b = rhs.copy()
    skip = np.empty(m, np.bool_)
    lps = 0
    for pos in range(start, order.shape[0]):
        i = order[pos]
        keep[i] = True
        for j in range(m):
            skip[j] = not keep[j]
        b[i] = rhs[i] + relax
        st, val, _ = lp_max(rows[i], rows, b, skip, centre, -1, tols)
        b[i] = rhs[i]
        lps += 1
        if st != KERNEL_OPTIMAL:
            return pos, lps
        thr = rhs[i] + tol
        if abs(val - thr) <= tols[5] * (1.0 + abs(thr)):
            return pos, lps
        if val <= thr:
            keep[i] = False
    return order.shape[0], lps


@njit(cache=True, nogil=True)
def box_of(rows, rhs, centre, tols):
    """Bounding box ``(ok, lo, hi)`` of ``rows θ <= rhs`` by 2n certified LPs from ``centre``
    (``ok`` False when one has no certificate)."""
    ok_lo, ok_hi, lo, hi = box_sides(rows, rhs, centre, tols)
    return bool(np.all(ok_lo) and np.all(ok_hi)), lo, hi


@njit(cache=True, nogil=True)
def box_sides(rows, rhs, centre, tols):
    """The 2n certified LPs of :func:`box_of`, each side on its own: ``(ok_lo, ok_hi, lo, hi)``
    with ``ok_lo[j]`` / ``ok_hi[j]`` telling whether ``lo[j]`` / ``hi[j]`` has a certificate (the
    caller solves only the others on the status-checked path)."""
    m, n = rows.shape
    skip = np.zeros(m, np.bool_)
    lo = np.empty(n)
    hi = np.empty(n)
    ok_lo = np.zeros(n, np.bool_)
    ok_hi = np.zeros(n, np.bool_)
    e = np.zeros(n)
    for j in range(n):
        e[j] = 1.0
        st, v, _ = lp_max(e, rows, rhs, skip, centre, -1, tols)
        hi[j] = v
        ok_hi[j] = st == KERNEL_OPTIMAL
        e[j] = -1.0
        st, v, _ = lp_max(e, rows, rhs, skip, centre, -1, tols)
        lo[j] = -v
        ok_lo[j] = st == KERNEL_OPTIMAL
        e[j] = 0.0
    return ok_lo, ok_hi, lo, hi


@njit(cache=True, nogil=True)
def facet_cuts(rows, rhs, r, mown, nrows, nrhs, gap, p, contain_tol, rel_tol, tols):
    """Which rows of a neighbour ``nrows θ <= nrhs`` cut the facet ``rows[r] θ = rhs[r]``
    of ``rows θ <= rhs`` (the explorer's ``_uncovered``): row ``j`` cuts when its maximum
    over the facet exceeds ``nrhs[j] + gap |n_j a| + contain_tol``.

    Rows opposite to the facet's normal and rows implied by one of the first ``mown``
    rows of ``rows`` (the region's own; same normal within ``rel_tol``, no looser within
    ``contain_tol``) are skipped.  Returns an int array over the neighbour's rows: 1 cuts,
    0 does not, 2 skipped (no LP), -1 undecided (the caller decides by a status-checked
    LP); ``p`` is a point of the facet.
    """
    m, n = rows.shape
    mn = nrows.shape[0]
    skip = np.zeros(m, np.bool_)
    out = np.full(mn, 2, np.int64)
    c = np.empty(n)
    for j in range(mn):
        na = 0.0
        for t in range(n):
            c[t] = nrows[j, t]
            na += nrows[j, t] * rows[r, t]
        if na <= -1.0 + rel_tol:
            continue
        implied = False
        for i in range(mown):
            dot = 0.0
            for t in range(n):
                dot += nrows[j, t] * rows[i, t]
            if dot >= 1.0 - rel_tol and rhs[i] <= nrhs[j] + contain_tol:
                implied = True
                break
        if implied:
            continue
        thr = nrhs[j] + gap * abs(na) + contain_tol
        st, val, _ = lp_max(c, rows, rhs, skip, p, r, tols)
        if st != KERNEL_OPTIMAL or abs(val - thr) <= tols[2] * (1.0 + abs(thr)):
            out[j] = -1
        elif val > thr:
            out[j] = 1
        else:
            out[j] = 0
    return out


@njit(cache=True, nogil=True)
def chebyshev_ball(rows, rhs, big, tols):
    """The Chebyshev ball of ``rows θ <= rhs`` (unit rows): ``max r  s.t.  rows θ + r <= rhs,
    r <= big`` by :func:`lp_max`, started from ``θ = 0`` with ``r = min(rhs)`` (feasible: ``r`` is
    free below, so the LP is always feasible; its optimum is negative for an empty set).

    Returns ``(status, centre, radius)``; without a certificate (``KERNEL_UNDECIDED``) the caller
    solves the LP on the status-checked path.
    """
    m, n = rows.shape
    A = np.zeros((m + 1, n + 1))
    b = np.empty(m + 1)
    r0 = big
    for i in range(m):
        for t in range(n):
            A[i, t] = rows[i, t]
        A[i, n] = 1.0
        b[i] = rhs[i]
        if rhs[i] < r0:
            r0 = rhs[i]
    A[m, n] = 1.0
    b[m] = big
    c = np.zeros(n + 1)
    c[n] = 1.0
    x0 = np.zeros(n + 1)
    x0[n] = r0
    skip = np.zeros(m + 1, np.bool_)
    st, val, x = lp_max(c, A, b, skip, x0, -1, tols)
    return st, x[:n].copy(), val


@njit(cache=True, nogil=True)
def facet_frame(rows, rhs, a, beta, rel_tol):
    """Arrays of :class:`pwactl.mpqp.regions.FacetFrame`: the facet ``{rows θ <= rhs,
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
def facet_chebyshev_lp(rows, rhs, r, rel_tol, big):
    """The Chebyshev-ball LP of facet ``r`` of ``rows θ <= rhs`` in its hyperplane, built in one
    call: the frame of :func:`facet_frame` (the other rows), its rows scaled to unit norm, and the
    LP of :func:`pwactl.mpqp.region_geometry.chebyshev_lp` — the same arrays, operation for
    operation, that :func:`pwactl.mpqp.regions.frame_chebyshev` hands to the status-checked
    solver.  ``ok`` is False for the cases that function decides without this LP (an empty
    frame, one or two parameters, no rows in the frame).

    Returns ``(ok, p0, V, c, A, b)``; the facet point is ``p0 + V y`` for the LP's ``x = (y, r)``.
    """
    m, n = rows.shape
    sub = np.empty((m - 1, n))
    subr = np.empty(m - 1)
    q = 0
    for i in range(m):
        if i == r:
            continue
        for t in range(n):
            sub[q, t] = rows[i, t]
        subr[q] = rhs[i]
        q += 1
    a = rows[r].copy()
    empty, p0, V, Ry, by, nrm = facet_frame(sub, subr, a, rhs[r], rel_tol)
    k = Ry.shape[0]
    A = np.zeros((k + 1, n))
    b = np.empty(k + 1)
    c = np.zeros(n)
    if empty or n < 3 or k == 0:
        return False, p0, V, c, A, b
    for i in range(k):
        for j in range(n - 1):
            A[i, j] = Ry[i, j] / nrm[i]
        A[i, n - 1] = 1.0
        b[i] = by[i] / nrm[i]
    A[k, n - 1] = 1.0
    b[k] = big
    c[n - 1] = -1.0
    return True, p0, V, c, A, b


@njit(cache=True, nogil=True)
def point_accepted(A, x, b, fast_tol, tol):
    """The acceptance test of an optimal DAQP point in :func:`pwactl.geometry.lp.solve_lp_ineq`,
    operation for operation on non-finite values too: ``max(A x - b) <= fast_tol`` (a NaN
    anywhere fails), or ``x`` finite and every ``A x - b <= tol (1 + |b|)(1 + max|x|)``."""
    m, n = A.shape
    finite = True
    xm = 0.0
    for t in range(n):
        if not np.isfinite(x[t]):
            finite = False
        elif abs(x[t]) > xm:
            xm = abs(x[t])
    d = np.empty(m)
    viol = -np.inf
    for i in range(m):
        v = 0.0
        for t in range(n):
            v += A[i, t] * x[t]
        d[i] = v - b[i]
        if np.isnan(d[i]):
            return False
        if d[i] > viol:
            viol = d[i]
    if viol <= fast_tol:
        return True
    if not finite:
        return False
    for i in range(m):
        if not d[i] <= tol * (1.0 + abs(b[i])) * (1.0 + xm):
            return False
    return True
