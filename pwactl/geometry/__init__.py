"""Polytopes, unions of polytopes and the small-LP core.

This package imports nothing else of pwactl.
"""

from .errors import GeometryError, SolverError
from .lp import LPResult, lp_counts, reset_lp_counts, solve_lp, solve_qp
from .polytope import Polytope, PolytopeStack
from . import tolerances

__all__ = ["Polytope", "PolytopeStack", "LPResult", "solve_lp", "solve_qp", "lp_counts",
           "reset_lp_counts", "GeometryError", "SolverError", "tolerances"]
