"""The stand-alone multi-parametric QP solver: ``solve_mpqp`` and its solution types.

:mod:`~pwactl.mpqp.solve` holds the entry point and the algorithm's description,
:mod:`~pwactl.mpqp.explore` the facet-stepping loop, :mod:`~pwactl.mpqp.regions` the
critical region of an active set; the compiled small LPs and region arithmetic are in
:mod:`~pwactl.mpqp.certified_lps` and :mod:`~pwactl.mpqp.region_geometry`, loaded by
:mod:`~pwactl.mpqp.compiled` from their ahead-of-time build (:mod:`~pwactl.mpqp.aot_build`)
or numba's JIT; the solution file of ``pwactl mpqp`` is :mod:`~pwactl.mpqp.solution_file`.
"""

from pwactl.mpqp.solve import CriticalRegion, MPQPSolution, solve_mpqp, validate_mpqp

__all__ = ["CriticalRegion", "MPQPSolution", "solve_mpqp", "validate_mpqp"]
