"""Projection of polytopes onto coordinate subspaces, and general affine images.

Method
------
Fourier–Motzkin (FM) elimination, one variable at a time, cheapest first
(smallest ``|pos| * |neg| - |pos| - |neg|``).  Every row carries the set of
original rows it was combined from; Chernikov's rule drops a combination that
depends on more than ``k + 1`` original rows after ``k`` eliminations (such a
row is always redundant), and exact/scaled duplicates are collapsed after
each step.  This is the usual winner for one or two eliminated variables.

When more variables are eliminated, FM's row count can explode even with
Chernikov pruning, so the block method is used instead: after each
elimination step whose output has more rows than ``max(2 m0, 4 n)``
(``m0`` = rows of the input), the intermediate polytope is reduced to its
minimal form by LPs (:func:`~pwactl.geometry.operations.minimal`) and the
histories restart from the reduced rows.  The final result is always passed
through :func:`minimal`.

Tolerance semantics: a combined row whose normal has norm below
``ZERO_ROW_TOL`` times the norms it was built from is the statement
``0 <= b``; it is dropped when ``b >= -EMPTY_TOL`` (scaled likewise) and
makes the result empty otherwise.  Redundancy removal follows
:func:`minimal` (``REDUNDANT_TOL``, ``DUPLICATE_TOL``).
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError
from .operations import chebyshev_ball, empty_polytope, minimal
from .polytope import Polytope
from .tolerances import DUPLICATE_TOL, EMPTY_TOL, ZERO_ROW_TOL

__all__ = ["project", "eliminate", "affine_image_general"]


class _Empty(Exception):
    """Raised inside elimination when a combination proves the set empty."""


def _dedupe(A, b, H):
    """Collapse rows with equal normals (``DUPLICATE_TOL`` grid, as
    :func:`remove_duplicate_rows`), keeping the smallest ``b``.

    The kept row gets the *intersection* of the group's histories: a subset
    of its true history, so Chernikov's rule can only prune less — this keeps
    the pruning sound when round-off makes nearly-equal rows collapse.
    """
    if A.shape[0] <= 1:
        return A, b, H
    key = np.round(A / DUPLICATE_TOL).astype(np.int64)
    order = np.lexsort(np.vstack([b, key.T[::-1]]))
    k = key[order]
    start = np.ones(len(order), dtype=bool)
    start[1:] = np.any(k[1:] != k[:-1], axis=1)
    if np.all(start):
        return A, b, H
    first = order[start]
    Hs = H[order]
    Hk = np.logical_and.reduceat(Hs, np.flatnonzero(start), axis=0)
    return A[first], b[first], Hk


def _fm_step(A, b, H, j, step):
    """Eliminate column ``j`` from ``A x <= b`` (rows unit-norm); return the reduced system.

    ``H`` is a boolean history matrix (rows x original rows); ``step`` is the
    number of eliminations done so far in this block, this one included
    (Chernikov bound: at most ``step + 1`` original rows per derived row).
    """
    col = A[:, j]
    pos = np.flatnonzero(col > ZERO_ROW_TOL)
    neg = np.flatnonzero(col < -ZERO_ROW_TOL)
    zer = np.flatnonzero(np.abs(col) <= ZERO_ROW_TOL)
    rest = np.delete(np.arange(A.shape[1]), j)
    A0 = A[np.ix_(zer, rest)]
    b0 = b[zer]
    H0 = H[zer]
    if pos.size == 0 or neg.size == 0:
        return _normalise(A0, b0, H0, np.ones(zer.size))
    sp = 1.0 / col[pos]
    sn = -1.0 / col[neg]
    Ap = A[np.ix_(pos, rest)] * sp[:, None]
    An = A[np.ix_(neg, rest)] * sn[:, None]
    Hc = H[pos][:, None, :] | H[neg][None, :, :]
    Hc = Hc.reshape(-1, H.shape[1])
    ok = Hc.sum(axis=1) <= step + 1  # Chernikov
    Ac = (Ap[:, None, :] + An[None, :, :]).reshape(-1, rest.size)[ok]
    bc = (b[pos][:, None] * sp[:, None] + b[neg][None, :] * sn[None, :]).reshape(-1)[ok]
    scale = (sp[:, None] + sn[None, :]).reshape(-1)[ok]  # norms of the two scaled parents
    return _normalise(np.vstack([A0, Ac]), np.concatenate([b0, bc]),
                      np.vstack([H0, Hc[ok]]), np.concatenate([np.ones(zer.size), scale]))


def _normalise(A, b, H, scale):
    norms = np.linalg.norm(A, axis=1) if A.shape[1] else np.zeros(A.shape[0])
    zero = norms <= ZERO_ROW_TOL * scale
    if np.any(b[zero] < -EMPTY_TOL * scale[zero]):
        raise _Empty
    keep = ~zero
    A = A[keep] / norms[keep, None]
    b = b[keep] / norms[keep]
    return _dedupe(A, b, H[keep])


def eliminate(P: Polytope, drop) -> Polytope:
    """Eliminate the coordinates ``drop`` of ``P`` (see :func:`project`); result in the kept ones.

    The result is **not** passed through :func:`minimal` (callers that want a
    minimal form call :func:`project`).
    """
    n = P.dim
    drop = sorted(set(int(j) for j in drop))
    if any(j < 0 or j >= n for j in drop):
        raise GeometryError(f"eliminate: coordinates {drop} out of range for dimension {n}")
    k = n - len(drop)
    A = np.array(P.A)
    b = np.array(P.b)
    live = list(range(n))  # original index of each current column
    m0 = max(A.shape[0], 1)
    H = np.eye(A.shape[0], dtype=bool)
    step = 0
    todo = list(drop)
    try:
        while todo:
            # cheapest variable first
            costs = []
            for v in todo:
                c = A[:, live.index(v)]
                p = int(np.count_nonzero(c > ZERO_ROW_TOL))
                q = int(np.count_nonzero(c < -ZERO_ROW_TOL))
                costs.append(p * q - p - q)
            v = todo.pop(int(np.argmin(costs)))
            j = live.index(v)
            step += 1
            A, b, H = _fm_step(A, b, H, j, step)
            live.pop(j)
            if todo and A.shape[0] > max(2 * m0, 4 * len(live)):
                Q = minimal(Polytope(A, b, normalise=False))
                if _is_canonical_empty(Q):
                    raise _Empty
                A, b = np.array(Q.A), np.array(Q.b)
                H = np.eye(A.shape[0], dtype=bool)
                step = 0
    except _Empty:
        return empty_polytope(k)
    return Polytope(A.reshape(-1, k), b, normalise=False)


def _is_canonical_empty(Q):
    return Q.n_rows >= 1 and bool(np.any((np.abs(Q.A).max(axis=1, initial=0.0) == 0.0) & (Q.b < 0)))


def project(P: Polytope, keep) -> Polytope:
    """Projection of ``P`` onto the coordinates ``keep``, in minimal form.

    Parameters
    ----------
    P : Polytope
        Any polytope in R^n: empty, lower-dimensional and unbounded inputs
        are fine (the projection of an unbounded set may be unbounded).
    keep : sequence of int
        Coordinates to keep (sorted, distinct, in ``range(n)``); the result
        lives in R^len(keep) with coordinates in that order.

    Returns
    -------
    Polytope
        ``{y : exists z, (y, z) in P}`` (with the right coordinate order),
        minimal.  Empty when ``P`` is empty (Chebyshev radius below
        ``-EMPTY_TOL``) — then the canonical empty polytope.

    Notes
    -----
    Fourier–Motzkin with Chernikov and duplicate pruning; intermediate LP
    redundancy removal when the system grows (block method, see the module
    docstring).  Tolerances as in the module docstring and :func:`minimal`.
    """
    n = P.dim
    keep = [int(j) for j in keep]
    if sorted(set(keep)) != keep or any(j < 0 or j >= n for j in keep):
        raise GeometryError(f"project: keep must be sorted distinct indices in range({n}), got {keep}")
    k = len(keep)
    if k == 0:
        raise GeometryError("project: keep at least one coordinate")
    if P.n_rows == 0:
        return Polytope.universe(k)
    P = minimal(P)  # fewer rows in, far fewer combinations out; also detects emptiness
    if _is_canonical_empty(P):
        return empty_polytope(k)
    drop = [j for j in range(n) if j not in keep]
    R = eliminate(P, drop) if drop else P
    return minimal(R)


def affine_image_general(P: Polytope, M, t=None) -> Polytope:
    """``{M x + t : x in P}`` for any ``M`` (k x n), in minimal form.

    Lift and project, done in the SVD coordinates of ``M = U S V'``: with
    ``r = rank M`` (singular values above ``1e-12 * max(S) `` — relative
    rank tolerance) write ``x = V1 z1 + V2 z2``; then ``y - t = U1 S1 z1`` and
    ``U2'(y - t) = 0``.  The ``n - r`` null-space coordinates ``z2`` are
    eliminated by :func:`project`; the range constraint becomes two-sided
    rows.  So an injective ``M`` needs no elimination at all.  Empty,
    lower-dimensional and unbounded ``P`` are handled; tolerances as in
    :func:`project`.
    """
    M = np.asarray(M, dtype=np.float64)
    n = P.dim
    if M.ndim != 2 or M.shape[1] != n:
        raise GeometryError(f"affine_image_general: M must have {n} columns, got {M.shape}")
    kdim = M.shape[0]
    t = np.zeros(kdim) if t is None else np.asarray(t, dtype=np.float64).reshape(-1)
    if t.size != kdim:
        raise GeometryError(f"affine_image_general: t must have length {kdim}, got {t.size}")
    if chebyshev_ball(P)[1] < -EMPTY_TOL:
        return empty_polytope(kdim)
    U, S, Vt = np.linalg.svd(M)
    smax = S.max(initial=0.0)
    r = int(np.count_nonzero(S > 1e-12 * smax)) if smax > 0 else 0
    V = Vt.T
    U1, U2 = U[:, :r], U[:, r:]
    if r == 0:  # constant map: the image is the point t
        Aeq = np.eye(kdim)
        return Polytope(np.vstack([Aeq, -Aeq]), np.concatenate([t, -t]))
    # P in z coordinates: A V z <= b
    Pz = Polytope(P.A @ V, P.b)
    Z1 = project(Pz, list(range(r))) if r < n else minimal(Pz)
    # y = t + U1 S1 z1  <=>  z1 = S1^-1 U1'(y - t)  and  U2'(y - t) = 0
    W = (U1 / S[:r]).T  # r x k: z1 = W (y - t)
    CA = Z1.A @ W
    Cb = Z1.b + CA @ t
    rows = [CA]
    rhs = [Cb]
    if U2.shape[1]:
        rows += [U2.T, -U2.T]
        rhs += [U2.T @ t, -(U2.T @ t)]
    return minimal(Polytope(np.vstack(rows), np.concatenate(rhs)))
