"""Geometric validation of a compiled spec, each failure with a witness point.

Checks (all by small LPs, :mod:`pwactl.spec.set_checks`):

- the global and every phase's constraint set has interior and is bounded
  (joint (x, u) set and its state-only part X);
- mode domains do not overlap with interior inside the global state set,
  and cover it without holes; each phase's modes cover the phase's X;
- each mode a phase uses applies somewhere in the phase's X;
- each target is non-empty, and meets the phase's constraints with interior;
- "until it covers" sets lie inside the phase's X;
- the simulation's initial state lies in the global state constraints.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pwactl.geometry import Polytope
from pwactl.geometry.tolerances import CONTAIN_TOL, COVER_MIN_RADIUS, MIN_RADIUS
from pwactl.model import Cost, CoverSet, Phase

from .phases import read_cost, split_rows
from .set_checks import (chebyshev, hole_witness, intersect, overlap_witness, unbounded_direction,
                         violated_row)

__all__ = ["check_constraint_set", "check_modes", "build_phase", "check_covers"]


def _fmt(names, x):
    return "(" + ", ".join(f"{n}={v:.6g}" for n, v in zip(names, x)) + ")"


def row_text(names, a, b):
    """A constraint row as readable text, e.g. ``0.707*x1 - 0.707*x2 <= 0.5``."""
    terms = [f"{'-' if c < 0 else '+'} {abs(c):.4g}*{nm}" for nm, c in zip(names, a) if c != 0]
    lhs = " ".join(terms).lstrip("+ ")
    return f"{lhs} <= {b:.6g}"


def check_constraint_set(src, key, joint, X, states, inputs):
    """The joint set must have interior and be bounded; X must be bounded."""
    names = list(states) + list(inputs)
    _, r = chebyshev(joint)
    if r <= MIN_RADIUS:
        what = "empty" if r < -MIN_RADIUS or not np.isfinite(r) else "without interior"
        raise src.error(key, f"the constraint set is {what} (largest inscribed ball radius "
                        f"{r:.3g}; expected > {MIN_RADIUS:g})")
    for P, nm in ((joint, names), (X, list(states))):
        d = unbounded_direction(P)
        if d is not None:
            i, s = d
            raise src.error(key, f"the constraint set is unbounded: {nm[i]} can go to "
                            f"{'+' if s > 0 else '-'}infinity; expected bounds on every "
                            "state and input")


def check_modes(src, modes, X, states):
    """Domains must not overlap with interior in ``X`` and must cover ``X``."""
    for a in range(len(modes)):
        for b in range(a + 1, len(modes)):
            w = overlap_witness(intersect(modes[a].domain, X), modes[b].domain)
            if w is not None:
                raise src.error(f"modes.{modes[b].name}.domain",
                                f"domain overlaps mode {modes[a].name!r}'s domain with interior, "
                                f"e.g. at {_fmt(states, w)}")
    w = hole_witness(X, [md.domain for md in modes])
    if w is not None:
        raise src.error("modes", f"the mode domains leave a hole in the constrained state space, "
                        f"e.g. at {_fmt(states, w)} no mode applies")


def build_phase(src, draft, modes, states, inputs, params):
    """Validate one phase draft and return the :class:`~pwactl.model.Phase`."""
    n = len(states)
    key = f"phases.{draft.name}"
    joint, X, U = split_rows(draft.G, draft.h, n)
    check_constraint_set(src, f"{key}.constraints", joint, X, states, inputs)
    by_name = {md.name: md for md in modes}
    used = [by_name[m] for m in draft.modes]
    for md in used:
        if overlap_witness(X, md.domain) is None:
            raise src.error(f"{key}.modes", f"mode {md.name!r} never applies: its domain does not "
                            "meet the phase's state constraints with interior")
    w = hole_witness(X, [md.domain for md in used])
    if w is not None:
        raise src.error(f"{key}.modes", f"the phase's modes ({', '.join(draft.modes)}) leave a "
                        f"hole in its constrained state space, e.g. at {_fmt(states, w)}")
    Gt, ht = draft.target_rows
    raw = Polytope(Gt, ht)
    _, r = chebyshev(raw)
    if r <= MIN_RADIUS:
        what = "empty" if r < -MIN_RADIUS or not np.isfinite(r) else \
            "lower-dimensional (no interior)"
        raise src.error(f"{key}.target", f"the target is {what} (largest inscribed ball radius "
                        f"{r:.3g}; expected a full-dimensional set, radius > {MIN_RADIUS:g})")
    target = intersect(raw, X)
    lifted = Polytope(np.hstack([Gt, np.zeros((Gt.shape[0], len(inputs)))]), ht)
    _, r = chebyshev(intersect(lifted, joint))
    if r <= MIN_RADIUS:
        names = list(states) + list(inputs)
        bad = [k for k in range(joint.n_rows)
               if chebyshev(intersect(lifted, Polytope(joint.A[k:k + 1], joint.b[k:k + 1],
                                                       normalise=False)))[1] <= MIN_RADIUS]
        extra = f"; it violates {row_text(names, joint.A[bad[0]], joint.b[bad[0]])}" \
            if bad else ""
        raise src.error(f"{key}.target", "the target lies outside the phase's constraints (no "
                        f"interior in common){extra}")
    Q, R, P, x_ref, u_ref = read_cost(src, f"{key}.cost", draft.cost_tbl, states, inputs,
                                      target, params)
    return Phase(name=draft.name, modes=draft.modes, constraints=joint, X=X, U=U, target=target,
                 cost=Cost(Q, R, P, x_ref, u_ref), stop=draft.stop, synthesis=draft.synthesis,
                 hands_over_to=draft.hands_over_to)


def check_covers(src, phases, symbolic, x0, states):
    """Resolve ``"simulation.x0"`` cover points and check every cover set lies in X.

    Returns the phases with resolved cover points.
    """
    by_name = {p.name: p for p in phases}
    out = []
    for ph in phases:
        cov = ph.stop.until_covers
        key = f"phases.{ph.name}.stop.until_covers"
        if cov is not None and cov.points is not None:
            pts = cov.points.copy()
            if symbolic.get(ph.name):
                if x0 is None:
                    raise src.error(f"{key}.points", "\"simulation.x0\" used but the spec has no "
                                    "[simulation] section")
                pts[symbolic[ph.name]] = x0
                cov = CoverSet(points=pts)
                ph = dataclasses.replace(ph, stop=dataclasses.replace(ph.stop, until_covers=cov))
            for k, p in enumerate(pts):
                if not ph.X.contains_point(p, CONTAIN_TOL):
                    raise src.error(f"{key}.points[{k}]", f"point {_fmt(states, p)} is outside "
                                    "the phase's state constraints and can never be covered")
        elif cov is not None:
            if cov.phase == ph.name:
                raise src.error(f"{key}.phase", f"phase {ph.name} cannot cover its own target "
                                "(the target is layer 0: the phase would stop before its first "
                                "step); name the phase that hands over to this one")
            P = cov.region if cov.region is not None else by_name[cov.phase].target
            if cov.polytope is not None:
                _, r = chebyshev(P)
                if r <= MIN_RADIUS:
                    what = "empty" if r < -MIN_RADIUS or not np.isfinite(r) else \
                        "lower-dimensional (no interior)"
                    raise src.error(f"{key}.{'hull' if cov.hull_points is not None else 'set'}",
                                    f"the set to cover is {what} (largest inscribed ball radius "
                                    f"{r:.3g}; expected > {MIN_RADIUS:g})")
            v = violated_row(P, ph.X)
            if v is not None:
                k, w = v
                at = f", e.g. at {_fmt(states, w)}" if w is not None else " (it is unbounded)"
                raise src.error(key, f"the set to cover is not inside the phase's state "
                                f"constraints{at}")
            r = _scaled_radius(P, phases)
            if r <= COVER_MIN_RADIUS:
                kind = next(k for k in ("box", "hull", "set", "phase")
                            if getattr(cov, {"phase": "phase", "box": "box", "hull": "hull_points",
                                             "set": "polytope"}[k]) is not None)
                what = f"phase {cov.phase}'s target" if kind == "phase" else "the set to cover"
                raise src.error(f"{key}.{kind}", f"{what} is too thin to cover: its largest "
                                f"inscribed ball has radius {r:.3g} in scaled units (each state "
                                f"axis of X mapped to [-1, 1]), expected > {COVER_MIN_RADIUS:g}; "
                                "widen it, or list the states to cover as points = [...]")
        out.append(ph)
    return tuple(out)


def _scaled_radius(P, phases):
    """Chebyshev radius of ``P`` in the problem's scaled coordinates
    (:meth:`pwactl.scaling.Scaling.from_problem`: the union of the phases' X boxes)."""
    from pwactl.geometry.operations import bounding_box
    from pwactl.scaling import centre_scale

    n = P.A.shape[1]
    lo, hi = np.full(n, np.inf), np.full(n, -np.inf)
    for ph in phases:
        a, b = bounding_box(ph.X)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    c, s = centre_scale(lo, hi)
    return chebyshev(Polytope(P.A * s, P.b - P.A @ c))[1]
