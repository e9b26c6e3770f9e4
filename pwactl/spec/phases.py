"""Compiling ``[phases.NAME]``: modes, extra constraints, target, cost, stop rules.

Geometry-dependent checks (emptiness, containment, holes) live in
:mod:`pwactl.spec.validation`; this module only reads and shapes.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry import Polytope
from pwactl.model import CoverSet, StopRules, SynthesisOptions

from .set_checks import chebyshev
from .system import rows_of
from . import values as V

__all__ = ["PhaseDraft", "read_phases", "split_rows", "read_cost"]

_PHASE_KEYS = ("modes", "constraints", "target", "cost", "stop", "hands_over_to", "synthesis",
               "uncertainty")
_SYNTH_KEYS = ("sliver_ratio", "max_rows", "margin", "law", "approx_depth", "row_growth",
               "exact_steps")
#: forms of the explicit law (SynthesisOptions.law)
LAW_FORMS = ("regions", "clipped")
_COST_KEYS = ("Q", "R", "P", "x_ref", "u_ref")
_STOP_KEYS = ("max_steps", "max_regions", "time_limit", "until_converged", "until_covers")


class PhaseDraft:
    """A phase read from the spec, before validation turns it into a Phase."""

    def __init__(self, name, modes, G, h, target_rows, cost_tbl, stop, hands_over_to,
                 synthesis=SynthesisOptions()):
        self.synthesis = synthesis
        self.name = name
        self.modes = modes
        self.G, self.h = G, h
        self.target_rows = target_rows
        self.cost_tbl = cost_tbl
        self.stop = stop
        self.hands_over_to = hands_over_to


def split_rows(G, h, n):
    """Split joint rows into the polytopes ``(joint, X, U)``.

    ``X`` gets the rows whose input part is zero, ``U`` those whose state
    part is zero (rows with both parts stay only in ``joint``).
    """
    state_only = ~np.any(G[:, n:], axis=1)
    input_only = ~np.any(G[:, :n], axis=1)
    joint = Polytope(G, h)
    X = Polytope(G[state_only][:, :n], h[state_only])
    U = Polytope(G[input_only][:, n:], h[input_only])
    return joint, X, U


def hull_polytope(src, key, points):
    """The convex hull of ``points`` (k x n) as inequalities; a hull without interior
    (fewer than n + 1 affinely independent points) is refused."""
    n = points.shape[1]
    centred = points - points.mean(axis=0)
    rank = np.linalg.matrix_rank(centred, tol=1e-9 * max(1.0, float(np.abs(points).max())))
    if rank < n:
        raise src.error(key, f"the hull of these {len(points)} points is lower-dimensional "
                        f"(they span {rank} of {n} dimensions); expected at least {n + 1} "
                        "points not on one hyperplane")
    if n == 1:
        return Polytope.from_box(points.min(axis=0), points.max(axis=0))
    from scipy.spatial import ConvexHull, QhullError

    try:
        eq = ConvexHull(points).equations  # rows [a, c] with a x + c <= 0 inside
    except QhullError as exc:
        raise src.error(key, f"the hull of these points cannot be computed ({exc})") from None
    return Polytope(eq[:, :n], -eq[:, n])


def _cover(src, key, value, states, params, phase_names):
    V.table(src, key, value)
    if len(value) != 1 or next(iter(value)) not in ("points", "box", "phase", "set", "hull"):
        raise src.error(key, "expected exactly one of points = [...], box = {state = [lo, hi]}, "
                        "phase = \"NAME\", set = [inequalities] or hull = [[...], ...]; got "
                        f"keys {', '.join(value) or '(none)'}")
    kind, v = next(iter(value.items()))
    kk = f"{key}.{kind}"
    n = len(states)
    if kind == "set":
        if not isinstance(v, list) or not v:
            raise src.error(kk, f"expected a non-empty list of inequalities over the states, "
                            f"got {V.describe(v)}")
        G, h = rows_of(src, kk, v, list(states), params)
        return CoverSet(polytope=Polytope(G, h)), []
    if kind == "hull":
        if not isinstance(v, list) or not v:
            raise src.error(kk, f"expected a non-empty list of points, got {V.describe(v)}")
        pts = np.array([V.vector(src, f"{kk}[{k}]", p, n, params) for k, p in enumerate(v)])
        return CoverSet(polytope=hull_polytope(src, kk, pts), hull_points=pts), []
    if kind == "phase":
        name = V.string(src, kk, v)
        if name not in phase_names:
            raise src.error(kk, f"unknown phase {name!r}; phases are {', '.join(phase_names)}",
                            name)
        return CoverSet(phase=name), []
    if kind == "box":
        V.table(src, kk, v)
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        for s, lohi in v.items():
            if s not in states:
                raise src.error(f"{kk}.{s}", f"unknown state {s!r}; states are "
                                f"{', '.join(states)}")
            if not isinstance(lohi, list) or len(lohi) != 2:
                raise src.error(f"{kk}.{s}", f"expected [lower, upper], got {V.describe(lohi)}")
            j = states.index(s)
            lo[j] = V.number(src, f"{kk}.{s}[0]", lohi[0], params)
            hi[j] = V.number(src, f"{kk}.{s}[1]", lohi[1], params)
            if lo[j] > hi[j]:
                raise src.error(f"{kk}.{s}", f"lower bound {lo[j]:g} exceeds upper {hi[j]:g}")
        if not v:
            raise src.error(kk, "expected at least one state range")
        return CoverSet(box=Polytope.from_box(lo, hi)), []
    if not isinstance(v, list) or not v:
        raise src.error(kk, f"expected a non-empty list of points, got {V.describe(v)}")
    pts, symbolic = [], []
    for k, p in enumerate(v):
        if p == "simulation.x0":
            symbolic.append(k)
            pts.append(np.full(n, np.nan))
        else:
            if isinstance(p, str):
                raise src.error(f"{kk}[{k}]", f"expected a list of {n} numbers or the string "
                                f"\"simulation.x0\", got {p!r}", p)
            pts.append(V.vector(src, f"{kk}[{k}]", p, n, params))
    return CoverSet(points=np.array(pts)), symbolic


def _stop(src, key, tbl, states, params, phase_names):
    tbl = V.table(src, key, tbl, optional=True)
    V.check_keys(src, key, tbl, _STOP_KEYS)
    ms = V.integer(src, f"{key}.max_steps", tbl["max_steps"], 1) if "max_steps" in tbl else None
    mr = V.integer(src, f"{key}.max_regions", tbl["max_regions"], 1) \
        if "max_regions" in tbl else None
    tl = None
    if "time_limit" in tbl:
        tl = V.number(src, f"{key}.time_limit", tbl["time_limit"], params)
        if not tl > 0:
            raise src.error(f"{key}.time_limit", f"expected seconds > 0, got {tl:g}")
    uc = V.boolean(src, f"{key}.until_converged", tbl["until_converged"]) \
        if "until_converged" in tbl else True
    cover, symbolic = (None, [])
    if "until_covers" in tbl:
        cover, symbolic = _cover(src, f"{key}.until_covers", tbl["until_covers"], states, params,
                                 phase_names)
    if ms is None and mr is None and tl is None and not uc and cover is None:
        raise src.error(key, "no stop rule: give at least one of max_steps, max_regions, "
                        "time_limit, until_converged = true, until_covers")
    return StopRules(ms, mr, tl, uc, cover), symbolic


def _synthesis(src, key, tbl, n, m, params):
    tbl = V.table(src, key, tbl, optional=True)
    V.check_keys(src, key, tbl, _SYNTH_KEYS)
    ratio = 0.0
    if "sliver_ratio" in tbl:
        ratio = V.number(src, f"{key}.sliver_ratio", tbl["sliver_ratio"], params)
        if not 0.0 <= ratio < 1.0:
            raise src.error(f"{key}.sliver_ratio", f"expected a fraction in [0, 1), got {ratio:g}")
    rows = None
    if "max_rows" in tbl:
        rows = V.integer(src, f"{key}.max_rows", tbl["max_rows"], 2 * n + 2)
    margin = 0.0
    if "margin" in tbl:
        margin = V.number(src, f"{key}.margin", tbl["margin"], params)
        if not 0.0 <= margin < 0.1:
            raise src.error(f"{key}.margin", f"expected a distance in [0, 0.1) (scaled units: "
                            f"the constraint box is [-1, 1] per axis), got {margin:g}")
    law = "regions"
    if "law" in tbl:
        law = tbl["law"]
        if law not in LAW_FORMS:
            raise src.error(f"{key}.law", f"expected one of {', '.join(map(repr, LAW_FORMS))}, "
                            f"got {law!r}")
        if law == "clipped" and m != 1:
            raise src.error(f"{key}.law", f"'clipped' needs exactly one input; the system has {m}")
    depth = None
    if "approx_depth" in tbl:
        depth = V.number(src, f"{key}.approx_depth", tbl["approx_depth"], params)
        if not 0.0 < depth < 0.1:
            raise src.error(f"{key}.approx_depth", f"expected a distance in (0, 0.1) (scaled "
                            f"units: the constraint box is [-1, 1] per axis), got {depth:g}")
    growth = 3.0
    if "row_growth" in tbl:
        growth = V.number(src, f"{key}.row_growth", tbl["row_growth"], params)
        if not 1.0 <= growth <= 100.0:
            raise src.error(f"{key}.row_growth", f"expected a factor in [1, 100], got {growth:g}")
    exact = 0
    if "exact_steps" in tbl:
        exact = V.integer(src, f"{key}.exact_steps", tbl["exact_steps"], 0)
    return SynthesisOptions(float(ratio), rows, float(margin), law, depth, float(growth), exact)


def read_phases(src, data, states, inputs, mode_names, G0, h0, params):
    """Read every ``[phases.NAME]`` in file order into :class:`PhaseDraft` objects.

    ``G0, h0`` are the global joint constraint rows (added to each phase).
    Returns the drafts and, per phase, the indices of ``until_covers.points``
    that are the symbolic ``"simulation.x0"``.
    """
    tbl = V.table(src, "phases", data.get("phases"))
    if not tbl:
        raise src.error("phases", "expected at least one phase")
    names = list(tbl)
    joint = list(states) + list(inputs)
    n = len(states)
    drafts, symbolic = [], {}
    for name, ph in tbl.items():
        key = f"phases.{name}"
        ph = V.table(src, key, ph)
        V.check_keys(src, key, ph, _PHASE_KEYS, required=("target", "cost"))
        md = V.name_list(src, f"{key}.modes", ph["modes"], list(mode_names), "mode") \
            if "modes" in ph else tuple(mode_names)
        Ge, he = rows_of(src, f"{key}.constraints", ph.get("constraints"), joint, params)
        if not isinstance(ph["target"], list) or not ph["target"]:
            raise src.error(f"{key}.target", "expected a non-empty list of inequalities (an "
                            f"empty target is not a set to steer to), got "
                            f"{V.describe(ph['target'])}")
        Gt, ht = rows_of(src, f"{key}.target", ph["target"], joint, params, allowed=states,
                         why="an input; a target may only involve states")
        stop, sym = _stop(src, f"{key}.stop", ph.get("stop"), states, params, names)
        symbolic[name] = sym
        nxt = None
        if "hands_over_to" in ph:
            nxt = V.string(src, f"{key}.hands_over_to", ph["hands_over_to"])
            if nxt not in names:
                raise src.error(f"{key}.hands_over_to", f"unknown phase {nxt!r}; phases are "
                                f"{', '.join(names)}", nxt)
            if nxt == name:
                raise src.error(f"{key}.hands_over_to", "a phase cannot hand over to itself")
        drafts.append(PhaseDraft(name, md, np.vstack([G0, Ge]), np.concatenate([h0, he]),
                                 (Gt[:, :n], ht), V.table(src, f"{key}.cost", ph["cost"]),
                                 stop, nxt, _synthesis(src, f"{key}.synthesis",
                                                       ph.get("synthesis"), n, len(inputs),
                                                       params)))
    _check_chain(src, drafts)
    return drafts, symbolic


def _check_chain(src, drafts):
    nxt = {d.name: d.hands_over_to for d in drafts}
    for d in drafts:
        seen, cur = [d.name], d.hands_over_to
        while cur is not None:
            if cur in seen:
                raise src.error(f"phases.{d.name}.hands_over_to", "hand-overs form a cycle: "
                                + " -> ".join(seen + [cur]))
            seen.append(cur)
            cur = nxt[cur]


def read_cost(src, key, tbl, states, inputs, target, params):
    """``[phases.NAME.cost]`` -> (Q, R, P, x_ref, u_ref).

    ``x_ref`` defaults to the Chebyshev centre of ``target`` (the phase's
    compiled target), ``u_ref`` to zero; ``P`` defaults to ``Q``.
    """
    V.check_keys(src, key, tbl, _COST_KEYS, required=("Q", "R"))
    Q = V.weight_matrix(src, f"{key}.Q", tbl["Q"], states, params)
    R = V.weight_matrix(src, f"{key}.R", tbl["R"], inputs, params, definite=True)
    P = V.weight_matrix(src, f"{key}.P", tbl["P"], states, params) if "P" in tbl else Q.copy()
    if "x_ref" in tbl:
        x_ref = V.vector(src, f"{key}.x_ref", tbl["x_ref"], len(states), params)
    else:
        x_ref, _ = chebyshev(target)
    u_ref = V.vector(src, f"{key}.u_ref", tbl["u_ref"], len(inputs), params) \
        if "u_ref" in tbl else np.zeros(len(inputs))
    return Q, R, P, x_ref, u_ref
