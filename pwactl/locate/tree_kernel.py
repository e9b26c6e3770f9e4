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

__all__ = ["locate_tree", "locate_pool_sequential"]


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


#: Loops over the state's coordinates run to this constant (``j < n`` guarded), then on to
#: ``n``: LLVM unrolls a constant trip count (:mod:`pwactl.law.clip_kernel`).  The loop is
#: written here again, not imported: numba's cache (``cache=True``) checks only the cached
#: function's own file, so an edit of an imported kernel would leave this one stale.
UNROLL = 8


@njit(cache=True, nogil=True, inline="always")
def _dot(a, k, X, i):
    """``a[k] . X[i]``, summed in coordinate order from 0.0 (as the exported C)."""
    n = X.shape[1]
    v = 0.0
    for j in range(UNROLL):
        if j < n:
            v += a[k, j] * X[i, j]
    for j in range(UNROLL, n):
        v += a[k, j] * X[i, j]
    return v


@njit(cache=True, nogil=True, inline="always")
def _descend(X, i, c, na, nb, nband, child):
    """Leaf code reached from ``c`` (``-leaf - 1``) by state ``X[i]``, or 1 when it is in a
    band."""
    while c >= 0:
        v = _dot(na, c, X, i) - nb[c]
        if v <= nband[c] and v >= -nband[c]:
            return 1
        c = child[c, 1] if v > 0.0 else child[c, 0]
    return c


@njit(cache=True, nogil=True, inline="always")
def _in_box(X, i, lo, hi, g):
    """Whether state ``X[i]`` is in the box ``[lo[g], hi[g]]``."""
    for j in range(X.shape[1]):
        if not (X[i, j] >= lo[g, j] and X[i, j] <= hi[g, j]):
            return False
    return True


@njit(cache=True, nogil=True)
def _sequential(x, pa, pb, refs, roff, tol):
    for r in range(roff.shape[0] - 1):
        if _holds(roff[r], roff[r + 1], x, pa, pb, refs, tol):
            return r
    return -1


@njit(cache=True, nogil=True, inline="always")
def _outside_hull(X, i, g, ghoff, ghref, ghext, pa, pb):
    for q in range(ghoff[g], ghoff[g + 1]):
        ref = ghref[q]
        h = ref >> 1
        v = _dot(pa, h, X, i) - pb[h]
        if ref & 1:
            v = -v
        if v > ghext[q]:
            return True
    return False


@njit(cache=True, nogil=True, inline="always")
def _entry_holds(X, i, first, last, ea, eb, tol):
    """Whether the rows an entry tests, stored oriented and in order
    (``ea[k] x - eb[k] <= tol``), hold at state ``X[i]``."""
    for k in range(first, last):
        if not (_dot(ea, k, X, i) - eb[k] <= tol):
            return False
    return True


@njit(cache=True, nogil=True, inline="always")
def _locate_one(X, i, lo, hi, na, nb, nband, child, root, gloff, gent, groot, glo, ghi, ghoff,
                ghref, ghext, loff, ereg, eoff, ea, eb, pa, pb, refs, roff, tol):
    """(region or -1, 1 if the band fallback answered) of state ``X[i]``.  The helpers are
    inlined and read ``X[i, j]`` in place: a row view per call costs measurably
    (docs/online.md)."""
    if not _in_box(X, i, lo, hi, 0):  # the root box (lo, hi: one row)
        return -1, 0
    c = _descend(X, i, root, na, nb, nband, child)
    if c > 0:
        return _sequential(X[i], pa, pb, refs, roff, tol), 1
    gl = -c - 1
    for k in range(gloff[gl], gloff[gl + 1]):
        g = gent[k]
        if not _in_box(X, i, glo, ghi, g) or _outside_hull(X, i, g, ghoff, ghref, ghext, pa, pb):
            continue
        c = _descend(X, i, groot[g], na, nb, nband, child)
        if c > 0:
            return _sequential(X[i], pa, pb, refs, roff, tol), 1
        leaf = -c - 1
        for e in range(loff[leaf], loff[leaf + 1]):
            if _entry_holds(X, i, eoff[e], eoff[e + 1], ea, eb, tol):
                return ereg[e], 0
    return -1, 0


@njit(cache=True, nogil=True, parallel=True)
def _locate(X, lo, hi, na, nb, nband, child, root, gloff, gent, groot, glo, ghi, ghoff, ghref,
            ghext, loff, ereg, eoff, ea, eb, pa, pb, refs, roff, tol, out, near_out):
    for i in prange(X.shape[0]):
        r, near = _locate_one(X, i, lo, hi, na, nb, nband, child, root, gloff, gent, groot, glo,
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
    _locate(X, k["lo"].reshape(1, -1), k["hi"].reshape(1, -1), k["na"], k["nb"], k["nband"],
            k["child"], np.int64(tree.root), k["gloff"], k["gent"], k["groot"], k["glo"], k["ghi"], k["ghoff"], k["ghref"],
            k["ghext"], k["loff"], k["ereg"],
            k["erows_off"], k["ea"], k["eb"], k["pa"], k["pb"], k["refs"], k["roff"],
            np.float64(tree.tol), out, near)
    return out, near


@njit(cache=True, nogil=True)
def _locate_pool_sequential(X, pa, pb, refs, roff, tol, out):
    for i in range(X.shape[0]):
        out[i] = _sequential(X[i], pa, pb, refs, roff, tol)


def locate_pool_sequential(pool, Z, tol):
    """The first region of ``pool`` (a :class:`~pwactl.locate.hyperplanes.HyperplanePool` of
    the law's scaled rows) holding each state of ``Z`` within ``tol``, by the row test of
    the tree kernel and the exported C (``a z - b <= tol``, summed in coordinate order): the
    same answer as :func:`locate_tree` for every state, without building the tree.  For
    the few states of a simulation step, serially.  (N,) int64."""
    Z = np.ascontiguousarray(np.atleast_2d(np.asarray(Z, dtype=np.float64)))
    out = np.empty(Z.shape[0], dtype=np.int64)
    _locate_pool_sequential(Z, np.ascontiguousarray(pool.a), np.ascontiguousarray(pool.b),
                            np.ascontiguousarray(pool.refs, dtype=np.int64),
                            np.ascontiguousarray(pool.offsets, dtype=np.int64),
                            np.float64(tol), out)
    return out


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
