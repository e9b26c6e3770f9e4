"""The explicit law as data: regions, affine feedback, layer order.

A :class:`PiecewiseAffineLaw` is what a controller runs for one phase:
on region ``r`` (polytope ``regions[r]``) apply ``u = F[r] @ x + G[r]``.
Regions are ordered by layer (ascending); where regions of different
layers overlap, the lowest layer wins (first hit in this order gives
minimum time).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.polytope import PolytopeStack

__all__ = ["PiecewiseAffineLaw", "region_geometry", "law_geometry"]


def region_geometry(P, cx=None, sx=None):
    """``(centre, radius, lo, hi)`` of a region: its Chebyshev ball and bounding box
    (±inf where unbounded), as the result file stores them; with the problem's scaling
    ``x = cx + sx z`` solved in ``z``, where the state axes have comparable ranges
    (:func:`~pwactl.geometry.ball_box.ball_and_box_in_frame`; the same ball, radius in
    state units, and box)."""
    from pwactl.geometry.ball_box import ball_and_box_in_frame
    from pwactl.geometry.operations import bounding_box, chebyshev_ball

    if cx is None or sx is None or P.n_rows == 0:
        centre, radius = chebyshev_ball(P)
        lo, hi = bounding_box(P)
        return centre, float(radius), lo, hi
    return ball_and_box_in_frame(P, cx, sx)


@dataclass(frozen=True, eq=False)
class PiecewiseAffineLaw:
    """One phase's explicit law.

    Attributes
    ----------
    phase : str
    regions : PolytopeStack
        R polytopes in x (dimension n), ordered by ``layer``.
    F : numpy.ndarray, shape (R, m, n)
    G : numpy.ndarray, shape (R, m)
    layer : numpy.ndarray of int64, shape (R,)
        Steps to the target from the region (>= 1).
    mode : numpy.ndarray of int64, shape (R,)
        Index into ``Problem.modes`` of the dynamics the law was computed for.
    piece : numpy.ndarray of int64, shape (R,)
        Index of the synthesized layer piece the region belongs to
        (flat index in the phase's list of pieces of that layer).
    successor : numpy.ndarray of int64, shape (R,)
        Index (within layer ``layer - 1``) of the piece the region maps into.
    geometry : tuple, optional
        ``(centre (R, n), radius (R,), lo (R, n), hi (R, n))``: the regions' Chebyshev
        balls and bounding boxes (:func:`region_geometry`), when they were computed with
        the law (on its workers); None: computed when the law is written.
    """

    phase: str
    regions: PolytopeStack
    F: np.ndarray
    G: np.ndarray
    layer: np.ndarray
    mode: np.ndarray
    piece: np.ndarray
    successor: np.ndarray
    geometry: tuple | None = None

    def __len__(self):
        return len(self.regions)


def law_geometry(law, scaling=None):
    """Chebyshev centre/radius and bounding box of every region of ``law``: the law's own
    :attr:`~pwactl.law.table.PiecewiseAffineLaw.geometry` when it carries it, else
    :func:`region_geometry` of each region (solved in the problem's
    scaled coordinates when ``scaling``, a :class:`pwactl.scaling.Scaling`, is given).

    Returns
    -------
    centre : (R, n) ndarray
    radius : (R,) ndarray
    lo, hi : (R, n) ndarray
        Bounding boxes (±inf where a region is unbounded).
    """
    R, n = len(law.regions), law.regions.dim
    if law.geometry is not None:  # computed with the law, on its workers
        centre, radius, lo, hi = law.geometry
        return (np.asarray(centre, dtype=np.float64).reshape(R, n),
                np.asarray(radius, dtype=np.float64).reshape(R),
                np.asarray(lo, dtype=np.float64).reshape(R, n),
                np.asarray(hi, dtype=np.float64).reshape(R, n))
    centre = np.zeros((R, n))
    radius = np.zeros(R)
    lo = np.zeros((R, n))
    hi = np.zeros((R, n))
    for r, P in enumerate(law.regions):
        centre[r], radius[r], lo[r], hi[r] = region_geometry(
            P, *((scaling.cx, scaling.sx) if scaling is not None else ()))
    return centre, radius, lo, hi
