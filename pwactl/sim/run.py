"""``pwactl.simulate``: one closed-loop run of a stored controller on the spec's plant."""

from __future__ import annotations

import csv
import math
import os
import io
from dataclasses import dataclass, field

import numpy as np

from pwactl.errors import SimulationError
from pwactl.files import atomic_write

from .closed_loop import Trace, run_closed_loop
from .metrics import closed_loop_metrics, tracked_acceleration
from .openloop import OpenLoopOptimum, minimum_time_open_loop
from .plant import plant_for
from .scenario import InputSaturation, Scenario
from .supervisor import ExistingStrategy, LQOnly, PhaseSupervisor

__all__ = ["simulate", "simulate_problem", "SimulationResult", "STRATEGIES"]

#: Closed-loop strategies: the paper's supervisor and the two baselines.
STRATEGIES = ("supervisor", "lq", "existing")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """One closed-loop run.

    Attributes
    ----------
    problem : pwactl.model.Problem
        The nominal problem over the trace's states: the controller's problem, or for a
        delay-aware controller its delay-free problem (the plant's states, modes with their
        continuous model, targets over the plant's states).  The plant may have been
        perturbed, see ``plant_parameters``.
    scenario : pwactl.sim.scenario.Scenario
    strategy : str
        ``"supervisor"``, ``"lq"`` or ``"existing"``.
    trace : pwactl.sim.closed_loop.Trace
    acceleration : numpy.ndarray or None
        Tracked acceleration ``wheel_radius * d(x_acc)/dt`` at every trace point (None
        without a tracked state or on the discrete map).
    events : list of dict
        ``{"t", "kind": "controller"|"mode"|"target"|"end", ...}`` in time order; the
        last is the ``"end"`` event (``reason``: ``"duration"``, ``"outside K_N"`` with
        ``phase`` and ``x``, or ``"targets reached"``).
    metrics : dict
        See :mod:`pwactl.sim.metrics`.
    open_loop : OpenLoopOptimum or None
        The minimum-time open-loop optimum from the same initial state (of the controller's
        model: with a delay-aware controller, the delayed system from ``x0`` and the buffer).
    controller_problem : pwactl.model.Problem or None
        The controller's problem (augmented by its input delay); ``problem`` when None.
    """

    problem: object
    scenario: Scenario
    strategy: str
    trace: Trace
    acceleration: np.ndarray
    events: list
    metrics: dict
    open_loop: OpenLoopOptimum | None = None
    plant_parameters: dict = field(default_factory=dict)
    controller_problem: object = None

    def summary(self):
        """A JSON-ready dict: scenario, events, metrics and the open-loop lower limit."""
        ol = None
        if self.open_loop is not None:
            ol = {"target_times": self.open_loop.times,
                  "steps": {p.phase: p.steps for p in self.open_loop.phases},
                  "verified": {p.phase: p.verified for p in self.open_loop.phases},
                  "u": self.open_loop.u[:, 0].tolist() if self.problem.m == 1
                  else self.open_loop.u.tolist()}
        out = {"strategy": self.strategy, "plant": _plant_kind(self.problem),
               "x0": self.scenario.x0.tolist(),
               "t_end": self.scenario.t_end, "Ts": self.scenario.Ts,
               "acceleration_request": self.scenario.a_ref,
               "input_delay": self.scenario.input_delay,
               "plant_parameters": self.plant_parameters,
               "events": self.events, "metrics": self.metrics, "open_loop": ol}
        cp = self.controller_problem
        if cp is not None and cp.input_delay:  # a delay-aware controller: what it saw at t = 0
            out["controller_input_delay"] = cp.input_delay
            out["buffer0"] = dict(zip(cp.states[cp.n_plant:], self.scenario.buffer0.tolist()))
        return out

    def write_csv(self, path):
        """The trace as CSV (tmp name, fsync, ``os.replace``).

        Columns: ``t``, every state and input, ``acceleration`` (when a state is tracked),
        ``controller``, ``phase``, ``mode``.  The continuous plant gives the dense trace (the
        input held over the sample that ends at that point); the discrete map one row per
        sample ``k``: ``x_k``, the input applied from it, its controller, phase and mode
        (the last row, the final state, has no input).
        """
        pb, tr = self.problem, self.trace
        modes = [md.name for md in pb.modes]
        phases = list(self.scenario.phase_names) + ["done"]
        acc = self.acceleration
        head = ["t", *pb.states, *pb.inputs, *(["acceleration"] if acc is not None else []),
                "controller", "phase", "mode"]
        if pb.discretization == "discrete":
            K = tr.sample_u.shape[0]
            last_phase = min(len(tr.targets_reached), len(phases) - 1)
            rows = [[f"{tr.sample_t[k]:.9g}", *(f"{v:.10g}" for v in tr.sample_x[k]),
                     *((f"{v:.10g}" for v in tr.sample_u[k]) if k < K else [""] * pb.m),
                     tr.sample_controller[k] if k < K else "",
                     phases[tr.sample_phase[k] if k < K else last_phase],
                     modes[tr.sample_mode[k]] if k < K else ""] for k in range(K + 1)]
        else:
            rows = [[f"{tr.t[k]:.9g}", *(f"{v:.10g}" for v in tr.x[k]),
                     *(f"{v:.10g}" for v in tr.u[k]),
                     *([f"{acc[k]:.8g}"] if acc is not None else []),
                     tr.controller[k], phases[tr.phase[k]],
                     modes[tr.mode[k]] if tr.mode[k] >= 0 else ""] for k in range(tr.t.size)]
        text = io.StringIO(newline="")
        w = csv.writer(text)
        w.writerow(head)
        w.writerows(rows)
        atomic_write(path, text.getvalue())


def _plant_kind(problem):
    return "discrete" if problem.discretization == "discrete" else "continuous"


def _events(problem, trace):
    names = [md.name for md in problem.modes]
    ev = [{"t": float(t), "kind": "controller", "from": a, "to": b}
          for t, a, b in trace.controller_switches]
    ev += [{"t": float(t), "kind": "mode", "from": names[a], "to": names[b],
            "facet_rate": None if r is None else float(r)} for t, a, b, r in trace.mode_switches]
    ev += [{"t": float(t), "kind": "target", "phase": p} for p, t in trace.targets_reached.items()]
    order = {"controller": 0, "mode": 1, "target": 2}
    ev.sort(key=lambda e: (e["t"], order[e["kind"]]))
    return ev + [{"kind": "end", **trace.end, "t": float(trace.end["t"])}]


def simulate_problem(problem, controller=None, *, strategy="supervisor", x0=None, t_end=None,
                     input_delay=None, plant_problem=None, open_loop=True, u0=None):
    """Closed loop of ``problem`` (and its explicit ``controller`` for the supervisor).

    The plant is the continuous PWA model for a ``zoh`` spec and the discrete map for a
    ``discrete`` one.  Without ``[simulation.lq]`` the supervisor runs the phases' laws
    alone and ends the run outside ``K_N`` (``"end"`` event) or after the last target.
    A delay-aware problem (``problem.input_delay = d > 0``) runs on its delay-free plant
    (recompiled from the spec text), which applies each input ``d`` samples late unless
    ``input_delay`` says otherwise; the controller sees the plant's state followed by its
    last ``d`` commanded inputs.

    Parameters
    ----------
    problem : pwactl.model.Problem
        The controller's problem (LQ design, phases, targets, saturation).
    controller : object, optional
        ``evaluate(X, phase=name)`` with ``.u``/``.region``; required for ``"supervisor"``.
    strategy : {"supervisor", "lq", "existing"}
    x0, t_end, input_delay : optional overrides of the ``[simulation]`` section (x0 and
        t_end are required when the spec has none; x0 of the plant's states, or of every
        state of a delay-aware problem; input_delay: the plant's total delay in samples).
    u0 : optional
        The input held before t = 0 for a plant-only ``x0`` (:meth:`Scenario.from_problem`).
    plant_problem : pwactl.model.Problem, optional
        Problem whose modes form the plant (a perturbed model; a delay-aware one stands for
        its delay-free plant); default ``problem``'s.
    open_loop : bool
        Also compute the open-loop minimum-time optimum on the discrete model.

    Returns
    -------
    SimulationResult
    """
    from .recompile import delay_free

    if strategy not in STRATEGIES:
        raise SimulationError(f"strategy: expected one of {', '.join(STRATEGIES)}, got {strategy!r}")
    sc = Scenario.from_problem(problem, x0=x0, t_end=t_end, input_delay=input_delay, u0=u0)
    if not (sc.t_end > 0 and math.isfinite(sc.t_end)):
        raise SimulationError(f"t_end: expected a positive duration, got {sc.t_end}")
    if sc.t_end < sc.Ts * (1 - 1e-9):
        raise SimulationError(f"t_end: {sc.t_end:g} s is shorter than one sample "
                              f"(Ts = {sc.Ts:g} s); the run takes whole samples")
    if strategy != "supervisor" and not sc.has_lq:
        raise SimulationError(f"{problem.source}: simulation.lq: strategy {strategy!r} runs the "
                              "back-up LQ, and none is configured (give Q and R)")
    view = delay_free(problem)  # the problem over the plant's states
    plant_pb = view if plant_problem is None else delay_free(plant_problem)
    if plant_pb.states != view.states:
        raise SimulationError(f"plant_problem: its states {list(plant_pb.states)} are not the "
                              f"controller's plant states {list(view.states)}")
    plant = plant_for(plant_pb)
    lq = sc.make_lq(problem) if sc.has_lq else None
    sat = InputSaturation(problem.phases[-1].U)
    if strategy == "supervisor":
        if controller is None:
            raise SimulationError("the supervisor needs the explicit controller (a result file)")
        policy = PhaseSupervisor(problem, sc, controller, lq, sat,
                                 {ph.name: InputSaturation(ph.U) for ph in problem.phases})
    elif strategy == "lq":
        policy = LQOnly(problem, sc, lq, sat)
    else:
        policy = ExistingStrategy(problem, sc, lq, sat)
    trace = run_closed_loop(plant, policy, sc.x0, sc.t_end, sc.Ts, sc.u_before, sc.input_delay,
                            feed_delay=problem.input_delay, history=sc.buffer0)
    acc = tracked_acceleration(plant, trace, sc)
    metrics = closed_loop_metrics(view, plant, trace, sc, acc)
    if strategy == "supervisor":  # samples a law ran just outside K_N (HOLD_DISTANCE)
        metrics["law_held_samples"] = int(policy.held)
    ol = minimum_time_open_loop(problem, sc.controller_x0, sc.phase_names, sc.u_before) \
        if open_loop else None
    params = {} if plant_problem is None else {
        k: v for k, v in plant_problem.parameters.items() if problem.parameters.get(k) != v}
    return SimulationResult(view, sc, strategy, trace, acc, _events(view, trace), metrics,
                            ol, params, controller_problem=problem)


def simulate(path_or_controller, **kw):
    """Simulate a stored controller in closed loop on the spec's plant.

    Parameters
    ----------
    path_or_controller : str, os.PathLike or Controller
        A result file (opened with :func:`pwactl.load`) or a loaded controller
        (anything with ``.problem`` and ``.evaluate``).
    **kw
        Passed to :func:`simulate_problem` (``strategy``, ``x0``, ``t_end``,
        ``input_delay``, ``plant_problem``, ``open_loop``).

    Returns
    -------
    SimulationResult
    """
    ctrl = path_or_controller
    if isinstance(ctrl, (str, os.PathLike)):
        from pwactl.controller import load

        ctrl = load(ctrl)
    return simulate_problem(ctrl.problem, ctrl, **kw)
