"""A shared pool of the hyperplanes that bound a law's regions.

In a polyhedral partition most facets are shared by two neighbouring regions
(with opposite orientations).  Storing each hyperplane once and letting a
region row refer to it by a signed index roughly halves the tables of the
exported controller, and gives the search tree its candidate splitting
hyperplanes.

A reference ``ref = 2 h + f`` means the row ``s * (a_h x - b_h) <= 0`` with
``s = +1`` for ``f = 0`` and ``s = -1`` for ``f = 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.polytope import PolytopeStack
from pwactl.geometry.tolerances import DUPLICATE_TOL

__all__ = ["HyperplanePool", "pool_hyperplanes"]


@dataclass(frozen=True, eq=False)
class HyperplanePool:
    """Unique oriented hyperplanes of a stack of polytopes.

    Attributes
    ----------
    a : numpy.ndarray, shape (H, n)
        Unit normals in canonical orientation (largest-magnitude component > 0).
    b : numpy.ndarray, shape (H,)
    refs : numpy.ndarray of int64, shape (Q,)
        For every row of the stack, ``2 h + f`` (see the module docstring).
    offsets : numpy.ndarray of int64, shape (R + 1,)
        The stack's offsets: region ``r`` owns ``refs[offsets[r]:offsets[r+1]]``.
    max_normal_change, max_offset_change : float
        Largest componentwise change of a row's normal / right-hand side caused
        by merging it into the pool (rows merge when both agree within
        ``DUPLICATE_TOL``).
    """

    a: np.ndarray
    b: np.ndarray
    refs: np.ndarray
    offsets: np.ndarray
    max_normal_change: float
    max_offset_change: float

    @property
    def count(self) -> int:
        return self.b.size

    def row(self, ref):
        """``(normal, rhs)`` of the row with reference ``ref``."""
        h, f = divmod(int(ref), 2)
        s = -1.0 if f else 1.0
        return s * self.a[h], s * self.b[h]

    def region_rows(self, r):
        """``(A, b)`` of region ``r`` as stored in the pool (oriented rows)."""
        refs = self.refs[self.offsets[r]:self.offsets[r + 1]]
        s = np.where(refs % 2 == 1, -1.0, 1.0)
        h = refs // 2
        return s[:, None] * self.a[h], s * self.b[h]

    def region_margins(self, X):
        """``max_k (A_r x - b_r)_k`` for every point (rows) and region (columns): (N, R).

        A point is in region ``r`` (tolerance ``tol``) when the margin is ``<= tol``.
        """
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        S = X @ self.a.T - self.b  # (N, H)
        h = self.refs // 2
        sgn = np.where(self.refs % 2 == 1, -1.0, 1.0)
        rows = S[:, h] * sgn  # (N, Q)
        R = self.offsets.size - 1
        out = np.full((X.shape[0], R), -np.inf)
        nonempty = np.flatnonzero(np.diff(self.offsets) > 0)
        if nonempty.size:
            out[:, nonempty] = np.maximum.reduceat(rows, self.offsets[nonempty], axis=1)
        return out


def pool_hyperplanes(stack: PolytopeStack) -> HyperplanePool:
    """Merge the rows of ``stack`` (unit-norm) into a pool of unique hyperplanes.

    Each row is oriented canonically (its largest-magnitude component made
    positive) and rows whose normal and right-hand side both agree within
    ``DUPLICATE_TOL`` per component are merged (keys on a ``DUPLICATE_TOL``
    grid, so nearly equal rows straddling a grid line stay separate, which is
    harmless).  The first row of a group represents it.
    """
    A = np.asarray(stack.rows, dtype=np.float64)
    b = np.asarray(stack.b, dtype=np.float64)
    Q, n = A.shape
    if Q == 0:
        return HyperplanePool(np.zeros((0, n)), np.zeros(0), np.zeros(0, np.int64),
                              np.array(stack.offsets), 0.0, 0.0)
    lead = np.argmax(np.abs(A), axis=1)
    flip = A[np.arange(Q), lead] < 0
    s = np.where(flip, -1.0, 1.0)
    Ac = A * s[:, None]
    bc = b * s
    key = np.round(np.hstack([Ac, bc[:, None]]) / DUPLICATE_TOL)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # number the hyperplanes in order of first appearance (stable, readable tables)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    h = rank[inverse]
    rep = first[order]
    pa, pb = Ac[rep], bc[rep]
    refs = 2 * h.astype(np.int64) + flip.astype(np.int64)
    dn = float(np.max(np.abs(Ac - pa[h]))) if Q else 0.0
    db = float(np.max(np.abs(bc - pb[h]))) if Q else 0.0
    return HyperplanePool(pa, pb, refs, np.array(stack.offsets, dtype=np.int64), dn, db)
