"""The explicit law as data: regions, affine feedback, layer order.

A :class:`PiecewiseAffineLaw` is what a controller runs for one phase:
on region ``r`` (polytope ``regions[r]``) apply ``u = F[r] @ x + G[r]``,
clipped to the region's input bounds where the law has them (the compact
law of :mod:`pwactl.law.clipped_law`, one input).  Regions are ordered by
layer (ascending); where regions of different layers overlap, the lowest
layer wins (first hit in this order gives minimum time).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.polytope import PolytopeStack

__all__ = ["PiecewiseAffineLaw", "InputBounds", "clip_to_bounds", "law_inputs", "region_geometry", "law_geometry"]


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
class InputBounds:
    """The input bounds of a clipped law (one input), CSR by region.

    On region ``r`` the input is ``F[r] x + G[r]`` clipped from below by the largest
    of its lower bounds and from above by the smallest of its upper bounds, the rows
    ``offsets[r]:offsets[r+1]``: ``u >= F_b x + G_b`` where ``side = -1``,
    ``u <= F_b x + G_b`` where ``side = +1`` (user units).

    Attributes
    ----------
    F : numpy.ndarray, shape (K, n)
    G : numpy.ndarray, shape (K,)
    side : numpy.ndarray of int8, shape (K,)
    offsets : numpy.ndarray of int64, shape (R + 1,)
    """

    F: np.ndarray
    G: np.ndarray
    side: np.ndarray
    offsets: np.ndarray

    def rows_of(self, r):
        """``(F_b, G_b, side)`` of region ``r``."""
        a, b = int(self.offsets[r]), int(self.offsets[r + 1])
        return self.F[a:b], self.G[a:b], self.side[a:b]

    def __len__(self):
        return len(self.offsets) - 1


#: From this many states on, the law is evaluated by the compiled kernel
#: (:mod:`pwactl.law.clip_kernel`); smaller batches (the supervisor's single states) stay in
#: numpy and never load numba.  Both sum in the same order: the same inputs.
CLIP_KERNEL_MIN_BATCH = 20_000


def clip_to_bounds(bounds, region, X, U):
    """``U`` (N, 1) clipped to the bounds of ``region`` (N,) at the states ``X`` (N, n)."""
    off = bounds.offsets
    start, count = off[region], off[region + 1] - off[region]
    has = np.flatnonzero(count > 0)
    if has.size == 0:
        return U
    start, count = start[has], count[has]
    seg = np.repeat(np.arange(has.size), count)
    first = np.cumsum(count) - count
    rows = start[seg] + (np.arange(seg.size) - first[seg])
    Xs = X[has][seg]
    value = bounds.G[rows].copy()
    for j in range(X.shape[1]):  # G, then F_j x_j: the kernel's and the C's order
        value += bounds.F[rows, j] * Xs[:, j]
    lower = bounds.side[rows] < 0
    lo = np.maximum.reduceat(np.where(lower, value, -np.inf), first)
    hi = np.minimum.reduceat(np.where(lower, np.inf, value), first)
    out = U.copy()
    out[has, 0] = np.minimum(np.maximum(U[has, 0], lo), hi)
    return out


def law_inputs(law, region, X):
    """The law's input ``F x + G`` (clipped to the regions' bounds, if the law has
    them) at the states ``X`` (N, n) in the regions ``region`` (N,), before the
    projection onto the admissible inputs."""
    X = np.asarray(X, dtype=np.float64)
    region = np.asarray(region, dtype=np.int64)
    if region.size >= CLIP_KERNEL_MIN_BATCH:
        from pwactl.law.clip_kernel import law_kernel

        return law_kernel(law, region, X)
    U = law.G[region].copy()
    Fr = law.F[region]
    for j in range(X.shape[1]):  # G, then F_j x_j: the kernel's and the C's order
        U += Fr[:, :, j] * X[:, j, None]
    if law.bounds is not None and region.size:
        U = clip_to_bounds(law.bounds, region, X, U)
    return U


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
    bounds : InputBounds, optional
        A clipped law's input bounds per region (one input): the law on region ``r`` is
        ``F[r] x + G[r]`` clipped to them.  None: the affine law of an mp-QP's
        critical regions.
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
    bounds: InputBounds | None = None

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
