"""Point location in an ordered list of polytopes: which region holds x (first hit wins).

Regions are searched in their stored order, which for a
:class:`~pwactl.law.table.PiecewiseAffineLaw` is ascending layer, so the
first region containing ``x`` is one of the lowest layer — the
minimum-time choice.  ``x`` is in region ``r`` when
``A_r x <= b_r + CONTAIN_TOL`` (rows have unit norm).  The controller applies
this test in the problem's scaled coordinates (:mod:`pwactl.locate.frame`:
the regions' rows unit-norm in ``z``, the states mapped to ``z``), so that
``CONTAIN_TOL`` is the same distance on every axis.

:func:`locate_sequential` is the reference: regions in order, each tested
against the points not yet located.  Simple and obviously right; O(N R).
The fast structure for batches and for the exported C code is the search
tree of :mod:`pwactl.locate`, which gives the same answers;
:class:`SequentialLocator` stands in for it where it cannot be built (a law
with unbounded regions).
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.polytope import PolytopeStack
from pwactl.geometry.tolerances import CONTAIN_TOL

__all__ = ["locate_sequential", "SequentialLocator"]


def locate_sequential(regions: PolytopeStack, X, tol: float = CONTAIN_TOL) -> np.ndarray:
    """Reference point location: the first region (in order) containing each point.

    Parameters
    ----------
    regions : PolytopeStack
    X : array_like, shape (N, n)
    tol : float
        Containment slack (``CONTAIN_TOL``).

    Returns
    -------
    numpy.ndarray of int64, shape (N,)
        Region index, -1 where no region contains the point.
    """
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    out = np.full(X.shape[0], -1, dtype=np.int64)
    todo = np.arange(X.shape[0])
    for r in range(len(regions)):
        if todo.size == 0:
            break
        s, e = regions.offsets[r], regions.offsets[r + 1]
        inside = np.all(X[todo] @ regions.rows[s:e].T <= regions.b[s:e] + tol, axis=1)
        out[todo[inside]] = r
        todo = todo[~inside]
    return out


class SequentialLocator:
    """:func:`locate_sequential` behind the ``locate(X)`` / ``locate_scaled(Z)`` interface of a
    search tree.

    ``frame`` (a :class:`pwactl.locate.frame.LocateFrame`, optional): containment is tested
    in its coordinates, as the search tree does; ``regions`` are in the user's units."""

    def __init__(self, regions: PolytopeStack, tol: float = CONTAIN_TOL, frame=None):
        self.regions = regions
        self.frame = frame
        self.scaled_regions = regions if frame is None else frame.stack(regions)
        self.tol = tol

    def to_z(self, X):
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        return X if self.frame is None else self.frame.to_z(X)

    def locate(self, X) -> np.ndarray:
        return self.locate_scaled(self.to_z(X))

    def locate_scaled(self, Z) -> np.ndarray:
        return locate_sequential(self.scaled_regions, Z, self.tol)
