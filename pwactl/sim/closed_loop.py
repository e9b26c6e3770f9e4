"""Run a policy against the hybrid plant and record the trace.

At each sample ``t_k = k Ts`` the policy sees the sampled state ``x(t_k)`` and returns
``u_k``; the plant integrates one sample with the input held (``input_delay`` samples
late when asked).  The trace keeps the dense plant trajectory (several points per sample
plus every mode-switch instant) with the applied input, the active controller and the phase.
A policy that returns None ends the run at that sample (no law covers the state and there
is no back-up, or every target was reached with nothing to run after); ``Trace.end`` says why.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Trace", "run_closed_loop"]


@dataclass(frozen=True, eq=False)
class Trace:
    """A closed-loop run.

    Attributes
    ----------
    t, x, mode : numpy.ndarray
        Dense plant trajectory: times (P,), states (P, n), mode index (P,).
    u : numpy.ndarray, shape (P, m)
        Input applied to the plant at each dense point (held over the sample).
    u_cmd : numpy.ndarray, shape (P, m)
        Input the controller commanded in that sample (differs from ``u`` under input delay).
    controller : numpy.ndarray of str, shape (P,)
        Label of the active controller (``backup:<phase>``, ``law:<phase>``, ``lq``, ``hold``).
    phase : numpy.ndarray of int, shape (P,)
        Index of the current phase (``len(phases)`` after the last target).
    sample_t, sample_x, sample_u : numpy.ndarray
        The same at the sample instants only (K+1 states, K inputs).
    sample_controller_x : numpy.ndarray, shape (K+1, n + m d)
        The state the controller saw at each sample: ``sample_x`` followed by the last
        ``d = feed_delay`` commanded inputs, most recent first (``sample_x`` when d = 0).
    sample_phase, sample_mode : numpy.ndarray of int, shape (K,)
        The phase index and the plant's mode at the start of each sample.
    sample_controller : numpy.ndarray of str, shape (K,)
        The controller label of each sample.
    mode_switches : list of (t, from_mode, to_mode, facet_rate)
    controller_switches : list of (t, from_label, to_label)
    targets_reached : dict
        phase name -> time its target was reached (sample instant at which it was seen).
    end : dict
        How the run ended: ``{"t", "reason"}`` with reason ``"duration"`` or the policy's
        (``"outside K_N"`` with ``"phase"``, ``"targets reached"``).
    """

    t: np.ndarray
    x: np.ndarray
    mode: np.ndarray
    u: np.ndarray
    u_cmd: np.ndarray
    controller: np.ndarray
    phase: np.ndarray
    sample_t: np.ndarray
    sample_x: np.ndarray
    sample_u: np.ndarray
    sample_phase: np.ndarray
    sample_mode: np.ndarray
    sample_controller: np.ndarray
    sample_controller_x: np.ndarray
    mode_switches: list = field(default_factory=list)
    controller_switches: list = field(default_factory=list)
    targets_reached: dict = field(default_factory=dict)
    end: dict = field(default_factory=dict)


def run_closed_loop(plant, policy, x0, t_end, Ts, u_before, input_delay=0, feed_delay=0,
                    history=None):
    """Simulate ``policy`` on ``plant`` from ``x0`` over ``[0, t_end]``.

    Parameters
    ----------
    plant : pwactl.sim.plant.HybridPlant or pwactl.sim.plant.DiscretePlant
    policy : callable
        ``policy(t, x) -> u``, or None to end the run (then ``policy.end`` is a dict with
        at least ``"reason"``); may expose ``label``, ``phase_index``, ``switches`` and
        ``tracker``.
    x0 : array_like
    t_end, Ts : float
    u_before : array_like
        Input commanded before t = 0 (fills the delay line beyond ``history``).
    input_delay : int
        Samples of input delay in the plant: the input commanded at sample k is applied
        over sample ``k + input_delay``.
    feed_delay : int
        The controller's model delay ``d`` (``Problem.input_delay``): the policy sees the
        augmented state ``(x, u_{k-1}, ..., u_{k-d})``, the plant state followed by the last
        ``d`` commanded inputs, most recent first.
    history : array_like, optional
        The inputs commanded before t = 0, most recent first (``u_{-1}, u_{-2}, ...``,
        m values each, flattened); older ones, and all without it, are ``u_before``.
        The plant's delay line and the policy's buffer both start from it.

    Returns
    -------
    Trace
    """
    K = int(np.floor(t_end / Ts + 1e-9))  # whole samples, never past t_end (0.6 / 0.01 = 59.999...)
    x = np.asarray(x0, float).copy()
    u_before = np.asarray(u_before, float).reshape(-1)
    m = u_before.size
    before = [] if history is None else list(np.asarray(history, float).reshape(-1, m))
    before += [u_before.copy() for _ in range(max(int(input_delay), int(feed_delay))
                                              - len(before))]
    delay_line = [before[j].copy() for j in reversed(range(int(input_delay)))]  # oldest first
    history = [before[j].copy() for j in range(int(feed_delay))]  # commanded, most recent first
    ts, xs, ms, us, ucs, labels, phases = [], [], [], [], [], [], []
    sample_x, sample_u, sample_phase, sample_mode, sample_label = [x.copy()], [], [], [], []
    sample_seen = [np.concatenate([x] + history)]
    mode_sw = []
    mode = None
    end = {"t": K * Ts, "reason": "duration"}
    for k in range(K):
        tk = k * Ts
        u_cmd = policy(tk, np.concatenate([x] + history) if history else x)
        if u_cmd is None:
            end = {"t": tk, **dict(getattr(policy, "end", None) or {"reason": "stopped"})}
            break
        u_cmd = np.asarray(u_cmd, float).reshape(-1)
        delay_line.append(u_cmd)
        u = delay_line.pop(0)
        if history:
            history = [u_cmd] + history[:-1]
        label = getattr(policy, "label", "") or ""
        ph = int(getattr(policy, "phase_index", 0))
        x, st = plant.step(x, u, tk, Ts, mode_hint=mode)
        mode = int(st.mode[-1])
        sl = slice(0, None) if k == 0 else slice(1, None)  # first point repeats the last one
        n_pts = st.t[sl].size
        ts.append(st.t[sl])
        xs.append(st.x[sl])
        ms.append(st.mode[sl])
        us.append(np.repeat(u[None, :], n_pts, axis=0))
        ucs.append(np.repeat(u_cmd[None, :], n_pts, axis=0))
        labels.extend([label] * n_pts)
        phases.extend([ph] * n_pts)
        mode_sw.extend(st.switches)
        sample_x.append(x.copy())
        sample_seen.append(np.concatenate([x] + history))
        sample_u.append(u)
        sample_phase.append(ph)
        sample_mode.append(int(st.mode[0]))
        sample_label.append(label)
    tracker = getattr(policy, "tracker", None)
    if tracker is not None and end["reason"] == "duration":
        # the state after the last sample may still complete a target
        tracker.update(K * Ts, np.concatenate([x] + history) if history else x)
    if not ts:  # ended before the first sample: the trace is x0 alone, no input applied
        nan = np.full((1, u_before.size), np.nan)
        ts, xs, us, ucs = [np.zeros(1)], [x[None, :]], [nan], [nan]
        ms = [np.array([_mode_or_none(plant, x, u_before)], dtype=np.int64)]
        labels = [getattr(policy, "label", "") or ""]
        phases = [int(getattr(policy, "phase_index", 0))]
    n_samples = len(sample_u)
    return Trace(t=np.concatenate(ts), x=np.vstack(xs), mode=np.concatenate(ms),
                 u=np.vstack(us), u_cmd=np.vstack(ucs), controller=np.array(labels, dtype=object),
                 phase=np.array(phases, dtype=np.int64), sample_t=np.arange(n_samples + 1) * Ts,
                 sample_x=np.array(sample_x),
                 sample_u=np.array(sample_u).reshape(n_samples, u_before.size),
                 sample_phase=np.array(sample_phase, dtype=np.int64),
                 sample_mode=np.array(sample_mode, dtype=np.int64),
                 sample_controller=np.array(sample_label, dtype=object),
                 sample_controller_x=np.array(sample_seen),
                 mode_switches=mode_sw, controller_switches=list(getattr(policy, "switches", [])),
                 targets_reached=dict(tracker.reached) if tracker is not None else {}, end=end)


def _mode_or_none(plant, x, u):
    """The mode at ``x``, or -1 where no mode's domain holds it."""
    from pwactl.errors import SimulationError

    try:
        return plant.mode_at(x, u)
    except SimulationError:
        return -1
