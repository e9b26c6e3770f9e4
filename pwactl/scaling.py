"""Scaled coordinates shared by the synthesis (:mod:`pwactl.reach`) and the law (:mod:`pwactl.law`).

State and input scales of real problems differ by orders of magnitude (the
powertrain: engine speed up to 720 rad/s, shaft angle ~0.03 rad, a target
0.005 rad thin).  The tolerances of :mod:`pwactl.geometry.tolerances` are
absolute distances, so the synthesis works in coordinates where the
bounding box of every phase's constraint set is ``[-1, 1]`` per axis::

    x = cx + sx * z,        u = cu + su * w

(``sx`` the half-widths, ``cx`` the centres; an axis unbounded in every phase
keeps scale 1 and centre 0).  A mode ``x+ = A x + B u + f`` becomes
``z+ = Az z + Bz w + fz`` with ``Az = Sx^-1 A Sx``, ``Bz = Sx^-1 B Su``,
``fz = Sx^-1 (A cx + B cu + f - cx)``.  Pieces are mapped back to x at the end
(rows re-normalised), so results and files are always in the user's units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.operations import bounding_box
from pwactl.geometry.polytope import Polytope

__all__ = ["Scaling", "centre_scale"]


def centre_scale(lo, hi):
    """Centre and half-width per axis of the box ``[lo, hi]`` (0 and 1 where it is empty,
    degenerate or unbounded)."""
    ok = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    c = np.where(ok, 0.5 * (lo + hi), 0.0)
    s = np.where(ok, 0.5 * (hi - lo), 1.0)
    return c, s


@dataclass(frozen=True, eq=False)
class Scaling:
    """The affine change of coordinates ``x = cx + sx z``, ``u = cu + su w``."""

    cx: np.ndarray
    sx: np.ndarray
    cu: np.ndarray
    su: np.ndarray

    @classmethod
    def from_problem(cls, problem):
        """Scales from the union of the bounding boxes of all phases' X and U."""
        n, m = problem.n, problem.m
        lo_x, hi_x = np.full(n, np.inf), np.full(n, -np.inf)
        lo_u, hi_u = np.full(m, np.inf), np.full(m, -np.inf)
        for ph in problem.phases:
            lo, hi = bounding_box(ph.X)
            lo_x, hi_x = np.minimum(lo_x, lo), np.maximum(hi_x, hi)
            lo, hi = bounding_box(ph.U)
            lo_u, hi_u = np.minimum(lo_u, lo), np.maximum(hi_u, hi)
        cx, sx = centre_scale(lo_x, hi_x)
        cu, su = centre_scale(lo_u, hi_u)
        return cls(cx, sx, cu, su)

    @classmethod
    def from_dict(cls, d):
        return cls(*(np.asarray(d[k], dtype=np.float64) for k in ("cx", "sx", "cu", "su")))

    def to_dict(self):
        return {k: getattr(self, k).tolist() for k in ("cx", "sx", "cu", "su")}

    # -- sets ------------------------------------------------------------------------
    def state_set(self, P: Polytope) -> Polytope:
        """``{z : cx + sx z ∈ P}``."""
        return Polytope(P.A * self.sx, P.b - P.A @ self.cx)

    def joint_set(self, P: Polytope) -> Polytope:
        """``{(z, w) : (cx + sx z, cu + su w) ∈ P}`` for a set in (x, u)."""
        s = np.concatenate([self.sx, self.su])
        c = np.concatenate([self.cx, self.cu])
        return Polytope(P.A * s, P.b - P.A @ c)

    def input_set(self, P: Polytope) -> Polytope:
        """``{w : cu + su w ∈ P}`` for a set in u."""
        return Polytope(P.A * self.su, P.b - P.A @ self.cu)

    def unscale_set(self, Pz: Polytope) -> Polytope:
        """``{x : (x - cx) / sx ∈ Pz}``, back in the user's coordinates."""
        A = Pz.A / self.sx
        return Polytope(A, Pz.b + A @ self.cx)

    # -- dynamics and points ---------------------------------------------------------
    def dynamics(self, A, B, f):
        """Scaled ``(Az, Bz, fz)`` of ``x+ = A x + B u + f``."""
        A = np.asarray(A, dtype=np.float64)
        B = np.asarray(B, dtype=np.float64).reshape(A.shape[0], -1)
        f = np.asarray(f, dtype=np.float64).reshape(-1)
        Az = (A * self.sx) / self.sx[:, None]
        Bz = (B * self.su) / self.sx[:, None]
        fz = (A @ self.cx + B @ self.cu + f - self.cx) / self.sx
        return Az, Bz, fz

    def points(self, X) -> np.ndarray:
        """States x (k x n) to scaled z."""
        return (np.atleast_2d(np.asarray(X, dtype=np.float64)) - self.cx) / self.sx

    def to_z(self, x) -> np.ndarray:
        """One state (or an array of them, any shape ending in n) to scaled z."""
        return (np.asarray(x, dtype=np.float64) - self.cx) / self.sx

    def to_x(self, z) -> np.ndarray:
        """One scaled state (or an array of them) back to x."""
        return self.cx + self.sx * np.asarray(z, dtype=np.float64)

    def unscale_points(self, Z) -> np.ndarray:
        return self.cx + np.atleast_2d(np.asarray(Z, dtype=np.float64)) * self.sx
