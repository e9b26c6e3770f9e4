"""Robustness sweep (the paper's open question): the closed loop on perturbed plants.

Each case recompiles the *stored spec text* with parameter overrides (``k``, ``J_l``,
``alpha`` by ±20 %, the initial speed parameter) so the plant's continuous modes, domains
and quasi-steady initial state are those of the perturbed powertrain, while the
controller (LQ design, explicit laws, targets) stays the nominal one.  One case adds an
input delay of one sample.  Overrides replace the parameter's line in the spec's
``[parameters]`` table; a parameter not written there as ``name = value`` on one line
cannot be perturbed (reported as an error, not skipped silently).
"""

from __future__ import annotations

import os
import re
import tempfile

from pwactl.errors import SimulationError
from pwactl.geometry.tolerances import REL_TOL

from .run import simulate_problem

__all__ = ["default_cases", "perturbed_problem", "run_sweep"]

#: Relative perturbation of the plant parameters.
PERTURBATION = 0.2
#: Parameters perturbed by default (skipped when the spec has no such parameter).
PERTURBED_PARAMETERS = ("k", "J_l", "alpha")
#: Initial-speed parameter and the values swept (the spec's quasi-steady ``fix`` refers to it).
SPEED_PARAMETER = "omega_l0"
SPEED_FACTORS = (2.0 / 3.0, 4.0 / 3.0)


def _override_text(text, overrides, source):
    lines = text.splitlines(keepends=True)
    start = next((k for k, ln in enumerate(lines) if re.match(r"^\s*\[parameters\]\s*(#.*)?$", ln)),
                 None)
    if start is None:
        raise SimulationError(f"{source}: sweep: the stored spec has no [parameters] table to override")
    end = next((k for k in range(start + 1, len(lines)) if re.match(r"^\s*\[", lines[k])), len(lines))
    for name, value in overrides.items():
        pat = re.compile(rf"^\s*{re.escape(name)}\s*=")
        hits = [k for k in range(start + 1, end) if pat.match(lines[k])]
        if len(hits) != 1:
            raise SimulationError(f"{source}: sweep: parameters.{name}: expected one line "
                                  f"'{name} = ...' in [parameters] to override, found {len(hits)}")
        lines[hits[0]] = f"{name} = {float(value)!r}  # sweep override\n"
    return "".join(lines)


def perturbed_problem(problem, overrides):
    """The problem recompiled from its stored spec text with ``overrides`` (name -> value)."""
    if not overrides:
        return problem
    if not problem.spec_text:
        raise SimulationError(f"{problem.source}: sweep: the problem carries no spec text to recompile")
    from pwactl.spec import load_spec
    text = _override_text(problem.spec_text, overrides, problem.source)
    fd, tmp = tempfile.mkstemp(prefix=".pwactl-sweep-", suffix=".toml")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        pb = load_spec(tmp)
    finally:
        os.unlink(tmp)
    for name, v in overrides.items():
        if abs(pb.parameters[name] - float(v)) > REL_TOL * max(1.0, abs(float(v))):
            raise SimulationError(f"sweep: override of {name} did not take effect")
    return pb


def default_cases(problem):
    """``[(label, overrides, input_delay)]``: nominal, ±20 % on k/J_l/alpha, delay, speeds."""
    par = problem.parameters
    cases = [("nominal", {}, 0)]
    for name in PERTURBED_PARAMETERS:
        if name in par:
            for s in (-1, 1):
                f = 1 + s * PERTURBATION
                cases.append((f"{name} {'+' if s > 0 else '-'}{PERTURBATION:.0%}", {name: par[name] * f}, 0))
    cases.append(("input delay 1 sample", {}, 1))
    if SPEED_PARAMETER in par:
        for f in SPEED_FACTORS:
            v = par[SPEED_PARAMETER] * f
            cases.append((f"{SPEED_PARAMETER} = {v:g}", {SPEED_PARAMETER: v}, 0))
    return cases


def run_sweep(problem, controller, strategies=("supervisor",), cases=None, t_end=None, x0=None):
    """Run every case; returns a list of rows (dicts) for the table and the plot.

    ``success`` means the last phase's target was reached within the run.  ``x0``: the
    initial state of every case (default: each perturbed spec's own).
    """
    rows = []
    given = x0
    for label, overrides, delay in (default_cases(problem) if cases is None else cases):
        plant = perturbed_problem(problem, overrides)
        x0 = given if given is not None else (
            plant.simulation.x0 if plant.simulation is not None else None)
        for strat in strategies:
            res = simulate_problem(problem, controller, strategy=strat, x0=x0, t_end=t_end,
                                   input_delay=delay, plant_problem=plant, open_loop=False)
            m = res.metrics
            done = m["target_times"][res.scenario.phase_names[-1]]
            rows.append({"case": label if len(strategies) == 1 else f"{label} [{strat}]",
                         "strategy": strat, "overrides": dict(overrides), "input_delay": delay,
                         "success": done is not None, "traverse_time": done,
                         **{k: m.get(k) for k in ("contact_time", "jerk_at_contact",
                                                  "relative_speed_at_contact",
                                                  "peak_shaft_torque")}})
    return rows
