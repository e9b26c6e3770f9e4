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
constraint sets by :meth:`pwactl.scaling.Scaling.from_problem` (the same
map the synthesis uses, recomputed from the file, not read from it).
Witness points are mapped back to x before they are reported.  Law regions are
checked as the sets point location accepts (:func:`accepted_set`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.geometry.tolerances import CONTAIN_TOL
from pwactl.scaling import Scaling

__all__ = ["Scaling", "scaled_objects"]


def _mode(sc, md):
    A, B, f = sc.dynamics(md.A, md.B, md.f)
    return replace(md, A=A, B=B, f=f, domain=sc.state_set(md.domain))


def _phase(sc, ph):
    c = ph.cost
    cost = replace(c, Q=sc.sx[:, None] * c.Q * sc.sx[None, :],
                   P=sc.sx[:, None] * c.P * sc.sx[None, :],
                   R=sc.su[:, None] * c.R * sc.su[None, :],
                   x_ref=sc.to_z(c.x_ref), u_ref=(c.u_ref - sc.cu) / sc.su)
    return replace(ph, constraints=sc.joint_set(ph.constraints), X=sc.state_set(ph.X),
                   U=sc.input_set(ph.U), target=sc.state_set(ph.target), cost=cost,
                   uncertainty=_uncertainty(sc, getattr(ph, "uncertainty", None)))


def _uncertainty(sc, unc):
    """A robust phase's vertex models and disturbance box in scaled coordinates: the
    models like the modes, the boxes (additive on the state) divided by ``sx``."""
    if unc is None:
        return None
    models = tuple(tuple(sc.dynamics(A, B, f) for A, B, f in per_mode)
                   for per_mode in unc.vertex_models)
    return replace(unc, vertex_models=models,
                   disturbance_lo=np.asarray(unc.disturbance_lo, float) / sc.sx,
                   disturbance_hi=np.asarray(unc.disturbance_hi, float) / sc.sx,
                   gap_lo=np.asarray(unc.gap_lo, float) / sc.sx,
                   gap_hi=np.asarray(unc.gap_hi, float) / sc.sx)


def accepted_set(sc, P):
    """The states ``eval``/``ctrl.evaluate``/the C code accept in the stored region ``P``,
    in scaled coordinates: its unit rows relaxed by ``CONTAIN_TOL`` (what the claims must
    hold on; the synthesis stores regions inset by that much)."""
    Pz = sc.state_set(P)
    return Polytope(Pz.A, Pz.b + CONTAIN_TOL, normalise=False)


def _law(sc, law):
    regions = PolytopeStack.from_list([accepted_set(sc, P) for P in law.regions],
                                      dim=len(sc.sx))
    F = np.asarray(law.F)
    G = np.asarray(law.G)
    Fz = (1.0 / sc.su)[None, :, None] * F * sc.sx[None, None, :]
    Gz = ((F @ sc.cx) + G - sc.cu[None, :]) / sc.su[None, :]
    bounds = law.bounds
    if bounds is not None:  # a clipped law's bounds are affine laws of one input too
        Fb, Gb = np.asarray(bounds.F), np.asarray(bounds.G)
        bounds = replace(bounds, F=Fb * sc.sx[None, :] / sc.su[0],
                         G=(Fb @ sc.cx + Gb - sc.cu[0]) / sc.su[0])
    return replace(law, regions=regions, F=Fz, G=Gz, bounds=bounds)


def _layers(sc, pl):
    if pl is None:
        return None
    layers = tuple(tuple(replace(pc, polytope=sc.state_set(pc.polytope)) for pc in layer)
                   for layer in pl.layers)
    return replace(pl, layers=layers)


def scaled_objects(problem, laws, layers):
    """``(scaling, problem_z, laws_z, layers_z)``: everything in scaled coordinates."""
    sc = Scaling.from_problem(problem)
    pz = replace(problem, modes=tuple(_mode(sc, md) for md in problem.modes),
                 phases=tuple(_phase(sc, ph) for ph in problem.phases))
    lz = {k: _law(sc, v) for k, v in laws.items()}
    yz = {k: _layers(sc, v) for k, v in (layers or {}).items()}
    return sc, pz, lz, yz
