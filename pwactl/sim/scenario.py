"""The simulation scenario resolved from a problem's ``[simulation]`` section.

Everything ``pwactl simulate`` needs beyond the compiled model, with the
documented defaults (all numeric ``[simulation.options]`` keys are optional):

``acceleration_state``
    0-based index of the state whose derivative is the tracked acceleration;
    default: the state named ``omega_l``.
``wheel_radius``
    ``a = wheel_radius * d(x_acc)/dt`` and vehicle speed ``v = wheel_radius * x_acc``;
    default: parameter ``r``, else 1.
``gear_ratio``
    Motor speed is shown as ``wheel_radius * omega_m / gear_ratio``; default: parameter ``i``, else 1.
``existing_strategy_torque``, ``existing_strategy_hold_time``
    The paper's "existing strategy": hold this input [Nm] for this time [s], then
    follow the request with the LQ; defaults 10 Nm and 0.25 s.
``input_delay``
    Whole samples of input delay in the plant; default 0.

The acceleration request is ``setpoints["a_l"]`` (or ``"a_request"``, ``"acceleration"``,
or the only setpoint).  The LQ design mode is ``[simulation.lq] mode``, else the mode that contains
the last phase's target.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def _setpoint(sim):
    sp = sim.setpoints
    for key in ("a_l", "a_request", "acceleration"):
        if key in sp:
            return float(sp[key])
    if len(sp) == 1:
        return float(next(iter(sp.values())))
    raise SimulationError("simulation.setpoints: expected the acceleration request as 'a_l' "
                          f"(or a single setpoint); got {sorted(sp) or 'none'}")


@dataclass(frozen=True, eq=False)
class Scenario:
    """Resolved simulation settings (see the module docstring for the defaults)."""

    x0: np.ndarray
    t_end: float
    Ts: float
    u_before: np.ndarray
    a_ref: float
    acc_index: int
    wheel_radius: float
    gear_ratio: float
    lq_mode: int
    phase_names: tuple
    existing_torque: float
    existing_hold_time: float
    input_delay: int
    options: dict

    @classmethod
    def from_problem(cls, problem, x0=None, t_end=None, input_delay=None):
        sim = problem.simulation
        if sim is None:
            raise SimulationError(f"{problem.source}: simulation: the spec has no [simulation] "
                                  "section (initial state, duration, setpoints, lq)")
        if sim.lq_Q is None or sim.lq_R is None:
            raise SimulationError(f"{problem.source}: simulation.lq: the back-up LQ needs Q and R")
        opts = dict(sim.options)
        par = problem.parameters
        if "acceleration_state" in opts:
            acc = int(opts["acceleration_state"])
            if not 0 <= acc < problem.n:
                raise SimulationError(f"simulation.options.acceleration_state: expected a state "
                                      f"index 0..{problem.n - 1}, got {acc}")
        elif "omega_l" in problem.states:
            acc = problem.states.index("omega_l")
        else:
            raise SimulationError("simulation.options.acceleration_state: no state named omega_l; "
                                  "give the index of the state whose derivative is tracked")
        names = [md.name for md in problem.modes]
        if getattr(sim, "lq_mode", None) is not None:
            lq_mode = names.index(sim.lq_mode)
        else:
            lq_mode = _mode_of_set(problem, problem.phases[-1].target)
        given = x0 is not None
        x0 = np.asarray(sim.x0 if x0 is None else x0, float).reshape(-1)
        if x0.size != problem.n:
            raise SimulationError(f"x0: expected {problem.n} values ({', '.join(problem.states)}), "
                                  f"got {x0.size}")
        u0 = None if given else getattr(sim, "u0", None)   # a new x0: the held input is its T_m
        if u0 is None:
            u0 = x0[[problem.states.index("T_m")]] if "T_m" in problem.states and problem.m == 1 \
                else np.zeros(problem.m)
        delay = int(opts.get("input_delay", 0)) if input_delay is None else int(input_delay)
        return cls(x0=x0, t_end=float(sim.t_end if t_end is None else t_end), Ts=float(problem.Ts),
                   u_before=np.asarray(u0, float).reshape(-1), a_ref=_setpoint(sim), acc_index=acc,
                   wheel_radius=float(opts.get("wheel_radius", par.get("r", 1.0))),
                   gear_ratio=float(opts.get("gear_ratio", par.get("i", 1.0))),
                   lq_mode=lq_mode, phase_names=tuple(ph.name for ph in problem.phases),
                   existing_torque=float(opts.get("existing_strategy_torque", DEFAULT_EXISTING_TORQUE)),
                   existing_hold_time=float(opts.get("existing_strategy_hold_time",
                                                     DEFAULT_EXISTING_HOLD_TIME)),
                   input_delay=delay, options=opts)

    def make_lq(self, problem):
        """A fresh :class:`AccelerationLQ` tracking the request."""
        sim = problem.simulation
        lq = AccelerationLQ(problem.modes[self.lq_mode], self.Ts, self.acc_index, self.wheel_radius,
                            sim.lq_Q, sim.lq_R, 0.0 if sim.lq_Qi is None else sim.lq_Qi)
        lq.a_ref = self.a_ref
        return lq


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
