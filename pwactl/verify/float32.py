"""The law ``pwactl export --float32`` runs, for ``pwactl verify --float32``.

The single-precision export rounds each region's rows (in the point-location frame
``z = (x - c) / s``, unit rows there) and the gains ``F``, ``G`` to float32, recomputes a
clipped law's bounds that reference successor rows from the rounded rows (the others stay
double: :mod:`pwactl.export.bound_refs`), and builds its search tree on the rounded rows, so the C code
is exactly the controller of the rounded law (:mod:`pwactl.export.float32`).  Verifying that
rounded law with the ordinary exact checks proves the claims of the float32 code itself,
not only its distance to the verified double law.  The rounded rows are mapped back to ``x``
in double (``a_z (x - c)/s <= b_z``), an error of order 1e-16 against ``VERIFY_TOL``.
"""

from __future__ import annotations

from dataclasses import replace

from pwactl.export.bound_refs import reference_bounds
from pwactl.export.float32 import rounded_law
from pwactl.geometry.polytope import PolytopeStack
from pwactl.locate.frame import LocateFrame, problem_scaling

__all__ = ["float32_laws"]


def float32_laws(problem, laws):
    """``{phase: law}`` rounded as ``pwactl export --float32`` rounds them, regions in ``x``."""
    frame = LocateFrame.of_scaling(problem_scaling(problem))
    out = {}
    for name, law in laws.items():
        law_z = replace(law, regions=frame.stack(law.regions), geometry=None)
        rounded, _ = rounded_law(law_z, reference_bounds(law_z, problem, frame), frame)
        z = rounded.regions
        Ax = z.rows / frame.scale
        bx = z.b + Ax @ frame.centre
        out[name] = replace(rounded, regions=PolytopeStack(Ax, bx, z.offsets))
    return out
