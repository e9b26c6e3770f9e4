"""Compiling ``[uncertainty]`` and ``[phases.NAME.uncertainty]`` (docs/spec.md).

A table names parameter intervals (expressions evaluated with the nominal parameters)
and an additive disturbance box per state.  The vertex models recompile every mode's
A, B, f with the named parameters at a vertex and every other parameter re-derived from
them in ``[parameters]`` order; the gap bound is :mod:`pwactl.uncertainty`'s.  Uncertain
parameters may enter the dynamics only: one that reaches a mode's domain or the sample
time (directly or through a derived parameter) is refused.
"""

from __future__ import annotations

import ast
import dataclasses

import numpy as np

from pwactl.model import zoh_discretize
from pwactl.uncertainty import MAX_PARAMETERS, GapModel, compile_uncertainty

from .expressions import ExpressionError, parse_expression
from . import values as V

__all__ = ["UNCERTAINTY_KEYS", "resolve_uncertainty"]

UNCERTAINTY_KEYS = ("parameters", "disturbance")


def _names_in(value):
    """Every name an expression value (or nested list of them) refers to."""
    if isinstance(value, list):
        return set().union(*[_names_in(v) for v in value]) if value else set()
    if not isinstance(value, str):
        return set()
    try:
        node = parse_expression(value)
    except ExpressionError:
        return set()
    return {nd.id for nd in ast.walk(node) if isinstance(nd, ast.Name)}


def _dependents(data, roots):
    """The parameters that are ``roots`` or derived (transitively) from them."""
    out = set(roots)
    for name, value in (data.get("parameters") or {}).items():
        if name not in out and _names_in(value) & out:
            out.add(name)
    return out


def _read_table(src, key, tbl, states, params):
    """One uncertainty table -> (intervals {name: (lo, hi)}, d_lo, d_hi)."""
    tbl = V.table(src, key, tbl)
    V.check_keys(src, key, tbl, UNCERTAINTY_KEYS)
    n = len(states)
    intervals = {}
    ptbl = V.table(src, f"{key}.parameters", tbl.get("parameters"), optional=True)
    if len(ptbl) > MAX_PARAMETERS:
        raise src.error(f"{key}.parameters", f"expected at most {MAX_PARAMETERS} uncertain "
                        f"parameters (2^p vertex models per mode), got {len(ptbl)}")
    for name, lohi in ptbl.items():
        kk = f"{key}.parameters.{name}"
        if name not in params:
            raise src.error(kk, f"unknown parameter {name!r}; parameters are "
                            f"{', '.join(params) or '(none)'}")
        lo, hi = _interval(src, kk, lohi, params)
        nominal = params[name]
        if not lo <= nominal <= hi:
            raise src.error(kk, f"expected lower <= nominal <= upper; got [{lo:g}, {hi:g}] "
                            f"around the nominal {name} = {nominal:g}")
        if lo == hi:
            raise src.error(kk, f"the interval [{lo:g}, {hi:g}] is a single value; drop the "
                            "entry to keep the parameter nominal")
        intervals[name] = (lo, hi)
    d_lo, d_hi = np.zeros(n), np.zeros(n)
    dtbl = V.table(src, f"{key}.disturbance", tbl.get("disturbance"), optional=True)
    for name, lohi in dtbl.items():
        kk = f"{key}.disturbance.{name}"
        if name not in states:
            raise src.error(kk, f"unknown state {name!r}; states are {', '.join(states)}")
        lo, hi = _interval(src, kk, lohi, params)
        if not lo <= 0.0 <= hi:
            raise src.error(kk, f"expected lower <= 0 <= upper (a disturbance box around zero, "
                            f"state units), got [{lo:g}, {hi:g}]")
        j = states.index(name)
        d_lo[j], d_hi[j] = lo, hi
    return intervals, d_lo, d_hi


def _interval(src, key, lohi, params):
    if not isinstance(lohi, list) or len(lohi) != 2:
        raise src.error(key, f"expected [lower, upper], got {V.describe(lohi)}")
    lo = V.number(src, f"{key}[0]", lohi[0], params)
    hi = V.number(src, f"{key}[1]", lohi[1], params)
    if lo > hi:
        raise src.error(key, f"lower bound {lo:g} exceeds upper bound {hi:g}")
    return lo, hi


def _check_certain_parts(src, key, data, names):
    """Refuse an uncertain parameter that reaches a domain or the sample time; return
    per mode whether it reaches the mode's A, B or f."""
    touched = {}
    for name in names:
        dep = _dependents(data, {name})
        kk = f"{key}.parameters.{name}"
        st = (data.get("system") or {}).get("sample_time")
        if _names_in(st) & dep:
            raise src.error(kk, f"{name} enters system.sample_time; the sample time cannot be "
                            "uncertain")
        for mname, md in data["modes"].items():
            dom = md.get("domain")
            texts = [dom] if isinstance(dom, str) else (dom or [])
            for k, text in enumerate(texts):
                hit = _names_in(text) & dep
                if hit:
                    via = "" if name in hit else f" (through {', '.join(sorted(hit))})"
                    raise src.error(kk, f"{name} enters modes.{mname}.domain[{k}]{via}; a "
                                    "parameter of a mode's domain cannot be uncertain (the "
                                    "band where the mode is ambiguous is not modelled; "
                                    "docs/spec.md, [uncertainty])")
            if any(_names_in(md.get(part)) & dep for part in ("A", "B", "f")):
                touched.setdefault(mname, set()).add(name)
        if not any(name in v for v in touched.values()):
            raise src.error(kk, f"{name} enters no mode's A, B or f; uncertain parameters "
                            "perturb the dynamics only (targets, constraints and costs stay "
                            "nominal)")
    return touched


def _parameters_at(src, data, overrides):
    """``[parameters]`` re-evaluated with ``overrides`` fixed (the others re-derived)."""
    params = {}
    for name, value in (data.get("parameters") or {}).items():
        params[name] = float(overrides[name]) if name in overrides else \
            V.number(src, f"parameters.{name}", value, params)
    return params


def _dynamics_at(src, data, states, inputs, Ts, disc):
    n, m = len(states), len(inputs)

    def at(values):
        params = _parameters_at(src, data, values)
        out = []
        for name, md in data["modes"].items():
            key = f"modes.{name}"
            A = V.matrix(src, f"{key}.A", md["A"], (n, n), params)
            B = V.matrix(src, f"{key}.B", md["B"], (n, m), params)
            f = V.vector(src, f"{key}.f", md["f"], n, params) if "f" in md else np.zeros(n)
            out.append(zoh_discretize(A, B, f, Ts) if disc == "zoh" else (A, B, f))
        return out

    return at


def resolve_uncertainty(src, data, phases, modes, states, inputs, Ts, disc, params):
    """Attach each phase's :class:`~pwactl.model.Uncertainty` (None when nominal).

    A phase's own ``[phases.NAME.uncertainty]`` replaces the global ``[uncertainty]``
    whole (an empty table makes the phase nominal).
    """
    tables = {}
    if "uncertainty" in data:
        tables[None] = ("uncertainty", data["uncertainty"])
    out = []
    models = {}
    for ph in phases:
        own = data["phases"][ph.name].get("uncertainty")
        key, tbl = (f"phases.{ph.name}.uncertainty", own) if own is not None \
            else tables.get(None, (None, None))
        if tbl is None:
            out.append(ph)
            continue
        intervals, d_lo, d_hi = _read_table(src, key, tbl, states, params)
        if not intervals and not np.any(d_lo) and not np.any(d_hi):
            out.append(ph)
            continue
        model = None
        if intervals:
            touched = _check_certain_parts(src, key, data, list(intervals))
            box = tuple(intervals.items())
            model = models.get(box)
            if model is None:
                names = list(intervals)
                model = GapModel(names, [intervals[k][0] for k in names],
                                 [intervals[k][1] for k in names],
                                 _dynamics_at(src, data, states, inputs, Ts, disc),
                                 [md.name in touched for md in modes],
                                 [(md.A, md.B, md.f) for md in modes],
                                 exact_if_multilinear=(disc == "discrete"))
                models[box] = model
        unc = compile_uncertainty(model, ph, modes, intervals, d_lo, d_hi)
        out.append(dataclasses.replace(ph, uncertainty=unc))
    return tuple(out)
