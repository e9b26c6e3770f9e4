"""Compiling ``[simulation]``: initial state (given or quasi-steady), setpoints, LQ back-up,
``[simulation.options]`` (``figure``, ``metrics``, ``tip_in`` checked; the rest numbers) and
``[simulation.sweep]`` (the robustness cases of ``pwactl simulate --sweep``/``--sweep-grid``,
compiled into ``options["sweep"]`` so that it is stored with the result's options).

A *quasi-steady* initial state is found by one small linear solve: some
states/inputs are fixed to values, and for each listed linear expression
``c . x`` of the states its rate of change under the named mode is zero
(continuous model: ``c (Ac x + Bc u + fc) = 0``; discrete-only model:
``c ((A - I) x + B u + f) = 0``).  The remaining unknowns must be exactly
determined.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.tolerances import CONTAIN_TOL
from pwactl.model import Simulation

from .expressions import ExpressionError, affine_form
from . import values as V

__all__ = ["read_simulation", "quasi_steady", "FIGURE_LAYOUTS", "METRIC_SETS", "SWEEP_DEFAULTS",
           "GRID_DEFAULTS"]

_SIM_KEYS = ("duration", "initial_state", "setpoints", "lq", "options", "sweep")
_LQ_KEYS = ("Q", "R", "Qi", "mode")


def quasi_steady(mode, fixed, steady_rows, n, m):
    """Solve for the state and input of a quasi-steady condition.

    Parameters
    ----------
    mode : pwactl.model.Mode
    fixed : dict
        joint index (0..n+m-1) -> value.
    steady_rows : list of numpy.ndarray
        Coefficient vectors ``c`` (length n) whose rate ``c . dx`` is zero.
    n, m : int

    Returns
    -------
    z : numpy.ndarray, shape (n + m,)
        ``(x, u)``.

    Raises
    ------
    ValueError
        When the equations do not determine the unknowns uniquely.
    """
    if mode.Ac is not None:
        A, B, f = mode.Ac, mode.Bc, mode.fc
    else:
        A, B, f = mode.A - np.eye(n), mode.B, mode.f
    M = np.array([np.concatenate([c @ A, c @ B]) for c in steady_rows]).reshape(-1, n + m)
    rhs = np.array([-(c @ f) for c in steady_rows])
    free = [j for j in range(n + m) if j not in fixed]
    zf = np.zeros(n + m)
    for j, v in fixed.items():
        zf[j] = v
    rhs = rhs - M @ zf
    Mf = M[:, free]
    if Mf.shape[0] != Mf.shape[1]:
        raise ValueError(f"{len(free)} unknowns but {Mf.shape[0]} steady equations")
    if np.linalg.matrix_rank(Mf) < len(free):
        raise ValueError(f"the steady equations are singular (rank "
                         f"{np.linalg.matrix_rank(Mf)} < {len(free)} unknowns)")
    zf[free] = np.linalg.solve(Mf, rhs)
    return zf


def _initial_state(src, key, tbl, states, inputs, modes, params):
    n, m = len(states), len(inputs)
    joint = list(states) + list(inputs)
    V.table(src, key, tbl)
    kind = tbl.get("kind")
    if kind == "given":
        V.check_keys(src, key, tbl, ("kind", "x0", "u0", "label"), required=("x0",))
        x0 = _named_vector(src, f"{key}.x0", tbl["x0"], states, params)
        u0 = _named_vector(src, f"{key}.u0", tbl["u0"], inputs, params) if "u0" in tbl \
            else None
        return x0, u0, tbl.get("label", "given"), None
    if kind != "quasi_steady":
        raise src.error(f"{key}.kind", f"expected \"given\" or \"quasi_steady\", got "
                        f"{V.describe(kind) if kind is not None else 'nothing'}")
    V.check_keys(src, key, tbl, ("kind", "label", "mode", "fix", "steady"),
                 required=("mode", "fix", "steady"))
    names = [md.name for md in modes]
    mname = V.string(src, f"{key}.mode", tbl["mode"])
    if mname not in names:
        raise src.error(f"{key}.mode", f"unknown mode {mname!r}; modes are {', '.join(names)}",
                        mname)
    mode = modes[names.index(mname)]
    fix = V.table(src, f"{key}.fix", tbl["fix"])
    fixed = {}
    for name, v in fix.items():
        if name not in joint:
            raise src.error(f"{key}.fix.{name}", f"unknown state or input {name!r}; states are "
                            f"{', '.join(states)}; inputs are {', '.join(inputs)}")
        fixed[joint.index(name)] = V.number(src, f"{key}.fix.{name}", v, params)
    steady = tbl["steady"]
    if not isinstance(steady, list):
        raise src.error(f"{key}.steady", f"expected a list of linear expressions over the "
                        f"states, got {V.describe(steady)}")
    rows = []
    for k, e in enumerate(steady):
        kk = f"{key}.steady[{k}]"
        try:
            c, _ = affine_form(V.string(src, kk, e), joint, params,
                               None)
        except ExpressionError as exc:
            raise src.error(kk, str(exc), e) from None
        if np.any(c[n:]) or not np.any(c[:n]):
            raise src.error(kk, f"expected a linear expression over the states "
                            f"({', '.join(states)}) whose rate is zero, got {e!r}", e)
        rows.append(c[:n])
    try:
        z = quasi_steady(mode, fixed, rows, n, m)
    except ValueError as exc:
        raise src.error(key, f"quasi-steady condition: {exc}; free are "
                        f"{', '.join(joint[j] for j in range(n + m) if j not in fixed)}") \
            from None
    x0, u0 = z[:n], z[n:]
    if not mode.domain.contains_point(x0, CONTAIN_TOL):
        raise src.error(key, f"the quasi-steady state x0 = {_fmt(x0)} is outside mode "
                        f"{mname!r}'s domain")
    return x0, u0, tbl.get("label", "quasi_steady"), mname


def _named_vector(src, key, value, names, params):
    if isinstance(value, dict):
        for k in value:
            if k not in names:
                raise src.error(f"{key}.{k}", f"unknown name {k!r}; expected {', '.join(names)}")
        missing = [k for k in names if k not in value]
        if missing:
            raise src.error(key, f"missing {', '.join(missing)}")
        return np.array([V.number(src, f"{key}.{k}", value[k], params) for k in names])
    return V.vector(src, key, value, len(names), params)


def _fmt(v):
    return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"


def _options(src, key, value, params):
    if isinstance(value, dict):
        return {k: _options(src, f"{key}.{k}", v, params) for k, v in value.items()}
    if isinstance(value, bool):
        return value
    if isinstance(value, list):
        return [_options(src, f"{key}[{k}]", v, params) for k, v in enumerate(value)]
    return V.number(src, key, value, params)


#: ``[simulation.options] figure``: what ``pwactl simulate --plot`` draws.
FIGURE_LAYOUTS = ("states", "tip_in")
#: ``[simulation.options] metrics``: which figures of merit are computed.
METRIC_SETS = ("basic", "tip_in")
_TIP_IN_STATES = ("motor_speed", "load_speed", "displacement", "engine_torque")
_TIP_IN_NUMBERS = ("gap", "gear_ratio", "load_inertia", "load_damping", "load_torque")
_TIP_IN_KEYS = _TIP_IN_STATES + _TIP_IN_NUMBERS + ("contact_mode",)
_TIP_IN_REQUIRED = ("motor_speed", "load_speed", "displacement", "gap", "gear_ratio",
                    "contact_mode", "load_inertia", "load_damping")


def _state_name(src, key, value, states):
    name = V.string(src, key, value)
    if name not in states:
        raise src.error(key, f"unknown state {name!r}; states are {', '.join(states)}", name)
    return name


def _choice(src, key, value, allowed):
    v = V.string(src, key, value)
    if v not in allowed:
        raise src.error(key, f"expected one of {', '.join(map(repr, allowed))}, got {v!r}", v)
    return v


def _tip_in(src, key, value, states, modes, params):
    """``[simulation.options.tip_in]``: which states and parameters the tip-in layout reads."""
    tbl = V.table(src, key, value)
    V.check_keys(src, key, tbl, _TIP_IN_KEYS, required=_TIP_IN_REQUIRED)
    out = {k: _state_name(src, f"{key}.{k}", tbl[k], states) for k in _TIP_IN_STATES if k in tbl}
    out.update({k: V.number(src, f"{key}.{k}", tbl[k], params)
                for k in _TIP_IN_NUMBERS if k in tbl})
    out.setdefault("load_torque", 0.0)
    names = [md.name for md in modes]
    mode = V.string(src, f"{key}.contact_mode", tbl["contact_mode"])
    if mode not in names:
        raise src.error(f"{key}.contact_mode", f"unknown mode {mode!r}; modes are "
                        f"{', '.join(names)}", mode)
    out["contact_mode"] = mode
    return out


def _simulation_options(src, key, tbl, states, modes, params):
    """``[simulation.options]``: the documented keys checked, the rest numbers (free-form)."""
    out = {}
    for k, v in tbl.items():
        kk = f"{key}.{k}"
        if k == "figure":
            out[k] = _choice(src, kk, v, FIGURE_LAYOUTS)
        elif k == "metrics":
            out[k] = _choice(src, kk, v, METRIC_SETS)
        elif k == "tip_in":
            out[k] = _tip_in(src, kk, v, states, modes, params)
        elif k == "sweep":  # the compiled [simulation.sweep] goes under this key
            raise src.error(kk, "reserved: write the sweep as the table [simulation.sweep]")
        elif k == "acceleration_state" and isinstance(v, str) and v in states:
            out[k] = states.index(v)
        elif k == "acceleration_state" and not isinstance(v, str):
            out[k] = V.integer(src, kk, v, 0, len(states) - 1)
        elif k == "input_delay":
            from .delay import MAX_INPUT_DELAY

            out[k] = V.integer(src, kk, v, 0, MAX_INPUT_DELAY)
        else:
            out[k] = _options(src, kk, v, params)
    for k in ("figure", "metrics"):
        if out.get(k) == "tip_in" and "tip_in" not in out:
            raise src.error(f"{key}.{k}", f"{k} = \"tip_in\" needs the table "
                            f"[{key}.tip_in] (motor_speed, load_speed, displacement, gap, "
                            "gear_ratio, contact_mode, load_inertia, load_damping)")
    return out


#: ``[simulation.sweep]`` defaults (docs/spec.md): no parameter cases, one delayed case.
SWEEP_DEFAULTS = {"parameters": [], "relative": 0.2, "input_delay": 1, "factors": {}}
#: ``[simulation.sweep.grid]`` defaults: the first two ``parameters``, +-30 %, 7 x 7 points.
GRID_DEFAULTS = {"relative": 0.3, "points": 7}
_SWEEP_KEYS = ("parameters", "relative", "input_delay", "factors", "grid")
_GRID_KEYS = ("parameters", "relative", "points")


def _relative(src, key, value, params):
    rel = V.number(src, key, value, params)
    if not 0 < rel < 1:
        raise src.error(key, f"expected a relative perturbation in (0, 1), got {rel:g}")
    return rel


def _sweep(src, key, value, params):
    """``[simulation.sweep]`` -> a JSON-ready dict (see :data:`SWEEP_DEFAULTS`).

    ``parameters`` each give two cases (x (1 -+ relative)); ``factors`` name -> list gives
    one case per factor; ``input_delay`` > 0 one delayed case; ``grid`` the two parameters
    of ``--sweep-grid`` (default: the first two ``parameters``), its range and points.
    """
    tbl = V.table(src, key, value)
    V.check_keys(src, key, tbl, _SWEEP_KEYS)
    known = sorted(params)
    out = {k: (list(v) if isinstance(v, list) else dict(v) if isinstance(v, dict) else v)
           for k, v in SWEEP_DEFAULTS.items()}
    if "parameters" in tbl:
        out["parameters"] = list(V.name_list(src, f"{key}.parameters", tbl["parameters"], known,
                                             "parameter"))
    if "relative" in tbl:
        out["relative"] = _relative(src, f"{key}.relative", tbl["relative"], params)
    if "input_delay" in tbl:
        out["input_delay"] = V.integer(src, f"{key}.input_delay", tbl["input_delay"])
    fac = V.table(src, f"{key}.factors", tbl.get("factors"), optional=True)
    for name, lst in fac.items():
        kk = f"{key}.factors.{name}"
        if name not in params:
            raise src.error(kk, f"unknown parameter {name!r}; parameters are {', '.join(known)}")
        if not isinstance(lst, list) or not lst:
            raise src.error(kk, f"expected a non-empty list of factors, got {V.describe(lst)}")
        out["factors"][name] = [V.number(src, f"{kk}[{j}]", f, params) for j, f in enumerate(lst)]
    grid = V.table(src, f"{key}.grid", tbl.get("grid"), optional=True)
    V.check_keys(src, f"{key}.grid", grid, _GRID_KEYS)
    if "parameters" in grid:
        names = list(V.name_list(src, f"{key}.grid.parameters", grid["parameters"], known,
                                 "parameter"))
        if len(names) != 2:
            raise src.error(f"{key}.grid.parameters", f"expected two parameter names (the "
                            f"grid's axes), got {len(names)}")
    elif len(out["parameters"]) >= 2:
        names = out["parameters"][:2]
    elif grid:
        raise src.error(f"{key}.grid", "missing required key 'parameters' (two parameter "
                        f"names; the default, the first two of {key}.parameters, needs two "
                        "there)")
    else:
        names = None  # no grid: --sweep-grid says so
    out["grid"] = None
    if names is not None:
        out["grid"] = {"parameters": names, **GRID_DEFAULTS}
        if "relative" in grid:
            out["grid"]["relative"] = _relative(src, f"{key}.grid.relative", grid["relative"],
                                                params)
        if "points" in grid:
            out["grid"]["points"] = V.integer(src, f"{key}.grid.points", grid["points"],
                                              minimum=2)
    return out


def read_simulation(src, data, states, inputs, modes, params):
    """``[simulation]`` -> :class:`~pwactl.model.Simulation` or None when absent."""
    if "simulation" not in data:
        return None
    key = "simulation"
    tbl = V.table(src, key, data["simulation"])
    V.check_keys(src, key, tbl, _SIM_KEYS, required=("duration", "initial_state"))
    t_end = V.number(src, f"{key}.duration", tbl["duration"], params)
    if not t_end > 0:
        raise src.error(f"{key}.duration", f"expected a duration > 0 s, got {t_end:g}")
    x0, u0, label, qs_mode = _initial_state(src, f"{key}.initial_state", tbl["initial_state"],
                                            states, inputs, modes, params)
    sp = V.table(src, f"{key}.setpoints", tbl.get("setpoints"), optional=True)
    setpoints = {k: V.number(src, f"{key}.setpoints.{k}", v, params) for k, v in sp.items()}
    lq_Q = lq_R = lq_Qi = lq_mode = None
    if "lq" in tbl:
        lq = V.table(src, f"{key}.lq", tbl["lq"])
        V.check_keys(src, f"{key}.lq", lq, _LQ_KEYS, required=("Q", "R"))
        lq_Q = V.weight_matrix(src, f"{key}.lq.Q", lq["Q"], states, params)
        lq_R = V.weight_matrix(src, f"{key}.lq.R", lq["R"], inputs, params, definite=True)
        if "Qi" in lq:
            lq_Qi = V.number(src, f"{key}.lq.Qi", lq["Qi"], params)
            if lq_Qi < 0:
                raise src.error(f"{key}.lq.Qi", f"expected a weight >= 0, got {lq_Qi:g}")
        if "mode" in lq:
            names = [md.name for md in modes]
            lq_mode = V.string(src, f"{key}.lq.mode", lq["mode"])
            if lq_mode not in names:
                raise src.error(f"{key}.lq.mode", f"unknown mode {lq_mode!r}; modes are "
                                f"{', '.join(names)}", lq_mode)
    opts = _simulation_options(src, f"{key}.options",
                               V.table(src, f"{key}.options", tbl.get("options"), optional=True),
                               states, modes, params)
    if "sweep" in tbl:
        opts["sweep"] = _sweep(src, f"{key}.sweep", tbl["sweep"], params)
    return Simulation(x0=x0, t_end=t_end, setpoints=setpoints, lq_Q=lq_Q, lq_R=lq_R,
                      lq_Qi=lq_Qi, options=opts, u0=u0, initial_condition=label,
                      initial_mode=qs_mode, lq_mode=lq_mode)
