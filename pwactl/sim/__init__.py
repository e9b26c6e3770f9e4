"""Closed-loop simulation of a stored controller (``pwactl simulate``).

:func:`simulate` runs the phases' explicit laws (with the paper's LQ back-up where
``[simulation.lq]`` gives one) or a baseline on the spec's plant: the continuous PWA model
of a ``zoh`` spec, the discrete map of a ``discrete`` one (for a delay-aware result, the
delay-free plant recompiled from the spec text, applying the inputs late).  It returns a
:class:`SimulationResult` with the trace, events, metrics and the open-loop optimum.
"""

from .closed_loop import Trace, run_closed_loop
from .lq import AccelerationLQ
from .openloop import OpenLoopOptimum, minimum_time_open_loop
from .plant import DiscretePlant, HybridPlant, plant_for
from .recompile import delay_free
from .run import STRATEGIES, SimulationResult, simulate, simulate_problem
from .scenario import InputSaturation, Scenario
from .supervisor import ExistingStrategy, LQOnly, PhaseSupervisor, TargetTracker
from .sweep import default_cases, perturbed_problem, run_sweep, sweep_summary
from .sweep_grid import SweepGrid, grid_cases, run_sweep_grid

__all__ = ["simulate", "simulate_problem", "SimulationResult", "STRATEGIES", "HybridPlant",
           "DiscretePlant", "plant_for",
           "AccelerationLQ", "Scenario", "InputSaturation", "PhaseSupervisor", "LQOnly",
           "ExistingStrategy", "TargetTracker", "Trace", "run_closed_loop", "OpenLoopOptimum",
           "minimum_time_open_loop", "run_sweep", "default_cases", "perturbed_problem",
           "sweep_summary", "run_sweep_grid", "grid_cases", "SweepGrid", "delay_free"]
