"""Warm-up of a process that will solve the law's mp-QPs.

Imported by the forkserver of the local workers (the ``preload`` of
:class:`pwactl.law.region_law.LawDuringSynthesis`): it solves one tiny
explicit MPC (a triple integrator), so that the solver's numba kernels are
loaded from numba's cache (or compiled) and its lazy imports are done once,
in the forkserver.
Every worker forked from it starts with them; without it each worker pays
the same fraction of a second again on its first piece.
"""

from __future__ import annotations

import numpy as np

from pwactl.law.linear_mpc import condensed_mpqp
from pwactl.law.mpqp import solve_mpqp

__all__ = ["warm_up"]


def warm_up() -> int:
    """Solve the triple-integrator explicit MPC of horizon 4; returns its region count.

    Three states, not two: the solver reduces a polygon's rows without LPs, so a 2-D
    problem leaves the kernels of the general case (ray shooting, bounding boxes,
    redundancy LPs, facet frames) unloaded, and each worker loaded them on its first
    piece (about 60 ms).  Horizon 4 also reaches the scan of the regions found."""
    A = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    B = np.array([[0.1], [0.5], [1.0]])
    problem = condensed_mpqp(A, B, np.eye(3), 1.0, np.eye(3), 4, -5.0, 5.0, -1.0, 1.0)
    return len(solve_mpqp(*problem).regions)


warm_up()
