"""The immutable H-polytope type and its stacked (batch) form.

A :class:`Polytope` is ``{x : A x <= b}``.  On construction every non-zero
row is scaled to unit Euclidean norm, so that ``b - A x`` is the distance of
``x`` to the row's hyperplane and the tolerances of
:mod:`pwactl.geometry.tolerances` are distances.  Rows that are zero
(norm below ``ZERO_ROW_TOL``) and trivially true are dropped; a zero row that
is false (``0 <= b`` with ``b < 0``) is kept as ``0 x <= -1`` so the set stays
(recognisably) empty.

The arrays are C-contiguous float64 and read-only; the object is frozen and
caches nothing.  Derived quantities are free functions in
:mod:`pwactl.geometry.operations` and friends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import GeometryError
from .tolerances import ZERO_ROW_TOL

__all__ = ["Polytope", "PolytopeStack"]


def _frozen(a):
    a = np.array(a, dtype=np.float64, order="C", copy=True)
    a.setflags(write=False)
    return a


def normalise_rows(A, b):
    """Return ``(A, b)`` with unit-norm rows, trivially true zero rows dropped.

    A false zero row (``0 <= b < 0``) becomes the single row ``0 x <= -1``.
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    if A.ndim != 2 or A.shape[0] != b.shape[0]:
        raise GeometryError(f"A must be m x n and b of length m; got A {A.shape}, b {b.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b) | (b == np.inf))):
        raise GeometryError("A and b must be finite (b may be +inf for a vacuous row)")
    norms = np.linalg.norm(A, axis=1)
    zero = norms < ZERO_ROW_TOL
    keep = ~zero & np.isfinite(b)
    An = A[keep] / norms[keep, None]
    bn = b[keep] / norms[keep]
    if np.any(zero & (b < 0)):
        An = np.vstack([An, np.zeros((1, A.shape[1]))])
        bn = np.append(bn, -1.0)
    return An, bn


@dataclass(frozen=True, slots=True, eq=False)
class Polytope:
    """A polytope (possibly unbounded, empty or lower-dimensional) ``{x : A x <= b}``.

    Parameters
    ----------
    A : array_like, shape (m, n)
    b : array_like, shape (m,)
    normalise : bool
        Scale rows to unit norm (default).  Pass ``False`` only for arrays
        already normalised by pwactl (e.g. read back from a result file).
    """

    A: np.ndarray
    b: np.ndarray

    def __init__(self, A, b, normalise=True):
        A = np.asarray(A, dtype=np.float64)
        if A.ndim == 1 and A.size == 0:
            raise GeometryError("A needs an explicit shape (0, n) for a polytope with no rows")
        if normalise:
            A, b = normalise_rows(A, b)
        else:
            b = np.asarray(b, dtype=np.float64).reshape(-1)
            if A.ndim != 2 or A.shape[0] != b.shape[0]:
                raise GeometryError(f"A must be m x n and b of length m; got {A.shape}, {b.shape}")
        object.__setattr__(self, "A", _frozen(A))
        object.__setattr__(self, "b", _frozen(b))

    # -- constructors -----------------------------------------------------------------
    @classmethod
    def from_box(cls, lo, hi):
        """The box ``lo <= x <= hi`` (entries may be infinite: no row then)."""
        lo = np.asarray(lo, dtype=np.float64).reshape(-1)
        hi = np.asarray(hi, dtype=np.float64).reshape(-1)
        if lo.shape != hi.shape:
            raise GeometryError(f"box bounds differ in length: {lo.shape} vs {hi.shape}")
        n = lo.size
        eye = np.eye(n)
        A = np.vstack([eye, -eye])
        b = np.concatenate([hi, -lo])
        keep = np.isfinite(b)
        return cls(A[keep], b[keep])

    @classmethod
    def universe(cls, n):
        """All of R^n (no rows)."""
        return cls(np.zeros((0, n)), np.zeros(0))

    # -- plain properties (cheap, not cached) ------------------------------------------
    @property
    def dim(self) -> int:
        """Dimension n of the ambient space."""
        return self.A.shape[1]

    @property
    def n_rows(self) -> int:
        return self.A.shape[0]

    def __repr__(self):
        return f"Polytope(dim={self.dim}, rows={self.n_rows})"

    def contains_point(self, x, tol=None) -> bool:
        """``A x <= b + tol`` (default ``CONTAIN_TOL``) for one point."""
        from .tolerances import CONTAIN_TOL
        tol = CONTAIN_TOL if tol is None else tol
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        return bool(np.all(self.A @ x <= self.b + tol))

    def contains_points(self, X, tol=None) -> np.ndarray:
        """Boolean mask over the rows of ``X`` (N x n)."""
        from .tolerances import CONTAIN_TOL
        tol = CONTAIN_TOL if tol is None else tol
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        if self.n_rows == 0:
            return np.ones(X.shape[0], dtype=bool)
        return np.all(X @ self.A.T <= self.b + tol, axis=1)


@dataclass(frozen=True, slots=True, eq=False)
class PolytopeStack:
    """Many polytopes of one dimension in CSR-like stacked arrays.

    Polytope ``k`` is ``{x : rows[o_k:o_{k+1}] x <= b[o_k:o_{k+1}]}`` with
    ``o = offsets`` (int64, length ``count + 1``).  This is exactly the
    layout the HDF5 result file stores.
    """

    rows: np.ndarray
    b: np.ndarray
    offsets: np.ndarray

    def __init__(self, rows, b, offsets):
        rows = np.asarray(rows, dtype=np.float64)
        offsets = np.asarray(offsets, dtype=np.int64)
        b = np.asarray(b, dtype=np.float64).reshape(-1)
        if rows.ndim != 2 or rows.shape[0] != b.shape[0] or offsets.ndim != 1 or offsets.size < 1 \
                or offsets[0] != 0 or offsets[-1] != rows.shape[0] or np.any(np.diff(offsets) < 0):
            raise GeometryError("inconsistent stacked polytope arrays (rows, b, offsets)")
        object.__setattr__(self, "rows", _frozen(rows))
        object.__setattr__(self, "b", _frozen(b))
        o = offsets.copy()
        o.setflags(write=False)
        object.__setattr__(self, "offsets", o)

    @classmethod
    def from_list(cls, polys, dim=None):
        polys = list(polys)
        if dim is None:
            if not polys:
                raise GeometryError("an empty stack needs its dimension")
            dim = polys[0].dim
        if any(p.dim != dim for p in polys):
            raise GeometryError("all polytopes in a stack must have the same dimension")
        counts = np.array([p.n_rows for p in polys], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        rows = np.vstack([p.A for p in polys]) if polys else np.zeros((0, dim))
        b = np.concatenate([p.b for p in polys]) if polys else np.zeros(0)
        return cls(rows.reshape(-1, dim), b, offsets)

    @property
    def dim(self) -> int:
        return self.rows.shape[1]

    def __len__(self):
        return self.offsets.size - 1

    def __getitem__(self, k) -> Polytope:
        if not -len(self) <= k < len(self):
            raise IndexError(k)
        k %= len(self)
        s, e = self.offsets[k], self.offsets[k + 1]
        return Polytope(self.rows[s:e], self.b[s:e], normalise=False)

    def __iter__(self):
        return (self[k] for k in range(len(self)))

    def to_list(self):
        return list(self)
