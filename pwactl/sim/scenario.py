"""The simulation scenario resolved from a problem's ``[simulation]`` section (or overrides).

Everything ``pwactl simulate`` needs beyond the compiled model.  A spec without
``[simulation]`` simulates from a given ``x0`` over a given ``t_end``; without
``[simulation.lq]`` there is no back-up controller and the closed loop runs the phases'
laws alone.  The ``[simulation.options]`` keys read here (documented in docs/spec.md):

``figure``, ``metrics``, ``tip_in``
    The layout of ``--plot`` and the figures of merit: ``"states"``/``"basic"`` (default,
    any spec) or ``"tip_in"`` (the paper's Fig. 3 and its metrics, reading the states and
    parameters named in ``[simulation.options.tip_in]``).
``acceleration_state``
    The state whose derivative the back-up LQ tracks (name or 0-based index); default
    ``tip_in.load_speed``.
``wheel_radius``
    Tracked acceleration ``a = wheel_radius * d(x_acc)/dt``; default 1.
``existing_strategy_torque``, ``existing_strategy_hold_time``
    The paper's "existing strategy": hold this input for this time [s], then follow the
    request with the LQ; defaults 10 and 0.25 s.
``input_delay``
    Whole samples of input delay in the plant (its total delay); default ``[system]
    input_delay`` (0 without one).

A delay-aware problem (``[system] input_delay = d > 0``) is simulated on its delay-free
plant: ``x0`` is the plant's state and ``buffer0`` the inputs commanded before t = 0 (the
controller's buffer, most recent first), from the compiled ``simulation.x0`` or from a
given x0 of the plant's states (buffer: ``u_before`` d times) or of every state.  The LQ is
designed on the delay-free problem's mode and sees the plant's states only.

The acceleration request is ``setpoints["a_l"]`` (or ``"a_request"``, ``"acceleration"``,
or the only setpoint).  The LQ design mode is ``[simulation.lq] mode``, else the mode that
contains the last phase's target.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pwactl.errors import SimulationError
from pwactl.geometry.lp import OPTIMAL, solve_qp
from pwactl.geometry.operations import chebyshev_ball, intersect
from pwactl.geometry.tolerances import CONTAIN_TOL

from .lq import AccelerationLQ

__all__ = ["Scenario", "InputSaturation", "DEFAULT_EXISTING_TORQUE", "DEFAULT_EXISTING_HOLD_TIME"]

DEFAULT_EXISTING_TORQUE = 10.0
DEFAULT_EXISTING_HOLD_TIME = 0.25


class InputSaturation:
    """Map an input onto the polytope ``U`` (interval clip for one input, else a QP projection)."""

    def __init__(self, U):
        self.U = U
        self.m = U.dim
        if self.m == 1:
            a, b = U.A[:, 0], U.b
            with np.errstate(divide="ignore"):
                self.lo = float(np.max(b[a < 0] / a[a < 0], initial=-np.inf))
                self.hi = float(np.min(b[a > 0] / a[a > 0], initial=np.inf))

    def __call__(self, u):
        u = np.asarray(u, float).reshape(-1)
        if self.m == 1:
            return np.clip(u, self.lo, self.hi)
        if self.U.contains_point(u):
            return u
        res = solve_qp(np.eye(self.m), -u, self.U.A, self.U.b)
        if res.status != OPTIMAL:
            raise SimulationError(f"cannot project u = {u.tolist()} onto the input set")
        return np.asarray(res.x, float)


def _setpoint(problem):
    sim = problem.simulation
    sp = sim.setpoints
    for key in ("a_l", "a_request", "acceleration"):
        if key in sp:
            return float(sp[key])
    if len(sp) == 1:
        return float(next(iter(sp.values())))
    raise SimulationError(f"{problem.source}: simulation.setpoints: expected the acceleration "
                          "request as 'a_l' "
                          f"(or a single setpoint); got {sorted(sp) or 'none'}")


@dataclass(frozen=True, eq=False)
class Scenario:
    """Resolved simulation settings (see the module docstring for the defaults).

    ``a_ref`` and ``lq_mode`` are None without a back-up LQ; ``acc_index`` is None when no
    tracked state is named; ``tip_in`` is the ``[simulation.options.tip_in]`` table or None.
    ``x0`` is the plant's state; ``buffer0`` (empty without a delay-aware controller) the
    inputs commanded before t = 0, most recent first; ``u_before`` the last of them.
    """

    x0: np.ndarray
    t_end: float
    Ts: float
    u_before: np.ndarray
    phase_names: tuple
    input_delay: int
    options: dict
    buffer0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    figure: str = "states"
    metrics: str = "basic"
    tip_in: dict | None = None
    a_ref: float | None = None
    acc_index: int | None = None
    wheel_radius: float = 1.0
    lq_mode: int | None = None
    existing_torque: float = DEFAULT_EXISTING_TORQUE
    existing_hold_time: float = DEFAULT_EXISTING_HOLD_TIME

    @property
    def has_lq(self):
        """Whether a back-up LQ is configured (``[simulation.lq]`` with Q and R)."""
        return self.lq_mode is not None

    @property
    def controller_x0(self):
        """The state the controller sees at t = 0: ``x0`` then ``buffer0``."""
        return np.r_[self.x0, self.buffer0]

    @property
    def gear_ratio(self):
        return float(self.tip_in["gear_ratio"]) if self.tip_in else 1.0

    @classmethod
    def from_problem(cls, problem, x0=None, t_end=None, input_delay=None, u0=None):
        """The scenario of ``problem``'s ``[simulation]`` with optional overrides.

        ``x0``: the plant's ``problem.n_plant`` states, or (delay-aware problem) every
        state, the buffer included; ``input_delay``: the plant's total delay; ``u0``: the
        input held before t = 0 for a plant-only ``x0`` (default: what a new x0 gets; the
        sweep passes the spec's own, its cases starting from the spec's x0).
        """
        from .recompile import delay_free

        sim = problem.simulation
        if sim is None and (x0 is None or t_end is None):
            raise SimulationError(f"{problem.source}: simulation: the spec has no [simulation] "
                                  "section; give the initial state and the duration "
                                  "(pwactl simulate --x0 ... --t-end ...)")
        d, n_plant, m = problem.input_delay, problem.n_plant, problem.m
        plant_pb = delay_free(problem)  # the LQ is designed on the plant's continuous model
        opts = dict(sim.options) if sim is not None else {}
        tip_in = opts.get("tip_in")
        acc = _tracked_state(plant_pb, opts, tip_in)
        has_lq = sim is not None and sim.lq_Q is not None and sim.lq_R is not None
        lq_mode = a_ref = None
        if has_lq:
            if acc is None:
                raise SimulationError(
                    f"{problem.source}: simulation.options.acceleration_state: the back-up LQ "
                    "tracks the acceleration of one state; name it (or give "
                    "[simulation.options.tip_in] load_speed)")
            names = [md.name for md in plant_pb.modes]
            lq_mode = names.index(sim.lq_mode) if sim.lq_mode is not None \
                else _mode_of_set(plant_pb, plant_pb.phases[-1].target)
            if plant_pb.modes[lq_mode].Ac is None:
                raise SimulationError(f"{problem.source}: simulation.lq: the back-up LQ tracks an "
                                      "acceleration of the continuous model, and a \"discrete\" "
                                      "spec has none; remove [simulation.lq]")
        if has_lq or (sim is not None and sim.setpoints and opts.get("metrics") == "tip_in"):
            a_ref = _setpoint(problem)  # the LQ follows it; the overshoot is measured from it
        given = x0 is not None
        x0 = np.asarray(sim.x0 if x0 is None else x0, float).reshape(-1)
        sizes = (n_plant,) if not d else (n_plant, problem.n)
        if x0.size not in sizes or not np.all(np.isfinite(x0)):
            what = f"{n_plant} finite values ({', '.join(problem.states[:n_plant])})"
            if d:
                what += f" or {problem.n} (with the buffer {', '.join(problem.states[n_plant:])})"
            raise SimulationError(f"x0: expected {what}, got {x0.tolist()}")
        buffer0 = x0[n_plant:]
        x0 = x0[:n_plant]
        if buffer0.size:  # the inputs commanded before t = 0: the last one is held
            u0 = buffer0[:m]
        else:
            if u0 is None:
                u0 = None if given or sim is None else sim.u0
            if u0 is None:  # a new x0: the held input is the engine torque state when named
                tq = (tip_in or {}).get("engine_torque")
                u0 = x0[[problem.states.index(tq)]] if tq is not None and m == 1 \
                    else np.zeros(m)
            buffer0 = np.tile(np.asarray(u0, float).reshape(-1), d)
        if t_end is None:
            t_end = sim.t_end
        delay = int(opts.get("input_delay", d)) if input_delay is None else int(input_delay)
        if delay < 0:
            raise SimulationError(f"input_delay: expected an integer >= 0, got {delay}")
        return cls(x0=x0, t_end=float(t_end), Ts=float(problem.Ts),
                   u_before=np.asarray(u0, float).reshape(-1),
                   phase_names=tuple(ph.name for ph in problem.phases), input_delay=delay,
                   options=opts, buffer0=buffer0, figure=opts.get("figure", "states"),
                   metrics=opts.get("metrics", "basic"), tip_in=tip_in, a_ref=a_ref,
                   acc_index=acc, wheel_radius=float(opts.get("wheel_radius", 1.0)),
                   lq_mode=lq_mode,
                   existing_torque=float(opts.get("existing_strategy_torque",
                                                  DEFAULT_EXISTING_TORQUE)),
                   existing_hold_time=float(opts.get("existing_strategy_hold_time",
                                                     DEFAULT_EXISTING_HOLD_TIME)))

    def make_lq(self, problem):
        """A fresh :class:`AccelerationLQ` tracking the request (on the delay-free
        problem's mode: it sees the plant's states only)."""
        from .recompile import delay_free

        if not self.has_lq:
            raise SimulationError(f"{problem.source}: simulation.lq: no back-up LQ is configured "
                                  "(give Q and R)")
        sim, mode = problem.simulation, delay_free(problem).modes[self.lq_mode]
        lq = AccelerationLQ(mode, self.Ts, self.acc_index, self.wheel_radius,
                            sim.lq_Q, sim.lq_R, 0.0 if sim.lq_Qi is None else sim.lq_Qi)
        lq.a_ref = self.a_ref
        return lq


def _tracked_state(problem, opts, tip_in):
    """Index of the state whose derivative the LQ tracks, or None when none is named."""
    if "acceleration_state" in opts:
        acc = opts["acceleration_state"]
        if not (float(acc).is_integer() and 0 <= int(acc) < problem.n):
            raise SimulationError(f"{problem.source}: simulation.options.acceleration_state: "
                                  f"expected a state name or an index 0..{problem.n - 1}, "
                                  f"got {acc}")
        return int(acc)
    if tip_in is not None:
        return problem.states.index(tip_in["load_speed"])
    return None


def _mode_of_set(problem, S):
    """Index of the mode whose domain holds the Chebyshev centre of ``S`` ∩ domain best."""
    best, best_r = None, -np.inf
    for k, md in enumerate(problem.modes):
        _, rad = chebyshev_ball(intersect(S, md.domain))
        if rad > best_r + CONTAIN_TOL:
            best, best_r = k, rad
    if best is None or best_r < 0:
        raise SimulationError("simulation.lq.mode: no mode's domain meets the last phase's target; "
                              "name the LQ design mode")
    return best
