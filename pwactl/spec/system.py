"""Compiling ``[parameters]``, ``[system]``, ``[modes.*]`` and ``[constraints]``.

Each function reads one section of the parsed TOML and returns plain
numpy data or :class:`~pwactl.model.Mode` objects; errors carry the key path.
"""

from __future__ import annotations

import re

import numpy as np

from pwactl.geometry import Polytope
from pwactl.model import Mode, zoh_discretize

from .expressions import CONSTANTS, FUNCTIONS
from .inequalities import inequality_rows
from . import values as V

__all__ = ["parameters", "system", "modes", "global_constraints", "rows_of"]

_IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_MODE_NAME = re.compile(r"^[A-Za-z0-9_+-]+$")
_RESERVED = set(FUNCTIONS) | set(CONSTANTS)


def parameters(src, data):
    """``[parameters]``: name -> number or expression of earlier parameters."""
    tbl = V.table(src, "parameters", data.get("parameters"), optional=True)
    params = {}
    for name, value in tbl.items():
        key = f"parameters.{name}"
        if not _IDENT.match(name) or name in _RESERVED:
            raise src.error(key, f"invalid parameter name {name!r}: expected an identifier "
                            f"(letters, digits, _) other than {', '.join(sorted(_RESERVED))}")
        params[name] = V.number(src, key, value, params)
    return params


def _variables(src, key, value, taken):
    if not isinstance(value, list):
        raise src.error(key, f"expected a list of names (or {{name, unit}} tables), "
                        f"got {V.describe(value)}")
    names, units = [], {}
    for k, item in enumerate(value):
        kk = f"{key}[{k}]"
        if isinstance(item, dict):
            V.check_keys(src, kk, item, ("name", "unit"), required=("name",))
            name = V.string(src, f"{kk}.name", item["name"])
            if "unit" in item:
                units[name] = V.string(src, f"{kk}.unit", item["unit"])
        elif isinstance(item, str):
            name = item
        else:
            raise src.error(kk, f"expected a name or a {{name, unit}} table, got "
                            f"{V.describe(item)}")
        if not _IDENT.match(name) or name in _RESERVED:
            raise src.error(kk, f"invalid name {name!r}: expected an identifier other than "
                            f"{', '.join(sorted(_RESERVED))}", name)
        if name in taken or name in names:
            raise src.error(kk, f"name {name!r} is already used (by a parameter, state or "
                            "input)", name)
        names.append(name)
    return tuple(names), units


def system(src, data, params):
    """``[system]``: states, inputs, sample time, discretization.

    Returns
    -------
    states, inputs : tuple of str
    units : dict
    Ts : float
    discretization : {"zoh", "discrete"}
    """
    tbl = V.table(src, "system", data.get("system"))
    V.check_keys(src, "system", tbl, ("states", "inputs", "sample_time", "discretization",
                                      "input_delay"),
                 required=("states", "inputs", "sample_time", "discretization"))
    states, su = _variables(src, "system.states", tbl["states"], set(params))
    inputs, iu = _variables(src, "system.inputs", tbl["inputs"], set(params) | set(states))
    if not states:
        raise src.error("system.states", "expected at least one state")
    if not inputs:
        raise src.error("system.inputs", "expected at least one input")
    Ts = V.number(src, "system.sample_time", tbl["sample_time"], params)
    if not Ts > 0:
        raise src.error("system.sample_time", f"expected a sample time > 0, got {Ts:g}")
    disc = tbl["discretization"]
    if disc not in ("zoh", "discrete"):
        raise src.error("system.discretization", f"expected \"zoh\" or \"discrete\", got "
                        f"{V.describe(disc)}")
    return states, inputs, {**su, **iu}, Ts, disc


def rows_of(src, key, texts, variables, params, allowed=None, why=""):
    """Parse a list of inequality strings at ``key`` into ``(G, h)`` over ``variables``.

    ``allowed`` (a subset of ``variables``) restricts which may appear; the
    others are refused with the reason ``why``.
    """
    if texts is None:
        return np.zeros((0, len(variables))), np.zeros(0)
    if isinstance(texts, str):
        texts = [texts]
    if not isinstance(texts, list):
        raise src.error(key, f"expected a list of inequality strings, got {V.describe(texts)}")
    names = list(allowed) if allowed is not None else list(variables)

    def fail(k, msg):
        hint = texts[k] if isinstance(texts[k], str) else None
        raise src.error(f"{key}[{k}]", msg, hint)

    forbidden = {v: why for v in variables if v not in names}
    G, h = inequality_rows(texts, names, params, fail, forbidden)
    if allowed is None:
        return G, h
    full = np.zeros((G.shape[0], len(variables)))
    for j, name in enumerate(names):
        full[:, list(variables).index(name)] = G[:, j]
    return full, h


def modes(src, data, states, inputs, Ts, disc, params):
    """``[modes.NAME]``: A, B, f and domain of each mode, in file order."""
    tbl = V.table(src, "modes", data.get("modes"))
    if not tbl:
        raise src.error("modes", "expected at least one mode")
    n, m = len(states), len(inputs)
    out = []
    for name, md in tbl.items():
        key = f"modes.{name}"
        if not _MODE_NAME.match(name):
            raise src.error(key, f"invalid mode name {name!r}: letters, digits, _ + - only")
        md = V.table(src, key, md)
        V.check_keys(src, key, md, ("A", "B", "f", "domain"), required=("A", "B"))
        A = V.matrix(src, f"{key}.A", md["A"], (n, n), params)
        B = V.matrix(src, f"{key}.B", md["B"], (n, m), params)
        f = V.vector(src, f"{key}.f", md["f"], n, params) if "f" in md else np.zeros(n)
        G, h = rows_of(src, f"{key}.domain", md.get("domain"), list(states) + list(inputs),
                       params, allowed=states,
                       why="an input; a mode's domain may only involve states")
        domain = Polytope(G[:, :n], h)
        if disc == "zoh":
            Ad, Bd, fd = zoh_discretize(A, B, f, Ts)
            out.append(Mode(name, Ad, Bd, fd, domain, Ac=A, Bc=B, fc=f))
        else:
            out.append(Mode(name, A, B, f, domain))
    return tuple(out)


def global_constraints(src, data, states, inputs, params):
    """``[constraints]``: state bounds, input bounds, mixed inequalities.

    Returns
    -------
    G, h : numpy.ndarray
        Rows over the joint vector ``(x, u)``; ``G`` has ``n + m`` columns.
    """
    tbl = V.table(src, "constraints", data.get("constraints"), optional=True)
    V.check_keys(src, "constraints", tbl, ("states", "inputs", "mixed"))
    n, m = len(states), len(inputs)
    joint = list(states) + list(inputs)
    G, h = [], []
    for part, names, offset in (("states", states, 0), ("inputs", inputs, n)):
        key = f"constraints.{part}"
        bounds = V.table(src, key, tbl.get(part), optional=True)
        for name, lohi in bounds.items():
            kk = f"{key}.{name}"
            if name not in names:
                raise src.error(kk, f"unknown {part[:-1]} {name!r}; {part} are "
                                f"{', '.join(names)}")
            if not isinstance(lohi, list) or len(lohi) != 2:
                raise src.error(kk, f"expected [lower, upper], got {V.describe(lohi)}")
            lo = V.number(src, f"{kk}[0]", lohi[0], params, finite=False)
            hi = V.number(src, f"{kk}[1]", lohi[1], params, finite=False)
            if lo > hi:
                raise src.error(kk, f"lower bound {lo:g} exceeds upper bound {hi:g}")
            j = offset + names.index(name)
            for sign, val in ((1.0, hi), (-1.0, lo)):
                if np.isfinite(val):
                    row = np.zeros(n + m)
                    row[j] = sign
                    G.append(row)
                    h.append(sign * val)
    Gm, hm = rows_of(src, "constraints.mixed", tbl.get("mixed"), joint, params)
    G = np.vstack([np.array(G).reshape(-1, n + m), Gm])
    h = np.concatenate([np.array(h, dtype=float), hm])
    return G, h
