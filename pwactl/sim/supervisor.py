"""The controllers that close the loop, each a *policy* ``policy(t, x) -> u``.

- :class:`PhaseSupervisor` — the paper's Section 4-6 sequence: the LQ as back-up until the
  state enters ``K_N`` of the current phase, that phase's explicit law until its target is
  reached, the next phase likewise, then the LQ.  Every hand-over *to* the LQ is bumpless:
  its integrator is set so that its first output equals the last applied input.  Without a
  back-up LQ the phases' laws run alone, and the run ends where the state is outside the
  current phase's ``K_N`` or every target was reached.
- :class:`LQOnly` — the acceleration controller alone (baseline).
- :class:`ExistingStrategy` — the paper's "existing strategy": hold a low positive torque for
  a fixed time, then follow the request with the LQ (baseline).

A delay-aware problem's policies see its augmented state (the plant's, then the last
commanded inputs): the laws and the targets are over it, the LQ takes the plant's part.

The explicit controller only needs ``evaluate(X, phase=name)`` returning an object with
arrays ``u`` (N, m; NaN outside) and ``region`` (N,; -1 outside ``K_N``) — the protocol of
:meth:`pwactl.store.Controller.evaluate`.  Every policy tracks the phase targets the same way
(:class:`TargetTracker`), so all of them report when each target is reached.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TargetTracker", "PhaseSupervisor", "LQOnly", "ExistingStrategy", "LQ_LABEL",
           "NearestRegion", "HOLD_DISTANCE"]

#: Controller label of the acceleration (LQ) controller after the last target.
LQ_LABEL = "lq"

#: How far outside ``K_N`` (largest row violation, scaled coordinates: the constraint box
#: is [-1, 1] per axis) the supervisor keeps a phase's law running once it is active.  The
#: law steers the *discrete* model into ``K_{j-1}``, often onto its boundary; the continuous
#: plant differs when a mode switches inside a sample (powertrain: up to ~2e-4 at the
#: backlash edge), so the next state can land just outside.  Within this distance the law of
#: the least-violated region (lowest layer on ties) is applied instead of falling back to
#: the LQ, which would throw the traverse away.
HOLD_DISTANCE = 1e-3


def backup_label(phase):
    """Controller label of the LQ running as back-up before ``phase``'s law."""
    return f"backup:{phase}"


def law_label(phase):
    """Controller label of ``phase``'s explicit law."""
    return f"law:{phase}"


class TargetTracker:
    """Which phase the closed loop is in: advances when the state is in the current target.

    Attributes
    ----------
    stage : int
        Index of the current phase; ``len(phases)`` once every target was reached.
    reached : dict
        phase name -> time its target was first reached.
    """

    def __init__(self, problem, phase_names):
        self.targets = [problem.phase(p).target for p in phase_names]
        self.names = tuple(phase_names)
        self.stage = 0
        self.reached = {}

    def update(self, t, x):
        while self.stage < len(self.names) and self.targets[self.stage].contains_point(x):
            self.reached[self.names[self.stage]] = t
            self.stage += 1
        return self.stage

    @property
    def done(self):
        return self.stage >= len(self.names)

    @property
    def phase(self):
        return None if self.done else self.names[self.stage]


class _Policy:
    """Common bookkeeping: last input, controller label, switch events."""

    def __init__(self, problem, scenario, lq, saturate):
        self.tracker = TargetTracker(problem, scenario.phase_names)
        self.lq = lq
        self.saturate = saturate
        self.u_prev = np.asarray(scenario.u_before, float).copy()
        self.label = None
        self.switches = []  # (t, from_label, to_label)
        self.end = None  # why the policy ended the run (returned None), see run_closed_loop
        self.n_plant = problem.n_plant  # the LQ sees the plant's states, not the delay buffer

    def _run_lq(self, t, x, label):
        if self.lq is None:
            return None
        x = np.asarray(x, float)[:self.n_plant]
        if self.label is None or not self._is_lq(self.label):
            self.lq.reset_bumpless(x, self.u_prev)
        return self._commit(t, label, self.lq.control(x, self.saturate))

    @staticmethod
    def _is_lq(label):
        return label == LQ_LABEL or label.startswith("backup:")

    def _commit(self, t, label, u):
        if label != self.label:
            self.switches.append((t, self.label, label))
        self.label = label
        self.u_prev = np.asarray(u, float).reshape(-1).copy()
        return self.u_prev.copy()

    @property
    def phase_index(self):
        return self.tracker.stage


class NearestRegion:
    """Least-violated region of a law (scaled row violations), for states just outside it.

    Parameters
    ----------
    law : pwactl.law.table.PiecewiseAffineLaw
    sx : numpy.ndarray
        State scale of :class:`pwactl.scaling.Scaling` (``x = cx + sx z``).
    """

    def __init__(self, law, sx):
        from pwactl.geometry.polytope import PolytopeStack

        st = law.regions
        norm = np.linalg.norm(st.rows * np.asarray(sx, float)[None, :], axis=1)
        norm[norm == 0.0] = 1.0
        self.scaled = PolytopeStack(st.rows / norm[:, None], st.b / norm, st.offsets)
        self.law = law

    def __call__(self, x):
        """``(region, violation)``: the region whose largest scaled row violation is least."""
        from pwactl.geometry.batch import stack_margins

        if len(self.scaled) == 0:
            return -1, np.inf
        worst = stack_margins(self.scaled, x)[0]
        r = int(np.argmin(worst))  # first minimum: regions are in ascending layer order
        return r, float(worst[r])

    def u(self, r, x):
        from pwactl.law.table import law_inputs

        return law_inputs(self.law, np.array([r]), np.asarray(x, float).reshape(1, -1))[0]


class PhaseSupervisor(_Policy):
    """Back-up LQ / explicit law per phase / final LQ (paper Sections 4-6).

    Parameters
    ----------
    problem : pwactl.model.Problem
    scenario : pwactl.sim.scenario.Scenario
    controller : object
        Anything with ``evaluate(X, phase=name) -> result`` with ``result.u`` and ``result.region``.
    lq : pwactl.sim.lq.AccelerationLQ or None
        None: no back-up; the run ends outside ``K_N`` and after the last target.
    saturate : callable
        Input saturation of the LQ; ``phase_saturations`` (name -> callable) for the laws.
    hold_distance : float
        Keep an active law within this distance outside ``K_N`` (:data:`HOLD_DISTANCE`;
        needs ``controller.laws``; 0 disables).
    """

    def __init__(self, problem, scenario, controller, lq, saturate, phase_saturations=None,
                 hold_distance=HOLD_DISTANCE):
        super().__init__(problem, scenario, lq, saturate)
        self.controller = controller
        self.phase_saturations = phase_saturations or {}
        self.hold_distance = float(hold_distance)
        self._nearest = {}
        self.held = 0  # samples where a law was held just outside K_N
        self.problem = problem

    def _hold(self, phase, x):
        """The law's input at a state just outside K_N, or None."""
        laws = getattr(self.controller, "laws", None)
        if self.hold_distance <= 0 or laws is None or not hasattr(laws.get(phase), "regions"):
            return None
        if phase not in self._nearest:
            from pwactl.scaling import Scaling

            self._nearest[phase] = NearestRegion(laws[phase], Scaling.from_problem(self.problem).sx)
        near = self._nearest[phase]
        r, dist = near(x)
        if r < 0 or dist > self.hold_distance:
            return None
        self.held += 1
        return near.u(r, x)

    def __call__(self, t, x):
        self.tracker.update(t, x)
        if self.tracker.done:
            if self.lq is None:
                self.end = {"reason": "targets reached"}
            return self._run_lq(t, x, LQ_LABEL)
        phase = self.tracker.phase
        res = self.controller.evaluate(np.asarray(x, float)[None, :], phase=phase)
        region = int(np.asarray(res.region).reshape(-1)[0])
        u = np.asarray(res.u, float).reshape(1, -1)[0]
        if region < 0 or not np.all(np.isfinite(u)):
            u = self._hold(phase, x) if self.label == law_label(phase) else None
            if u is None:
                if self.lq is None:
                    self.end = {"reason": "outside K_N", "phase": phase,
                                "x": np.asarray(x, float).tolist()}
                return self._run_lq(t, x, backup_label(phase))
        sat = self.phase_saturations.get(phase, self.saturate)
        return self._commit(t, law_label(phase), sat(u))


class LQOnly(_Policy):
    """The acceleration LQ from t = 0 (bumpless from the input held before t = 0)."""

    def __call__(self, t, x):
        self.tracker.update(t, x)
        return self._run_lq(t, x, LQ_LABEL)


class ExistingStrategy(_Policy):
    """Hold ``scenario.existing_torque`` for ``scenario.existing_hold_time``, then the LQ (bumpless)."""

    HOLD_LABEL = "hold"

    def __init__(self, problem, scenario, lq, saturate):
        super().__init__(problem, scenario, lq, saturate)
        self.u_hold = np.full(problem.m, scenario.existing_torque)
        self.t_hold = scenario.existing_hold_time
        self.half_sample = 0.5 * scenario.Ts

    def __call__(self, t, x):
        self.tracker.update(t, x)
        if t + self.half_sample < self.t_hold:  # sample instants: hold round(t_hold/Ts) samples
            return self._commit(t, self.HOLD_LABEL, self.saturate(self.u_hold))
        return self._run_lq(t, x, LQ_LABEL)
