"""Robustness sweep (the paper's open question): the closed loop on perturbed plants.

The cases come from the spec's ``[simulation.sweep]`` table (docs/spec.md): each named
parameter by -+``relative``, each ``factors`` entry, one case with ``input_delay`` samples
of delay.  A case recompiles the *stored spec text* with parameter overrides, so the
plant's continuous modes, domains and initial state are those of the perturbed system,
while the controller (LQ design, explicit laws, targets) stays the nominal one.  Overrides
replace the parameter's line in the spec's ``[parameters]`` table; a parameter not written
there as ``name = value`` on one line cannot be perturbed (an error, not skipped).

Every case runs each strategy (the explicit-law supervisor, LQ alone, the existing
strategy; the last two only with ``[simulation.lq]``).  A strategy *reaches the target*
when the state is in the last phase's target at a sample instant, by whatever route (LQ
alone never visits the earlier phases' targets); ``target_time_in_order`` is the time the
supervisor's phase sequence saw it (every earlier target first).  The target is the
controller's (the nominal spec's inequalities, what a robust design guarantees);
``plant_target_time`` is the same for the perturbed spec's own target, where the target's
expressions use the perturbed parameters (the powertrain's acceleration and relative
acceleration bounds depend on k and J_l).
"""

from __future__ import annotations

import math

import numpy as np

from pwactl.errors import SimulationError

from .recompile import plant_problem, recompiled
from .run import STRATEGIES, simulate_problem
from .scenario import Scenario

__all__ = ["default_cases", "perturbed_problem", "run_sweep", "run_cases", "sweep_settings",
           "sweep_strategies", "sweep_summary", "summary_line", "STRATEGY_TITLES", "ROW_METRICS"]

#: How the table and the plots name the strategies.
STRATEGY_TITLES = {"supervisor": "explicit law", "lq": "LQ", "existing": "existing"}
#: Contact metrics copied from a run's metrics into its row (None where not computed).
ROW_METRICS = ("contact_time", "relative_speed_at_contact", "jerk_at_contact",
               "peak_shaft_torque", "acceleration_overshoot")


def perturbed_problem(problem, overrides):
    """The problem recompiled from its stored spec text with ``overrides`` (name -> value).

    A delay-aware problem stays delay-aware; :func:`pwactl.sim.recompile.plant_problem` is
    the delay-free plant a case simulates."""
    return recompiled(problem, overrides)


def sweep_settings(problem):
    """The compiled ``[simulation.sweep]`` table, or None when the spec has none."""
    sim = problem.simulation
    return None if sim is None else sim.options.get("sweep")


def default_cases(problem):
    """``[(label, overrides, input_delay)]`` from ``[simulation.sweep]``.

    Nominal first, then each parameter at ``1 - relative`` and ``1 + relative``, the
    delayed case, and each ``factors`` entry.  Without the table: nominal and a one-sample
    input delay.  ``input_delay`` None means the spec's own (``[simulation.options]``, else
    ``[system] input_delay``); a delay-aware result's delayed case adds the table's
    ``input_delay`` to its designed delay (label ``input delay +1 sample``).
    """
    from pwactl.spec.simulation import SWEEP_DEFAULTS

    cfg = sweep_settings(problem) or SWEEP_DEFAULTS
    par, rel = problem.parameters, cfg["relative"]
    cases = [("nominal", {}, None)]
    for name in cfg["parameters"]:
        for s in (-1, 1):
            label = f"{name} {'+' if s > 0 else '-'}{100 * rel:g}%"
            cases.append((label, {name: par[name] * (1 + s * rel)}, None))
    if cfg["input_delay"] > 0:
        d = cfg["input_delay"]
        samples = f"{d} sample{'s' if d > 1 else ''}"
        if problem.input_delay:
            opts = problem.simulation.options if problem.simulation is not None else {}
            base = int(opts.get("input_delay", problem.input_delay))
            cases.append((f"input delay +{samples}", {}, base + d))
        else:
            cases.append((f"input delay {samples}", {}, d))
    for name, factors in cfg["factors"].items():
        for f in factors:
            cases.append((f"{name} = {par[name] * f:g}", {name: par[name] * f}, None))
    return cases


def sweep_strategies(problem):
    """The strategies a sweep runs: all three with a back-up LQ, else the supervisor."""
    sim = problem.simulation
    has_lq = sim is not None and sim.lq_Q is not None and sim.lq_R is not None
    return STRATEGIES if has_lq else ("supervisor",)


def _first_time_in(target, times, states):
    """First sample instant at which the state is in ``target`` (None if never)."""
    for t, x in zip(times, states):
        if target.contains_point(x):
            return float(t)
    return None


def _case_rows(problem, controller, case, strategies, t_end, x0):
    label, overrides, delay = case
    plant = plant_problem(problem, overrides)  # delay-free: the plant's own states
    start = x0 if x0 is not None else (plant.simulation.x0 if plant.simulation is not None
                                       else None)
    held = None
    if x0 is None and start is not None:
        # the case's own x0 (perturbed with the plant's parameters) starts as the spec's does
        # in a plain simulate: with its u0 held, and a delay buffer as the spec compiles it
        # (u0, or the Chebyshev centre of U)
        held = plant.simulation.u0 if plant.simulation.u0 is not None else \
            (problem.simulation.u0 if problem.simulation is not None else None)
        if problem.input_delay and problem.simulation is not None:
            buffer = np.asarray(problem.simulation.x0, float)[problem.n_plant:]
            if held is not None:
                buffer = np.tile(np.asarray(held, float).reshape(-1), problem.input_delay)
            start = np.concatenate([np.asarray(start, float), buffer])
    last = problem.phases[-1]
    nominal_plant = plant is problem or not overrides
    rows = []
    for strat in strategies:
        row = {"case": label, "strategy": strat, "overrides": dict(overrides),
               "input_delay": delay, "success": False, "target_time": None,
               "target_time_in_order": None, "plant_target_time": None, "end": None,
               "error": None,
               **{k: None for k in ROW_METRICS}}
        try:
            res = simulate_problem(problem, controller, strategy=strat, x0=start, t_end=t_end,
                                   input_delay=delay, plant_problem=plant, open_loop=False,
                                   u0=held)
        except SimulationError as exc:  # e.g. the perturbed plant leaves every mode's domain
            row["error"] = str(exc)
            rows.append(row)
            continue
        m, tr = res.metrics, res.trace
        row["input_delay"] = res.scenario.input_delay
        # the controller's target is over the state it sees (with the delay buffer)
        row["target_time"] = _first_time_in(last.target, tr.sample_t, tr.sample_controller_x)
        row["success"] = row["target_time"] is not None
        row["target_time_in_order"] = m["target_times"][last.name]
        row["plant_target_time"] = row["target_time"] if nominal_plant else \
            _first_time_in(plant.phases[-1].target, tr.sample_t, tr.sample_x)
        row["end"] = m["end"]["reason"]
        row.update({k: m.get(k) for k in ROW_METRICS})
        rows.append(row)
    return rows


def _run_batch(payload):
    """Worker entry: the rows of a batch of cases (module level, so it pickles by name)."""
    problem, controller, cases, strategies, t_end, x0 = payload
    return [_case_rows(problem, controller, c, strategies, t_end, x0) for c in cases]


def run_cases(problem, controller, cases, strategies=None, t_end=None, x0=None, workers=1):
    """Rows of every ``(case, strategy)``, case-major in the order given, on ``workers``.

    Each case is one task (its perturbed problem compiled once for every strategy); the
    rows do not depend on ``workers``.
    """
    strategies = tuple(sweep_strategies(problem) if strategies is None else strategies)
    for s in strategies:
        if s not in STRATEGIES:
            raise SimulationError(f"strategy: expected one of {', '.join(STRATEGIES)}, got {s!r}")
    cases = list(cases)
    if workers is None or int(workers) < 1:
        raise SimulationError(f"workers: expected at least 1, got {workers}")
    # bad settings fail here, once, not as an error in every row
    sc = Scenario.from_problem(problem, x0=x0, t_end=t_end)
    if not (sc.t_end > 0 and math.isfinite(sc.t_end)):
        raise SimulationError(f"t_end: expected a positive duration, got {sc.t_end}")
    if sc.t_end < sc.Ts * (1 - 1e-9):
        raise SimulationError(f"t_end: {sc.t_end:g} s is shorter than one sample "
                              f"(Ts = {sc.Ts:g} s); the run takes whole samples")
    if not sc.has_lq and set(strategies) - {"supervisor"}:
        raise SimulationError(f"{problem.source}: simulation.lq: the strategies "
                              f"{', '.join(s for s in strategies if s != 'supervisor')} run the "
                              "back-up LQ, and none is configured (give Q and R)")
    if int(workers) == 1 or len(cases) < 2:
        per_case = _run_batch((problem, controller, cases, strategies, t_end, x0))
    else:
        from pwactl.parallel import batches, make_executor

        chunks = batches(range(len(cases)), int(workers))
        out = {}
        ex = make_executor(min(int(workers), len(chunks)))
        try:
            with ex.queue() as q:
                for key, idx in enumerate(chunks):
                    q.submit(key, _run_batch, (problem, controller, [cases[i] for i in idx],
                                               strategies, t_end, x0))
                while len(q):
                    key, got = q.next_done(lambda: False)
                    out[key] = got
        finally:
            ex.close()
        per_case = [rows for key in range(len(chunks)) for rows in out[key]]
    return [r for rows in per_case for r in rows]


def run_sweep(problem, controller, strategies=None, cases=None, t_end=None, x0=None,
              workers=1):
    """Run every sweep case with every strategy; a list of row dicts, case-major.

    Parameters
    ----------
    problem : pwactl.model.Problem
        The controller's problem (its spec text is recompiled per case).
    controller : object
        The explicit controller (``evaluate``) the supervisor runs.
    strategies : sequence of str, optional
        Default: :func:`sweep_strategies`.
    cases : list of (label, overrides, input_delay), optional
        Default: :func:`default_cases` (the spec's ``[simulation.sweep]``).
    t_end, x0 : optional
        Duration and initial state of every case (default: each perturbed spec's own).
    workers : int
        Local worker processes (cases run in parallel; the rows are the same).

    Returns
    -------
    list of dict
        ``case``, ``strategy``, ``overrides``, ``input_delay``, ``success`` (the last
        phase's target reached), ``target_time`` (first sample in it), ``target_time_in_order``,
        ``plant_target_time`` (first sample in the perturbed spec's last target), ``end`` (how
        the run ended), ``error`` (a run that could not continue, else None) and
        :data:`ROW_METRICS`.
    """
    return run_cases(problem, controller, default_cases(problem) if cases is None else cases,
                     strategies, t_end, x0, workers)


def sweep_summary(rows):
    """``{strategy: (cases reaching the target, cases)}`` in the rows' strategy order."""
    out = {}
    for r in rows:
        ok, n = out.get(r["strategy"], (0, 0))
        out[r["strategy"]] = (ok + bool(r["success"]), n + 1)
    return out


def summary_line(rows):
    """``explicit law: k/N cases reach the target; LQ: ...; existing: ...``."""
    parts = [f"{STRATEGY_TITLES.get(s, s)}: {ok}/{n}"
             for s, (ok, n) in sweep_summary(rows).items()]
    return (parts[0] + " cases reach the target" + "".join(f"; {p}" for p in parts[1:])) \
        if parts else "no cases"
