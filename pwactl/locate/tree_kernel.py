"""Compiled (numba) point location through a :class:`~pwactl.locate.search_tree.SearchTree`.

The kernel does, state by state, exactly what the exported C function does
(:mod:`pwactl.export.c_code`): the root-box test, the group-tree descent
(``a x - b > 0`` goes right), then for each group of the group leaf in order
its box test, its region-tree descent and the leaf's region checks; a state
that passes within a node's band of its hyperplane is located by the
sequential first-hit search over all regions instead.  Row values are summed in the same
order as in C.  A batch is spread over the cores (``prange``; numba's
``NUMBA_NUM_THREADS`` caps them).  numba is used because a batch of 10^6 states must be located
in well under a second, which a per-level vectorised numpy descent does not
reach (every level gathers and reduces the whole batch).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["locate_tree"]


@njit(cache=True, nogil=True)
def _plane(a, b, h, x):
    v = 0.0
    for j in range(x.shape[0]):
        v += a[h, j] * x[j]
    return v - b[h]


@njit(cache=True, nogil=True)
def _holds(first, last, x, pa, pb, refs, tol):
    """Whether the rows ``refs[first:last]`` hold at ``x``: a region's rows, or the rows an
    entry tests (its mask's selection, listed)."""
    for k in range(first, last):
        ref = refs[k]
        v = _plane(pa, pb, ref >> 1, x)
        if ref & 1:
            v = -v
        if not (v <= tol):
            return False
    return True


@njit(cache=True, nogil=True)
def _holds_dense(first, last, x, ea, eb, tol):
    """:func:`_holds` on rows stored oriented and in order (``ea[k] x - eb[k] <= tol``)."""
    n = x.shape[0]
    for k in range(first, last):
        v = 0.0
        for j in range(n):
            v += ea[k, j] * x[j]
        v -= eb[k]
        if not (v <= tol):
            return False
    return True


@njit(cache=True, nogil=True)
def _descend(x, c, na, nb, nband, child):
    """Leaf code reached from ``c`` (``-leaf - 1``), or 1 when ``x`` is in a band."""
    n = x.shape[0]
    while c >= 0:
        v = 0.0
        for j in range(n):
            v += na[c, j] * x[j]
        v -= nb[c]
        if v <= nband[c] and v >= -nband[c]:
            return 1
        c = child[c, 1] if v > 0.0 else child[c, 0]
    return c


@njit(cache=True, nogil=True)
def _in_box(x, lo, hi):
    for j in range(x.shape[0]):
        if not (x[j] >= lo[j] and x[j] <= hi[j]):
            return False
    return True


@njit(cache=True, nogil=True)
def _sequential(x, pa, pb, refs, roff, tol):
    for r in range(roff.shape[0] - 1):
        if _holds(roff[r], roff[r + 1], x, pa, pb, refs, tol):
            return r
    return -1


@njit(cache=True, nogil=True)
def _outside_hull(x, g, ghoff, ghref, ghext, pa, pb):
    for q in range(ghoff[g], ghoff[g + 1]):
        ref = ghref[q]
        v = _plane(pa, pb, ref >> 1, x)
        if ref & 1:
            v = -v
        if v > ghext[q]:
            return True
    return False


@njit(cache=True, nogil=True)
def _locate_one(x, lo, hi, na, nb, nband, child, root, gloff, gent, groot, glo, ghi, ghoff,
                ghref, ghext, loff, ereg, eoff, ea, eb, pa, pb, refs, roff, tol):
    """(region or -1, 1 if the band fallback answered)."""
    if not _in_box(x, lo, hi):
        return -1, 0
    c = _descend(x, root, na, nb, nband, child)
    if c > 0:
        return _sequential(x, pa, pb, refs, roff, tol), 1
    gl = -c - 1
    for k in range(gloff[gl], gloff[gl + 1]):
        g = gent[k]
        if not _in_box(x, glo[g], ghi[g]) or _outside_hull(x, g, ghoff, ghref, ghext, pa, pb):
            continue
        c = _descend(x, groot[g], na, nb, nband, child)
        if c > 0:
            return _sequential(x, pa, pb, refs, roff, tol), 1
        leaf = -c - 1
        for e in range(loff[leaf], loff[leaf + 1]):
            if _holds_dense(eoff[e], eoff[e + 1], x, ea, eb, tol):
                return ereg[e], 0
    return -1, 0


@njit(cache=True, nogil=True, parallel=True)
def _locate(X, lo, hi, na, nb, nband, child, root, gloff, gent, groot, glo, ghi, ghoff, ghref,
            ghext, loff, ereg, eoff, ea, eb, pa, pb, refs, roff, tol, out, near_out):
    for i in prange(X.shape[0]):
        r, near = _locate_one(X[i], lo, hi, na, nb, nband, child, root, gloff, gent, groot, glo,
                              ghi, ghoff, ghref, ghext, loff, ereg, eoff, ea, eb, pa, pb, refs,
                              roff, tol)
        out[i] = r
        near_out[i] = near == 1


def locate_tree(tree, X):
    """Region per state (``-1`` outside) and whether the state took the band fallback.

    Parameters
    ----------
    tree : SearchTree
    X : array_like, shape (N, n)
        States in the tree's coordinates (:meth:`SearchTree.to_z`).

    Returns
    -------
    region : numpy.ndarray of int64, shape (N,)
    near : numpy.ndarray of bool, shape (N,)
        True where the sequential search answered (a state in a hyperplane's band).
    """
    X = np.ascontiguousarray(np.atleast_2d(np.asarray(X, dtype=np.float64)))
    out = np.empty(X.shape[0], dtype=np.int64)
    near = np.empty(X.shape[0], dtype=np.bool_)
    k = tree.kernel_arrays()
    _locate(X, k["lo"], k["hi"], k["na"], k["nb"], k["nband"], k["child"], np.int64(tree.root),
            k["gloff"], k["gent"], k["groot"], k["glo"], k["ghi"], k["ghoff"], k["ghref"],
            k["ghext"], k["loff"], k["ereg"],
            k["erows_off"], k["ea"], k["eb"], k["pa"], k["pb"], k["refs"], k["roff"],
            np.float64(tree.tol), out, near)
    return out, near


@njit(cache=True, nogil=True, parallel=True)
def _rows_hold(Z, A, b, tol, out):
    for i in prange(Z.shape[0]):
        ok = A.shape[0] > 0
        for k in range(A.shape[0]):
            v = 0.0
            for j in range(Z.shape[1]):
                v += A[k, j] * Z[i, j]
            if not (v <= b[k] + tol):
                ok = False
                break
        out[i] = ok


def rows_hold(Z, A, b, tol):
    """True for the states (rows of ``Z``) where every row ``A z <= b + tol`` holds, summed in
    the exported C's order (``pwactl_in_target``); False everywhere when ``A`` has no rows.
    (N,) bool."""
    Z = np.ascontiguousarray(np.atleast_2d(np.asarray(Z, dtype=np.float64)))
    out = np.empty(Z.shape[0], dtype=np.bool_)
    _rows_hold(Z, np.ascontiguousarray(A, dtype=np.float64),
               np.ascontiguousarray(b, dtype=np.float64), np.float64(tol), out)
    return out
