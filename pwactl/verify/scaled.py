"""The coordinates the exact checks work in.

Tolerances (:mod:`pwactl.geometry.tolerances`) are absolute distances on
unit-norm rows.  State scales of real problems differ by orders of
magnitude (the powertrain: engine speed up to 720 rad/s, a target 0.005 rad
thin), so the checks run in coordinates where the bounding box of the union
of all phases' state constraint sets is ``[-1, 1]`` per axis, and likewise
for the inputs::

    x = cx + sx * z,        u = cu + su * w

An affine bijection maps containment, covering and overlap statements to
equivalent ones, so nothing is lost; tolerances then read as fractions of
each axis' half-range.  The map is computed here from the file's own
constraint sets (not taken from the synthesis).  Witness points are mapped
back to x before they are reported.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pwactl.geometry.polytope import Polytope, PolytopeStack

from .context import bbox

__all__ = ["Scaling", "scaled_objects"]


def _centre_scale(lo, hi):
    ok = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    return np.where(ok, 0.5 * (lo + hi), 0.0), np.where(ok, 0.5 * (hi - lo), 1.0)


@dataclass(frozen=True, eq=False)
class Scaling:
    """``x = cx + sx z``, ``u = cu + su w``."""

    cx: np.ndarray
    sx: np.ndarray
    cu: np.ndarray
    su: np.ndarray

    @classmethod
    def of(cls, problem):
        """From the bounding boxes of every phase's X and U."""
        n, m = problem.n, problem.m
        lox, hix = np.full(n, np.inf), np.full(n, -np.inf)
        lou, hiu = np.full(m, np.inf), np.full(m, -np.inf)
        for ph in problem.phases:
            lo, hi = bbox(ph.X)
            lox, hix = np.minimum(lox, lo), np.maximum(hix, hi)
            lo, hi = bbox(ph.U)
            lou, hiu = np.minimum(lou, lo), np.maximum(hiu, hi)
        cx, sx = _centre_scale(lox, hix)
        cu, su = _centre_scale(lou, hiu)
        return cls(cx, sx, cu, su)

    def to_x(self, z):
        return self.cx + self.sx * np.asarray(z, dtype=np.float64)

    def to_z(self, x):
        return (np.asarray(x, dtype=np.float64) - self.cx) / self.sx

    def states(self, P: Polytope) -> Polytope:
        """``{z : cx + sx z ∈ P}``."""
        return Polytope(P.A * self.sx, P.b - P.A @ self.cx)

    def joint(self, P: Polytope) -> Polytope:
        """``{(z, w) : (x, u) ∈ P}`` for a polytope in (x, u)."""
        c = np.concatenate([self.cx, self.cu])
        s = np.concatenate([self.sx, self.su])
        return Polytope(P.A * s, P.b - P.A @ c)

    def inputs(self, P: Polytope) -> Polytope:
        return Polytope(P.A * self.su, P.b - P.A @ self.cu)


def _mode(sc, md):
    Si = 1.0 / sc.sx
    A = Si[:, None] * md.A * sc.sx[None, :]
    B = Si[:, None] * md.B * sc.su[None, :]
    f = Si * (md.A @ sc.cx + md.B @ sc.cu + md.f - sc.cx)
    return replace(md, A=A, B=B, f=f, domain=sc.states(md.domain))


def _phase(sc, ph):
    c = ph.cost
    cost = replace(c, Q=sc.sx[:, None] * c.Q * sc.sx[None, :],
                   P=sc.sx[:, None] * c.P * sc.sx[None, :],
                   R=sc.su[:, None] * c.R * sc.su[None, :],
                   x_ref=sc.to_z(c.x_ref), u_ref=(c.u_ref - sc.cu) / sc.su)
    return replace(ph, constraints=sc.joint(ph.constraints), X=sc.states(ph.X),
                   U=sc.inputs(ph.U), target=sc.states(ph.target), cost=cost)


def _law(sc, law):
    regions = PolytopeStack.from_list([sc.states(P) for P in law.regions], dim=len(sc.sx))
    F = np.asarray(law.F)
    G = np.asarray(law.G)
    Fz = (1.0 / sc.su)[None, :, None] * F * sc.sx[None, None, :]
    Gz = ((F @ sc.cx) + G - sc.cu[None, :]) / sc.su[None, :]
    return replace(law, regions=regions, F=Fz, G=Gz)


def _layers(sc, pl):
    if pl is None:
        return None
    layers = tuple(tuple(replace(pc, polytope=sc.states(pc.polytope)) for pc in layer)
                   for layer in pl.layers)
    return replace(pl, layers=layers)


def scaled_objects(problem, laws, layers):
    """``(scaling, problem_z, laws_z, layers_z)``: everything in scaled coordinates."""
    sc = Scaling.of(problem)
    pz = replace(problem, modes=tuple(_mode(sc, md) for md in problem.modes),
                 phases=tuple(_phase(sc, ph) for ph in problem.phases))
    lz = {k: _law(sc, v) for k, v in laws.items()}
    yz = {k: _layers(sc, v) for k, v in (layers or {}).items()}
    return sc, pz, lz, yz
