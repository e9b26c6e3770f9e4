"""The TOML spec language: reading, the safe expression language, validation.

:func:`load_spec` is the entry point (re-exported as :func:`pwactl.load_spec`);
the language is documented in ``docs/spec.md``.
"""

from __future__ import annotations

from pathlib import Path

from pwactl.model import Problem

from .source import SpecSource
from .phases import read_phases, split_rows
from .simulation import read_simulation
from .delay import MAX_INPUT_DELAY, apply_input_delay
from .uncertainty import resolve_uncertainty
from .system import global_constraints, modes as read_modes, parameters, system
from .validation import build_phase, check_constraint_set, check_covers, check_modes
from . import values as V

__all__ = ["load_spec", "SpecSource"]

_TOP_KEYS = ("name", "description", "parameters", "system", "modes", "constraints", "phases",
             "simulation", "uncertainty")


def load_spec(path, *, parameter_values=None, input_delay=None):
    """Read, validate and compile the spec at ``path``.

    Parameters
    ----------
    path : str or pathlib.Path
    parameter_values : dict of str to float, optional
        Numbers that replace these entries of ``[parameters]`` (a sweep's perturbed plant;
        parameters derived from them follow).  Each must be a parameter of the spec.
    input_delay : int, optional
        Replaces ``[system] input_delay`` (0: the delay-free plant of a delay-aware spec).

    Returns
    -------
    pwactl.model.Problem
        Discrete modes (exact ZOH when ``discretization = "zoh"``), domains,
        per-phase joint constraint polytopes, targets (intersected with the
        phase's state constraints), costs, stop rules, each phase's uncertain
        plant (``Phase.uncertainty``) and the simulation; with an input delay,
        the augmented problem (:mod:`pwactl.spec.delay`).

    Raises
    ------
    pwactl.errors.SpecError
        For any invalid input: names the file, the TOML key path and, when
        found, the line; says what was expected and what was found.
    """
    src = SpecSource(path)
    data = src.data
    V.check_keys(src, "", data, _TOP_KEYS, required=("system", "modes", "phases"))
    if parameter_values:  # on the parsed tables: any TOML layout of [parameters] works
        table = V.table(src, "parameters", data.get("parameters"), optional=True)
        for k in parameter_values:
            if k not in table:
                raise src.error("parameters", f"no parameter {k!r} to replace")
        data["parameters"] = {**table, **{k: float(v) for k, v in parameter_values.items()}}
    if input_delay is not None:
        data["system"] = {**V.table(src, "system", data["system"]),
                          "input_delay": int(input_delay)}
    name = V.string(src, "name", data["name"]) if "name" in data else Path(path).stem
    description = V.string(src, "description", data["description"]) \
        if "description" in data else ""
    params = parameters(src, data)
    states, inputs, units, Ts, disc = system(src, data, params)
    n = len(states)
    modes = read_modes(src, data, states, inputs, Ts, disc, params)
    G0, h0 = global_constraints(src, data, states, inputs, params)
    joint0, X0, U0 = split_rows(G0, h0, n)
    check_constraint_set(src, "constraints", joint0, X0, states, inputs)
    check_modes(src, modes, X0, states)
    simulation = read_simulation(src, data, states, inputs, modes, params)
    if simulation is not None and simulation.lq_Q is not None and disc == "discrete":
        raise src.error("simulation.lq", "the back-up LQ tracks an acceleration of the "
                        "continuous model, and a \"discrete\" spec has none; remove "
                        "[simulation.lq] (or give the modes as a \"zoh\" spec)")
    if simulation is not None and not X0.contains_point(simulation.x0):
        raise src.error("simulation.initial_state", "the initial state "
                        f"{[round(float(v), 6) for v in simulation.x0]} violates the state "
                        "constraints")
    if simulation is not None and simulation.u0 is not None and U0.n_rows \
            and not U0.contains_point(simulation.u0):
        raise src.error("simulation.initial_state.u0", "the input held before t = 0 "
                        f"{[round(float(v), 6) for v in simulation.u0]} violates the input "
                        "constraints")
    drafts, symbolic = read_phases(src, data, states, inputs, [m.name for m in modes], G0, h0,
                                   params)
    phases = tuple(build_phase(src, d, modes, states, inputs, params) for d in drafts)
    phases = check_covers(src, phases, symbolic,
                          simulation.x0 if simulation is not None else None, states)
    phases = resolve_uncertainty(src, data, phases, modes, states, inputs, Ts, disc, params)
    delay = V.integer(src, "system.input_delay", data["system"]["input_delay"], 0,
                      MAX_INPUT_DELAY) if "input_delay" in data["system"] else 0
    if delay:
        modes, phases, states, units, simulation = apply_input_delay(
            src, delay, modes, phases, states, units, inputs, params, simulation,
            split_rows(G0, h0, n)[2])
    return Problem(name=name, states=states, inputs=inputs, units=units, Ts=Ts, modes=modes,
                   phases=phases, parameters=params, simulation=simulation,
                   spec_text=src.text, spec_hash=src.hash, source=str(path),
                   discretization=disc, description=description, input_delay=delay)
