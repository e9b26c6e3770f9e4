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

import time
from dataclasses import replace

import numpy as np

from pwactl.export.bound_refs import reference_bounds
from pwactl.export.float32 import rounded_law
from pwactl.geometry.polytope import PolytopeStack
from pwactl.locate.frame import LocateFrame, problem_scaling

__all__ = ["float32_laws", "float32_room"]


def float32_laws(problem, laws):
    """``{phase: law}`` rounded as ``pwactl export --float32`` rounds them, regions in ``x``."""
    frame = LocateFrame.of_scaling(problem_scaling(problem))
    out = {}
    for name, law in laws.items():
        law_z = replace(law, regions=frame.stack(law.regions), geometry=None)
        rounded, _ = rounded_law(law_z, reference_bounds(law_z, problem, frame), frame,
                                 problem)
        z = rounded.regions
        Ax = z.rows / frame.scale
        bx = z.b + Ax @ frame.centre
        out[name] = replace(rounded, regions=PolytopeStack(Ax, bx, z.offsets))
    return out


def float32_room(problem, laws, rounded):
    """Per phase with a law, the check ``float32_margin``: the phase's ``margin`` exceeds the
    most the float32 tables moved a region row inward (scaled units).

    The rounding keeps every state the float tables accept inside the double law's accepted
    set, so it moves rows inward by up to ``|a - a32|_1`` over the frame's reach (about
    ``n 2**-24``).  A law steers its successor ``margin`` inside its successor's rows; with a
    smaller margin (a phase without one steers onto the rows) a successor on a row lies
    outside the float32 region, and the C code reports it outside ``K_N`` while the exact
    checks, which resolve ``VERIFY_TOL`` = 1e-7, cannot see a move of 2e-8.  (Found by an
    independent test: such a closed loop of the float32 C stalled; ``verify --float32``
    passed.)"""
    from .report import CheckResult, Failure

    frame = LocateFrame.of_scaling(problem_scaling(problem))
    margins = {ph.name: float(ph.synthesis.margin) for ph in problem.phases}
    out = []
    for name, law in laws.items():
        t0 = time.perf_counter()
        z = frame.stack(law.regions)
        # the rounded offsets, back in z (as the export holds them)
        bz = rounded[name].regions.b - (rounded[name].regions.rows @ frame.centre)
        moved = float(np.max(z.b - bz, initial=0.0))
        margin = margins.get(name, 0.0)
        room = margin - moved
        res = CheckResult("float32_margin", name, checked=1, items=1, worst_margin=room,
                          notes={"margin": margin, "largest_inward_move": moved})
        if moved > 0.0 and room <= 0:  # no row moved (an empty law): nothing to room
            res.failures.append(Failure(
                -1, f"the float32 tables move region rows inward by up to {moved:.2e} (scaled), "
                    f"more than the phase's margin {margin:.2e}: a successor the law puts on a "
                    f"region's row is outside the float32 region; give [phases.{name}.synthesis] "
                    f"margin above {moved:.0e}", what="set"))
        res.seconds = time.perf_counter() - t0
        out.append(res)
    return out
