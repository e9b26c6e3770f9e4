"""Closed-loop simulation on the continuous-time hybrid plant (``pwactl simulate``).

:func:`simulate` runs a stored controller (the paper's supervisor: LQ back-up, the explicit
law of each phase, the LQ again) or a baseline on the continuous PWA plant, and returns a
:class:`SimulationResult` with the trace, events, metrics and the open-loop optimum.
"""

from .closed_loop import Trace, run_closed_loop
from .lq import AccelerationLQ
from .openloop import OpenLoopOptimum, minimum_time_open_loop
from .plant import HybridPlant
from .run import STRATEGIES, SimulationResult, simulate, simulate_problem
from .scenario import InputSaturation, Scenario
from .supervisor import ExistingStrategy, LQOnly, PhaseSupervisor, TargetTracker
from .sweep import default_cases, perturbed_problem, run_sweep

__all__ = ["simulate", "simulate_problem", "SimulationResult", "STRATEGIES", "HybridPlant",
           "AccelerationLQ", "Scenario", "InputSaturation", "PhaseSupervisor", "LQOnly",
           "ExistingStrategy", "TargetTracker", "Trace", "run_closed_loop", "OpenLoopOptimum",
           "minimum_time_open_loop", "run_sweep", "default_cases", "perturbed_problem"]
