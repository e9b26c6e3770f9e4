"""The robustness grid (``pwactl simulate --sweep-grid``): two parameters over a range.

The spec's ``[simulation.sweep.grid]`` names the two parameters (default: the first two of
``[simulation.sweep] parameters``), the relative range (default +-30 %) and the points per
axis (default 7).  Every grid point is one sweep case (:func:`pwactl.sim.sweep.run_cases`)
run with every strategy; :class:`SweepGrid` holds the rows and, per strategy, where the
last phase's target was reached and when.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.errors import SimulationError

from .sweep import run_cases, sweep_settings, sweep_strategies

__all__ = ["SweepGrid", "grid_cases", "run_sweep_grid"]


@dataclass(frozen=True, eq=False)
class SweepGrid:
    """A finished grid sweep.

    Attributes
    ----------
    parameters : tuple of str
        The two parameters: the first varies along axis 0 of every array, the second along
        axis 1.
    factors : numpy.ndarray, shape (points,)
        The relative factors (the same on both axes), ``1 - relative`` .. ``1 + relative``.
    values : tuple of numpy.ndarray
        The parameters' values at the factors.
    strategies : tuple of str
    rows : list of dict
        The sweep rows, point-major (axis 0 slowest), strategies in order; each also has
        ``index`` (i, j).
    success, target_time, contact_time : dict
        strategy -> array (points, points): reached (bool), first sample in the target
        [s] and contact time [s] (NaN where undefined).
    """

    parameters: tuple
    factors: np.ndarray
    values: tuple
    strategies: tuple
    rows: list
    success: dict
    target_time: dict
    contact_time: dict

    def counts(self):
        """``{strategy: (points reaching the target, points)}``."""
        return {s: (int(self.success[s].sum()), int(self.success[s].size))
                for s in self.strategies}


def grid_cases(problem, points=None, parameters=None, relative=None):
    """``(parameters, factors, cases)``: the grid's axes and one case per point.

    ``points``, ``parameters`` and ``relative`` override the spec's grid (an override of
    ``parameters`` makes a spec without a grid usable).
    """
    cfg = (sweep_settings(problem) or {}).get("grid") or {}
    names = tuple(parameters if parameters is not None else cfg.get("parameters") or ())
    if len(names) != 2:
        raise SimulationError(f"{problem.source}: simulation.sweep.grid: --sweep-grid needs two "
                              "parameters to vary; the spec names none (give [simulation.sweep] "
                              "parameters = [...] or [simulation.sweep.grid] parameters = "
                              "[a, b], docs/spec.md)")
    for name in names:
        if name not in problem.parameters:
            raise SimulationError(f"{problem.source}: sweep grid: unknown parameter {name!r}")
    points = int(cfg.get("points", 7) if points is None else points)
    rel = float(cfg.get("relative", 0.3) if relative is None else relative)
    if points < 2:
        raise SimulationError(f"sweep grid: points: expected at least 2, got {points}")
    if not 0 < rel < 1:
        raise SimulationError(f"sweep grid: relative: expected a value in (0, 1), got {rel:g}")
    factors = np.linspace(1 - rel, 1 + rel, points)
    par = problem.parameters
    cases = []
    for fa in factors:
        for fb in factors:
            cases.append((f"{names[0]} {fa - 1:+.0%}, {names[1]} {fb - 1:+.0%}",
                          {names[0]: par[names[0]] * fa, names[1]: par[names[1]] * fb}, None))
    return names, factors, cases


def run_sweep_grid(problem, controller, points=None, strategies=None, t_end=None, x0=None,
                   workers=1, parameters=None, relative=None):
    """Run the grid of :func:`grid_cases` with every strategy.

    Parameters
    ----------
    problem, controller
        As for :func:`pwactl.sim.sweep.run_sweep`.
    points : int, optional
        Points per axis (default: the spec's, else 7).
    strategies : sequence of str, optional
        Default: :func:`pwactl.sim.sweep.sweep_strategies`.
    t_end, x0 : optional
        Duration and initial state of every point (default: each perturbed spec's own).
    workers : int
        Local worker processes; the result does not depend on it.
    parameters, relative : optional
        Override the spec's grid axes and range.

    Returns
    -------
    SweepGrid
    """
    names, factors, cases = grid_cases(problem, points, parameters, relative)
    strategies = tuple(sweep_strategies(problem) if strategies is None else strategies)
    rows = run_cases(problem, controller, cases, strategies, t_end, x0, workers)
    p = factors.size
    shape = (p, p)
    success = {s: np.zeros(shape, bool) for s in strategies}
    target = {s: np.full(shape, np.nan) for s in strategies}
    contact = {s: np.full(shape, np.nan) for s in strategies}
    for k, r in enumerate(rows):
        i, j = divmod(k // len(strategies), p)
        r["index"] = [i, j]
        s = r["strategy"]
        success[s][i, j] = r["success"]
        if r["target_time"] is not None:
            target[s][i, j] = r["target_time"]
        if r["contact_time"] is not None:
            contact[s][i, j] = r["contact_time"]
    par = problem.parameters
    return SweepGrid(parameters=names, factors=factors,
                     values=tuple(par[n] * factors for n in names), strategies=strategies,
                     rows=rows, success=success, target_time=target, contact_time=contact)
