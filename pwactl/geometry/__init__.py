"""Polytopes, unions of polytopes and the small-LP core.

This package imports nothing else of pwactl.
"""

from .errors import GeometryError, SolverError
from .lp import LPResult, lp_counts, reset_lp_counts, solve_lp, solve_lp_ineq, solve_qp
from .polytope import Polytope, PolytopeStack
from .operations import (affine_image, bounding_box, chebyshev_ball, contains, empty_polytope,
                         intersect, is_empty, is_full_dim, minimal, overlaps, preimage,
                         remove_duplicate_rows)
from .projection import affine_image_general, eliminate, project
from .setdiff import covers, overlap_radius, set_difference, uncovered_point
from .merge import envelope, is_convex_union, merge_union
from .minkowski import minkowski_sum, pontryagin_difference, support
from .vertices import vertices
from .volume import VolumeEstimate, volume, volume_estimate
from .batch import first_containing, stack_contains_points
from . import tolerances

__all__ = ["Polytope", "PolytopeStack", "LPResult", "solve_lp", "solve_lp_ineq", "solve_qp",
           "lp_counts", "reset_lp_counts", "GeometryError", "SolverError", "tolerances",
           "affine_image", "bounding_box", "chebyshev_ball", "contains", "empty_polytope",
           "intersect", "is_empty", "is_full_dim", "minimal", "overlaps", "preimage",
           "remove_duplicate_rows", "affine_image_general", "eliminate", "project", "covers",
           "overlap_radius", "set_difference", "uncovered_point", "envelope", "is_convex_union",
           "merge_union", "minkowski_sum", "pontryagin_difference", "support", "vertices",
           "VolumeEstimate", "volume", "volume_estimate", "first_containing",
           "stack_contains_points"]
