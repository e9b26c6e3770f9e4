"""The plants of ``pwactl simulate``: the continuous PWA model of a ``zoh`` spec, or the map.

:class:`HybridPlant` integrates ``dx/dt = Ac_i x + Bc_i u + fc_i`` on ``D_i``;
:class:`DiscretePlant` steps ``x+ = A_i x + B_i u + f_i`` (a ``discrete`` spec);
:func:`plant_for` picks the one the spec describes.

The plant is integrated with :func:`scipy.integrate.solve_ivp`; every facet of
the active mode's domain is a terminal event, so a mode switch *inside* a
sample is located by root finding and integration restarts in the new mode.
The input is held constant over each sample (zero-order hold).  This is the
point of simulating the continuous model rather than the discrete one: the
discretization error and the mid-sample switches are visible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from pwactl.errors import SimulationError
from pwactl.geometry.tolerances import CONTAIN_TOL, ODE_ATOL, ODE_RTOL, REL_TOL

__all__ = ["ContinuousMode", "HybridPlant", "DiscretePlant", "SampleTrace", "plant_for",
           "MAX_SWITCHES_PER_SAMPLE"]

#: More mode switches than this inside one sample is reported as chattering (a resource bound).
MAX_SWITCHES_PER_SAMPLE = 50


@dataclass(frozen=True, eq=False)
class ContinuousMode:
    """One affine vector field on a polytopic domain ``{x : H x <= K}``."""

    name: str
    Ac: np.ndarray
    Bc: np.ndarray
    fc: np.ndarray
    H: np.ndarray
    K: np.ndarray

    def rate(self, x, u):
        """``dx/dt`` of this mode at ``x`` under input ``u``."""
        return self.Ac @ x + self.Bc @ u + self.fc

    def flow(self, x, u, dt):
        """The exact state after ``dt`` of this mode's flow from ``x`` with ``u`` held: the
        affine system's matrix exponential (what a ``zoh`` spec's discrete model is)."""
        n = x.size
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = self.Ac
        M[:n, n] = self.Bc @ u + self.fc
        E = expm(M * dt)
        return E[:n, :n] @ x + E[:n, n]


@dataclass(frozen=True, eq=False)
class SampleTrace:
    """The dense trajectory over one sample: times, states, mode index per point,
    and the switches that happened inside the sample as ``(t, from, to, facet_rate)``.

    ``facet_rate`` is the time derivative of the crossed facet's signed distance
    at the switch (for the powertrain's backlash edge, the relative speed of the two
    sides); None for the discrete map, whose switches happen at the samples.
    """

    t: np.ndarray
    x: np.ndarray
    mode: np.ndarray
    switches: tuple


class HybridPlant:
    """Continuous-time PWA plant built from a :class:`~pwactl.model.Problem`'s modes.

    Parameters
    ----------
    problem : pwactl.model.Problem
        Every mode must carry its continuous model ``Ac, Bc, fc``.
    points_per_sample : int
        Number of equally spaced output points per sample (besides the switch instants).

    Raises
    ------
    SimulationError
        When a mode has no continuous-time model.
    """

    def __init__(self, problem, points_per_sample=10):
        modes = []
        for md in problem.modes:
            if md.Ac is None or md.Bc is None or md.fc is None:
                raise SimulationError(
                    f"{problem.source}: modes.{md.name}: no continuous-time model (Ac, Bc, fc); "
                    "pwactl simulate integrates the continuous plant and needs it")
            modes.append(ContinuousMode(md.name, np.asarray(md.Ac, float), np.asarray(md.Bc, float),
                                        np.asarray(md.fc, float).reshape(-1),
                                        np.asarray(md.domain.A, float), np.asarray(md.domain.b, float)))
        self.modes = tuple(modes)
        self.n = problem.n
        self.m = problem.m
        self.points_per_sample = int(points_per_sample)

    # -- mode logic ---------------------------------------------------------------------
    def mode_at(self, x, u, hint=None):
        """Index of the mode active at ``x`` under ``u``.

        A mode qualifies when ``x`` lies in its (closed) domain; on a shared facet the
        mode whose vector field points into its own domain wins (the flow can then stay
        there), so the choice is the one the trajectory actually takes.  ``hint``
        (the current mode) is preferred when it qualifies equally well.
        """
        x = np.asarray(x, float)
        u = np.asarray(u, float).reshape(-1)
        best, best_score = None, np.inf
        order = range(len(self.modes)) if hint is None else [hint] + [
            i for i in range(len(self.modes)) if i != hint]
        for i in order:
            md = self.modes[i]
            slack = md.H @ x - md.K
            if np.any(slack > CONTAIN_TOL):
                continue
            active = slack > -CONTAIN_TOL
            if not np.any(active):
                return i  # interior point: unique
            # outward speed through the active facets: <= 0 means the flow stays inside
            score = float(np.max(md.H[active] @ md.rate(x, u)))
            if score < best_score - REL_TOL * (1.0 + abs(score)):
                best, best_score = i, score
        if best is None:
            raise SimulationError(f"state {x.tolist()} lies in no mode's domain")
        return best

    def rate(self, x, u, mode=None):
        """``dx/dt`` at ``x`` (mode found by :meth:`mode_at` unless given)."""
        i = self.mode_at(x, u) if mode is None else mode
        return self.modes[i].rate(np.asarray(x, float), np.asarray(u, float).reshape(-1))

    # -- integration ---------------------------------------------------------------------
    def step(self, x0, u, t0, Ts, mode_hint=None):
        """Integrate one sample of length ``Ts`` from ``(t0, x0)`` with ``u`` held constant.

        Returns
        -------
        x1 : numpy.ndarray
            State at ``t0 + Ts``.
        trace : SampleTrace
        """
        u = np.asarray(u, float).reshape(-1)
        x = np.asarray(x0, float).copy()
        t, t_end = float(t0), float(t0) + float(Ts)
        mode = self.mode_at(x, u, hint=mode_hint)
        ts, xs, ms, switches = [t], [x.copy()], [mode], []
        if mode_hint is not None and mode != mode_hint:
            # the last sample ended on the facet (the flow met it at the sample instant, no
            # event inside): the switch happens here, through the old mode's nearest facet
            old = self.modes[mode_hint]
            j = int(np.argmax(old.H @ x - old.K))
            switches.append((t, int(mode_hint), mode, float(old.H[j] @ old.rate(x, u))))
        grid = np.linspace(t, t_end, self.points_per_sample + 1)[1:]
        for _ in range(MAX_SWITCHES_PER_SAMPLE):
            md = self.modes[mode]
            events = [self._facet_event(md, j) for j in range(md.H.shape[0])]
            t_eval = grid[grid > t]
            sol = solve_ivp(lambda _t, y, md=md: md.Ac @ y + md.Bc @ u + md.fc, (t, t_end), x,
                            method="DOP853", t_eval=t_eval, events=events or None,
                            rtol=ODE_RTOL, atol=ODE_ATOL)
            if sol.status < 0:
                raise SimulationError(f"ODE integration failed in mode {md.name}: {sol.message}")
            ys = np.asarray(sol.y, float).reshape(self.n, -1)  # empty list if no t_eval point reached
            for tk, xk in zip(sol.t, ys.T):
                ts.append(float(tk))
                xs.append(xk.copy())
                ms.append(mode)
            if sol.status == 0:
                # no facet met up to t_end: the end state is the mode's exact flow (the
                # integrator's ~1e-11 would flip the layer of a state the law puts 1e-12
                # inside its successor's edge; an independent test saw steps lost so)
                x = md.flow(x, u, t_end - t)
                xs[-1] = x.copy()  # t_eval ends exactly at t_end
                break
            # a facet was hit: restart in the mode the flow enters
            j = next(k for k, te in enumerate(sol.t_events) if te.size)
            t = float(sol.t_events[j][0])
            x = sol.y_events[j][0].copy()
            facet_rate = float(md.H[j] @ md.rate(x, u))
            new = self.mode_at(x, u)
            if new == mode:  # grazing contact: the flow turns back inside
                new = self._other_side(x, u, mode)
            if new is None:
                raise SimulationError(f"trajectory leaves every mode's domain at t={t:.6g}, x={x.tolist()}")
            switches.append((t, mode, new, facet_rate))
            ts.append(t)
            xs.append(x.copy())
            ms.append(new)
            mode = new
            if t >= t_end:
                break
        else:
            raise SimulationError(f"more than {MAX_SWITCHES_PER_SAMPLE} mode switches in one sample "
                                  f"starting at t={t0:.6g} (chattering)")
        return x, SampleTrace(np.array(ts), np.array(xs), np.array(ms, dtype=np.int64), tuple(switches))

    def _other_side(self, x, u, mode):
        """Mode entered after leaving ``mode`` at ``x`` (excluding ``mode`` itself)."""
        best, best_score = None, np.inf
        for i, md in enumerate(self.modes):
            if i == mode:
                continue
            slack = md.H @ x - md.K
            if np.any(slack > CONTAIN_TOL):
                continue
            active = slack > -CONTAIN_TOL
            score = float(np.max(md.H[active] @ md.rate(x, u))) if np.any(active) else -np.inf
            if score < best_score:
                best, best_score = i, score
        return best

    @staticmethod
    def _facet_event(md, j):
        h, k = md.H[j].copy(), float(md.K[j])

        def leave(_t, y):
            return float(h @ y - k)

        leave.terminal = True
        leave.direction = 1.0
        return leave


class DiscretePlant:
    """The discrete PWA map ``x+ = A_i x + B_i u + f_i`` of a ``discrete`` spec.

    The mode of a state is the first mode, in spec order, whose closed domain holds it
    (within ``CONTAIN_TOL``); the previous mode is kept while it still holds it, so a state
    on a shared facet does not flip modes.  A mode switch is reported at the sample where
    the new mode first applies.
    """

    def __init__(self, problem):
        self.modes = tuple(problem.modes)
        self.n = problem.n
        self.m = problem.m

    def mode_at(self, x, u=None, hint=None):
        """Index of the mode whose dynamics apply at ``x`` (``u`` unused: no flow direction)."""
        x = np.asarray(x, float)
        order = range(len(self.modes)) if hint is None else [hint] + [
            i for i in range(len(self.modes)) if i != hint]
        for i in order:
            if self.modes[i].domain.contains_point(x, CONTAIN_TOL):
                return i
        raise SimulationError(f"state {x.tolist()} lies in no mode's domain")

    def step(self, x0, u, t0, Ts, mode_hint=None):
        """One sample of the map from ``(t0, x0)``; same return as :meth:`HybridPlant.step`."""
        x = np.asarray(x0, float)
        u = np.asarray(u, float).reshape(-1)
        mode = self.mode_at(x, hint=mode_hint)
        md = self.modes[mode]
        x1 = md.A @ x + md.B @ u + np.asarray(md.f, float).reshape(-1)
        switches = () if mode_hint is None or mode_hint == mode else (
            (float(t0), int(mode_hint), mode, None),)
        return x1, SampleTrace(np.array([float(t0), float(t0) + float(Ts)]), np.array([x, x1]),
                               np.array([mode, mode], dtype=np.int64), switches)


def plant_for(problem):
    """The plant ``problem`` describes: continuous for a ``zoh`` spec, the map otherwise."""
    if problem.discretization == "discrete":
        return DiscretePlant(problem)
    return HybridPlant(problem)
