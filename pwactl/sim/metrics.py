"""Figures of merit of a closed-loop run (the quantities the paper's Section 1 cares about).

- ``target_times``: when each phase's target was reached (sample instant it was seen).
- ``traverse_time``: when the last phase's target was reached (the backlash is traversed
  and the request can be followed); None if never.
- ``contact_time``: the first mid-sample switch into the LQ design mode (positive contact),
  located by the integrator's event.
- ``relative_speed_at_contact``: the rate at which the crossed facet's signed distance was
  closing at that instant (for the edge ``theta_d = alpha``: ``omega_m/i - omega_l`` [rad/s]).
- ``jerk_at_contact``: ``wheel_radius * d^2(x_acc)/dt^2`` just after contact from the new mode's
  dynamics [m/s^3] (the derivative of the vehicle acceleration).
- ``peak_shaft_torque``: ``max |J_l * omega_l' + b_l * omega_l + T_l|`` over the run (the load
  equation, eq. 14, solved for the shaft torque); needs parameters ``J_l`` and ``b_l``.
- ``acceleration_overshoot``: how far the vehicle acceleration exceeds the request after
  contact [m/s^2] and in percent of the request.
"""

from __future__ import annotations

import numpy as np

__all__ = ["closed_loop_metrics", "vehicle_acceleration"]


def vehicle_acceleration(plant, trace, scenario):
    """``wheel_radius * d(x_acc)/dt`` at every dense point of ``trace``."""
    j = scenario.acc_index
    return scenario.wheel_radius * np.array(
        [plant.modes[m].rate(x, u)[j] for x, u, m in zip(trace.x, trace.u, trace.mode)])


def closed_loop_metrics(problem, plant, trace, scenario):
    """Metrics of one run as a JSON-ready dict (None where undefined)."""
    last = scenario.phase_names[-1]
    out = {"target_times": {p: trace.targets_reached.get(p) for p in scenario.phase_names},
           "traverse_time": trace.targets_reached.get(last),
           "contact_time": None, "relative_speed_at_contact": None, "jerk_at_contact": None}
    j, r = scenario.acc_index, scenario.wheel_radius
    for t, old, new, rate in trace.mode_switches:
        if new == scenario.lq_mode and old != scenario.lq_mode:
            md = plant.modes[new]
            k = int(np.searchsorted(trace.t, t, side="right")) - 1
            x = trace.x[k]
            xdot = md.rate(x, trace.u[k])
            out.update(contact_time=float(t), relative_speed_at_contact=float(rate),
                       jerk_at_contact=float(r * (md.Ac[j] @ xdot)))
            break
    acc = vehicle_acceleration(plant, trace, scenario)
    par = problem.parameters
    if "J_l" in par and "b_l" in par:
        xa = trace.x[:, j]
        ts = par["J_l"] * acc / r + par["b_l"] * xa + par.get("T_l", 0.0)
        out["peak_shaft_torque"] = float(np.max(np.abs(ts)))
    else:
        out["peak_shaft_torque"] = None
    t_c = out["contact_time"]
    if t_c is not None:
        after = acc[trace.t >= t_c]
        over = float(max(0.0, after.max() - scenario.a_ref)) if after.size else 0.0
        out["acceleration_overshoot"] = over
        out["acceleration_overshoot_percent"] = 100.0 * over / abs(scenario.a_ref) \
            if scenario.a_ref else None
    else:
        out["acceleration_overshoot"] = out["acceleration_overshoot_percent"] = None
    return out
