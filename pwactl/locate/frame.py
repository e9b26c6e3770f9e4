"""The coordinates point location works in: the problem's scaled state coordinates.

Region rows are unit-normalised in the user's units, so a slack on ``a x - b``
is a distance in user units, and a fixed slack is huge along an axis of scale
1e-3 and nothing along one of scale 1e3.  Point location therefore tests
containment in the coordinates of :class:`pwactl.scaling.Scaling` (the union
of the phases' state boxes mapped to ``[-1, 1]`` per axis, as the synthesis,
the law and ``pwactl verify`` use), ``z = (x - cx) / sx``, with every row made
unit-norm there: ``x`` is in a region when each row has ``a_z z - b_z <= CONTAIN_TOL``
— at most ``CONTAIN_TOL`` outside in scaled units, on every axis alike.

:class:`LocateFrame` holds ``(cx, sx)``; ``to_z`` is the one formula the
compiled kernel's caller and the exported C both evaluate, ``(x - cx) / sx``
(correctly rounded, so both get the same ``z``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.polytope import Polytope, PolytopeStack

__all__ = ["LocateFrame", "problem_scaling"]


@dataclass(frozen=True, eq=False)
class LocateFrame:
    """``z = (x - centre) / scale`` (``scale > 0``); the identity frame by default."""

    centre: np.ndarray
    scale: np.ndarray

    @classmethod
    def identity(cls, n):
        return cls(np.zeros(n), np.ones(n))

    @classmethod
    def of_scaling(cls, scaling):
        """The state part ``(cx, sx)`` of a :class:`pwactl.scaling.Scaling`."""
        return cls(np.asarray(scaling.cx, dtype=np.float64), np.asarray(scaling.sx, dtype=np.float64))

    @property
    def is_identity(self) -> bool:
        return bool(np.all(self.centre == 0.0) and np.all(self.scale == 1.0))

    def to_z(self, X) -> np.ndarray:
        """States (N, n) in the frame's coordinates, C-contiguous float64."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        if self.is_identity:
            return np.ascontiguousarray(X)
        return np.ascontiguousarray((X - self.centre) / self.scale)

    def rows(self, A, b):
        """``{A x <= b}`` as ``{A_z z <= b_z}`` with unit rows in ``z`` (row count kept;
        a zero row stays a zero row)."""
        A = np.asarray(A, dtype=np.float64).reshape(-1, self.centre.size)
        b = np.asarray(b, dtype=np.float64).reshape(-1)
        Az = A * self.scale
        bz = b - A @ self.centre
        nrm = np.linalg.norm(Az, axis=1)
        nrm = np.where(nrm > 0, nrm, 1.0)
        return Az / nrm[:, None], bz / nrm

    def stack(self, stack: PolytopeStack) -> PolytopeStack:
        """A stack of regions in ``x`` as the same regions in ``z`` (same offsets)."""
        if self.is_identity:
            return stack
        Az, bz = self.rows(stack.rows, stack.b)
        return PolytopeStack(Az, bz, stack.offsets)

    def polytope(self, P: Polytope) -> Polytope:
        Az, bz = self.rows(P.A, P.b)
        return Polytope(Az, bz, normalise=False)

    def boxes(self, lo, hi):
        """Per-region boxes ``(lo, hi)`` (R, n) in ``z`` (scale > 0 keeps the order)."""
        return ((np.asarray(lo, dtype=np.float64) - self.centre) / self.scale,
                (np.asarray(hi, dtype=np.float64) - self.centre) / self.scale)

    def to_x(self, Z) -> np.ndarray:
        return self.centre + np.asarray(Z, dtype=np.float64) * self.scale


def problem_scaling(problem):
    """The problem's scaled coordinates, :meth:`pwactl.scaling.Scaling.from_problem` (what the
    synthesis and the law were computed in; rebuilt from a result file alone); the identity
    for a problem without phases."""
    from pwactl.scaling import Scaling

    if not problem.phases:
        return Scaling(np.zeros(problem.n), np.ones(problem.n), np.zeros(problem.m),
                       np.ones(problem.m))
    return Scaling.from_problem(problem)
