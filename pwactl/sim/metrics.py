"""Figures of merit of a closed-loop run, chosen by ``[simulation.options] metrics``.

``"basic"`` (every spec):

- ``target_times``: when each phase's target was reached (sample instant it was seen).
- ``end``: how the run ended (``{"t", "reason"}``, see :class:`pwactl.sim.closed_loop.Trace`).
- ``final_state``: the state at the last sample.
- ``samples``, ``mode_switches``: samples run and mode switches seen.
- ``max_input_violation``: largest row violation of the applied inputs against the input
  set ``U`` of the phase they were applied in (0 when every input is admissible).

``"tip_in"`` (the paper's Section 1), adding, with the states and parameters named in
``[simulation.options.tip_in]``:

- ``traverse_time``: when the last phase's target was reached; None if never.
- ``contact_time``: the first mid-sample switch into ``contact_mode``, located by the
  integrator's event.
- ``relative_speed_at_contact``: the rate at which the crossed facet's signed distance was
  closing at that instant (the relative speed of the two sides of the gap).
- ``jerk_at_contact``: ``wheel_radius * d^2(x_acc)/dt^2`` just after contact from the new
  mode's dynamics (the derivative of the tracked acceleration).
- ``peak_shaft_torque``: ``max |load_inertia * x_acc' + load_damping * x_acc + load_torque|``
  over the run (the load equation solved for the shaft torque).
- ``acceleration_overshoot``: how far the tracked acceleration exceeds the request after
  contact, and in percent of the request.
"""

from __future__ import annotations

import numpy as np

__all__ = ["closed_loop_metrics", "tracked_acceleration"]


def tracked_acceleration(plant, trace, scenario):
    """``wheel_radius * d(x_acc)/dt`` at every dense point of ``trace``, or None.

    None when no tracked state is named or the plant is the discrete map (no rates).
    """
    j = scenario.acc_index
    if j is None or not hasattr(plant, "rate"):
        return None
    rates = np.full(trace.t.size, np.nan)
    for k, (x, u, m) in enumerate(zip(trace.x, trace.u, trace.mode)):
        if m >= 0 and np.all(np.isfinite(u)):
            rates[k] = plant.modes[m].rate(x, u)[j]
    return scenario.wheel_radius * rates


def _input_violation(problem, trace):
    worst = 0.0
    for u, ph in zip(trace.sample_u, trace.sample_phase):
        U = problem.phases[min(int(ph), len(problem.phases) - 1)].U  # after the last: its U
        if U.A.shape[0]:
            worst = max(worst, float(np.max(U.A @ u - U.b)))
    return worst


def _basic(problem, trace, scenario):
    return {"target_times": {p: trace.targets_reached.get(p) for p in scenario.phase_names},
            "end": dict(trace.end), "final_state": trace.sample_x[-1].tolist(),
            "samples": int(trace.sample_u.shape[0]), "mode_switches": len(trace.mode_switches),
            "max_input_violation": _input_violation(problem, trace)}


def _tip_in(problem, plant, trace, scenario, acc):
    ti = scenario.tip_in
    contact = [md.name for md in problem.modes].index(ti["contact_mode"])
    out = {"traverse_time": trace.targets_reached.get(scenario.phase_names[-1]),
           "contact_time": None, "relative_speed_at_contact": None, "jerk_at_contact": None}
    j, r = scenario.acc_index, scenario.wheel_radius
    for t, old, new, rate in trace.mode_switches:
        if new == contact and old != contact:
            md = plant.modes[new]
            k = int(np.searchsorted(trace.t, t, side="right")) - 1
            xdot = md.rate(trace.x[k], trace.u[k])
            out.update(contact_time=float(t), relative_speed_at_contact=rate,
                       jerk_at_contact=float(r * (md.Ac[j] @ xdot)))
            break
    shaft = ti["load_inertia"] * acc / r + ti["load_damping"] * trace.x[:, j] + ti["load_torque"]
    out["peak_shaft_torque"] = float(np.nanmax(np.abs(shaft))) if np.any(np.isfinite(shaft)) \
        else None
    t_c, a_ref = out["contact_time"], scenario.a_ref
    out["acceleration_overshoot"] = out["acceleration_overshoot_percent"] = None
    if t_c is not None and a_ref is not None:
        after = acc[trace.t >= t_c]
        after = after[np.isfinite(after)]
        over = float(max(0.0, after.max() - a_ref)) if after.size else 0.0
        out["acceleration_overshoot"] = over
        out["acceleration_overshoot_percent"] = 100.0 * over / abs(a_ref) if a_ref else None
    return out


def closed_loop_metrics(problem, plant, trace, scenario, acceleration=None):
    """Metrics of one run as a JSON-ready dict (None where undefined).

    ``acceleration``: :func:`tracked_acceleration` of the run, if already computed.
    """
    out = _basic(problem, trace, scenario)
    if scenario.metrics == "tip_in":
        acc = tracked_acceleration(plant, trace, scenario) if acceleration is None else acceleration
        if acc is None:
            from pwactl.errors import SimulationError
            raise SimulationError(f"{problem.source}: simulation.options.metrics: \"tip_in\" "
                                  "needs the continuous plant of a \"zoh\" spec")
        out.update(_tip_in(problem, plant, trace, scenario, acc))
    return out
