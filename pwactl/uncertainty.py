"""The compiled uncertain model: vertex models of a parameter box and the ZOH gap bound.

The plant may be any model whose named parameters lie in a box.  Each mode becomes its
discrete models at the box's 2^p vertices; the discrete model at an interior point is not
in their convex hull (the ZOH map is not multilinear in the parameters), so the distance is
bounded per state and added to the disturbance.  How, and how conservative: docs/robust.md.
Nothing here reads a spec: the spec layer hands in ``dynamics_at``, the discrete modes at
given parameter values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry import Polytope
from pwactl.geometry.ball_box import bounding_box
from pwactl.model import Uncertainty

__all__ = ["GRID_LEVELS", "CONVERGED_REL", "MIN_POINTS_PER_AXIS", "SAFETY_REL", "RICHARDSON_FACTOR", "MAX_GRID_POINTS",
           "MAX_PARAMETERS", "EXACT_REL", "box_vertices", "multilinear_weights", "GapModel",
           "GapLevel", "compile_uncertainty"]

#: points per axis of the nested grids the gap is evaluated on (each holds the previous)
GRID_LEVELS = (3, 5, 9, 17, 33, 65)
#: the refinement stops when no component of the bound moved by more than this fraction
CONVERGED_REL = 0.01
#: ... but not before this many points per axis (fewer when the grid would exceed
#: MAX_GRID_POINTS): coarse dyadic grids can sit still near an off-grid maximum (the
#: powertrain's lies at 45 % of an edge: the 3, 5 and 9 grids agree, 1 % below the sup)
MIN_POINTS_PER_AXIS = 17
#: the bound is the finest grid's maximum times (1 + SAFETY_REL), at least
SAFETY_REL = 0.10
#: ... and at least that maximum plus RICHARDSON_FACTOR times the last refinement's change
RICHARDSON_FACTOR = 3.0
#: no grid level with more points than this is evaluated
MAX_GRID_POINTS = 20000
#: at most this many uncertain parameters per box (2^p vertex models per mode)
MAX_PARAMETERS = 6
#: a discrete-time spec's gap is exactly zero when every grid error entry is below this
#: times the largest vertex-model entry (the model is multilinear in the parameters)
EXACT_REL = 1e-12


def box_vertices(lo, hi):
    """The ``2^p`` vertices of the box ``[lo, hi]`` (p,): row ``v`` takes ``hi[j]`` where
    bit ``j`` of ``v`` is set, ``lo[j]`` elsewhere."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    p = lo.size
    bits = (np.arange(2 ** p)[:, None] >> np.arange(p)[None, :]) & 1
    return np.where(bits == 1, hi, lo)


def multilinear_weights(t):
    """Convex weights ``lambda_v(t)`` of the box vertices for the unit-box point ``t``
    (rows of ``t``: points in [0, 1]^p), with ``sum_v lambda_v t_v = t`` (multilinear
    interpolation; ``lambda`` is 1 at its own vertex and 0 at the others)."""
    t = np.atleast_2d(np.asarray(t, float))
    p = t.shape[1]
    bits = (np.arange(2 ** p)[:, None] >> np.arange(p)[None, :]) & 1       # (V, p)
    factors = np.where(bits[None, :, :] == 1, t[:, None, :], 1.0 - t[:, None, :])
    return np.prod(factors, axis=2)                                         # (N, V)


@dataclass(frozen=True)
class GapLevel:
    """One grid level of the gap bound: points per axis, grid points, the grid maxima."""

    points_per_axis: int
    points: int
    max_lo: np.ndarray
    max_hi: np.ndarray


def _stack(model):
    A, B, f = model
    return np.hstack([np.asarray(A, float), np.asarray(B, float),
                      np.asarray(f, float).reshape(-1, 1)])


class GapModel:
    """The discrete models of one parameter box: vertex models and grid errors.

    Parameters
    ----------
    names : sequence of str
        The uncertain parameters, in the box's order.
    lo, hi : array_like, shape (p,)
    dynamics_at : callable
        ``dynamics_at({name: value})`` -> per mode (problem order) the discrete
        ``(A, B, f)`` at those parameter values (the others nominal or re-derived).
    touched : sequence of bool
        Per mode: does an uncertain parameter enter its dynamics.
    nominal : sequence of (A, B, f)
        The nominal discrete model of every mode.
    exact_if_multilinear : bool
        True for a discrete-time spec: an error that vanishes to round-off on the whole
        grid is taken as exactly zero.
    """

    def __init__(self, names, lo, hi, dynamics_at, touched, nominal, exact_if_multilinear):
        self.names = tuple(names)
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.touched = tuple(bool(t) for t in touched)
        self._dynamics_at = dynamics_at
        self._cache = {}
        self._denominator = 2 ** (len(GRID_LEVELS) + 1)
        vertices = box_vertices(self.lo, self.hi)
        corner = box_vertices(np.zeros(len(self.names)), np.ones(len(self.names)))
        at_vertex = [self._models_at_unit(c) for c in corner]
        self.vertex_models = tuple(
            tuple(at_vertex[v][i] for v in range(len(vertices))) if self.touched[i]
            else (tuple(nominal[i]),)
            for i in range(len(nominal)))
        self._vertex_stacks = [np.array([_stack(m) for m in self.vertex_models[i]])
                               if self.touched[i] else None for i in range(len(nominal))]
        self.exact = False
        if exact_if_multilinear:
            self.exact = self._is_multilinear()

    def _models_at_unit(self, t):
        key = tuple(int(round(v * self._denominator)) for v in t)
        hit = self._cache.get(key)
        if hit is None:
            values = dict(zip(self.names, (self.lo + np.asarray(t, float) * (self.hi - self.lo))
                              .tolist()))
            hit = tuple(self._dynamics_at(values))
            self._cache[key] = hit
        return hit

    def grid(self, per_axis):
        """Unit-box grid points with ``per_axis`` points per axis, (per_axis^p, p)."""
        axes = [np.linspace(0.0, 1.0, per_axis)] * len(self.names)
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(self.names))

    def errors(self, mode, per_axis):
        """``E(p) = M(p) - sum_v lambda_v(p) M_v`` of ``mode`` on a grid, (G, n, n + m + 1)."""
        return self._errors_at(mode, self.grid(per_axis), self._models_at_unit)

    def _errors_at(self, mode, t, models_at):
        lam = multilinear_weights(t)                                        # (G, V)
        hull = np.einsum("gv,vij->gij", lam, self._vertex_stacks[mode])
        true = np.array([_stack(models_at(tk)[mode]) for tk in t])
        return true - hull

    def _is_multilinear(self):
        """Every error below EXACT_REL of the model on the 5-point grid and at 16 points off
        every dyadic grid (a golden-ratio sequence), so that no periodic entry hides."""
        p = len(self.names)
        golden = (np.sqrt(5.0) - 1.0) / 2.0
        off = np.mod(np.arange(1, 17)[:, None] * golden ** np.arange(1, p + 1)[None, :], 1.0)

        def uncached(t):
            values = dict(zip(self.names, (self.lo + t * (self.hi - self.lo)).tolist()))
            return tuple(self._dynamics_at(values))

        for i, stacks in enumerate(self._vertex_stacks):
            if stacks is None:
                continue
            scale = max(1.0, float(np.abs(stacks).max()))
            worst = max(np.abs(self.errors(i, 5)).max(),
                        np.abs(self._errors_at(i, off, uncached)).max())
            if worst > EXACT_REL * scale:
                return False
        return True


def _interval_bound(E, z_lo, z_hi):
    """Per grid point and component, the range of ``E z`` over the box ``z_lo <= z <= z_hi``:
    ``(lower (G, n), upper (G, n))`` (interval arithmetic, exact for a box)."""
    a, b = E * z_lo[None, None, :], E * z_hi[None, None, :]
    return np.minimum(a, b).sum(axis=2), np.maximum(a, b).sum(axis=2)


def _joint_boxes(phase, modes, n):
    """Per mode of the phase, the bounding box of ``[x; u; 1]`` over (domain ∩ X) × U and the
    joint constraints; None for a mode whose part of the phase has no interior."""
    from pwactl.geometry.ball_box import is_empty

    boxes = {}
    m = phase.constraints.dim - n
    for i, md in enumerate(modes):
        if md.name not in phase.modes:
            continue
        lifted = np.hstack([md.domain.A, np.zeros((md.domain.n_rows, m))])
        P = Polytope(np.vstack([phase.constraints.A, lifted]),
                     np.concatenate([phase.constraints.b, md.domain.b]))
        if is_empty(P):
            continue
        lo, hi = bounding_box(P)
        boxes[i] = (np.append(lo, 1.0), np.append(hi, 1.0))
    return boxes


def gap_bound(model, phase, modes, n):
    """The gap box of one phase over its modes' (x, u) boxes, refined grid by grid.

    Returns ``(gap_lo, gap_hi, levels)`` with ``levels`` a tuple of :class:`GapLevel`.
    """
    zero = np.zeros(n)
    if model.exact:
        return zero, zero, ()
    boxes = {i: b for i, b in _joint_boxes(phase, modes, n).items() if model.touched[i]}
    if not boxes:
        return zero, zero, ()
    p = len(model.names)
    # round-off floor per component: the size of x+ itself times EXACT_REL
    floor = np.zeros(n)
    for i, (z_lo, z_hi) in boxes.items():
        z_abs = np.maximum(np.abs(z_lo), np.abs(z_hi))
        floor = np.maximum(floor, EXACT_REL * (np.abs(model._vertex_stacks[i]).max(axis=0)
                                               @ z_abs))
    levels = []
    for per_axis in GRID_LEVELS:
        if per_axis ** p > MAX_GRID_POINTS and levels:
            break
        lo_max, hi_max = zero.copy(), zero.copy()
        for i, (z_lo, z_hi) in boxes.items():
            low, up = _interval_bound(model.errors(i, per_axis), z_lo, z_hi)
            lo_max = np.minimum(lo_max, low.min(axis=0))
            hi_max = np.maximum(hi_max, up.max(axis=0))
        levels.append(GapLevel(per_axis, per_axis ** p, lo_max, hi_max))
        if len(levels) >= 2 and (per_axis >= MIN_POINTS_PER_AXIS
                                 or (2 * per_axis - 1) ** p > MAX_GRID_POINTS):
            prev = levels[-2]
            moved = np.maximum(np.abs(hi_max - prev.max_hi), np.abs(lo_max - prev.max_lo))
            size = np.maximum(hi_max, -lo_max)
            if np.all(moved <= CONVERGED_REL * size + floor):
                break
    last = levels[-1]
    change_hi = np.abs(last.max_hi - levels[-2].max_hi) if len(levels) >= 2 else last.max_hi
    change_lo = np.abs(last.max_lo - levels[-2].max_lo) if len(levels) >= 2 else -last.max_lo
    gap_hi = last.max_hi + np.maximum(SAFETY_REL * last.max_hi, RICHARDSON_FACTOR * change_hi)
    gap_lo = last.max_lo - np.maximum(SAFETY_REL * -last.max_lo, RICHARDSON_FACTOR * change_lo)
    return gap_lo, gap_hi, tuple(levels)


def compile_uncertainty(model, phase, modes, parameters, disturbance_lo, disturbance_hi):
    """The :class:`~pwactl.model.Uncertainty` of ``phase``.

    Parameters
    ----------
    model : GapModel or None
        The parameter box's models (None: disturbance only).
    phase : pwactl.model.Phase
    modes : tuple of pwactl.model.Mode
        Every mode of the problem (the nominal models).
    parameters : dict
        name -> (lo, hi).
    disturbance_lo, disturbance_hi : numpy.ndarray, shape (n,)

    Returns
    -------
    Uncertainty
    """
    n = len(disturbance_lo)
    if model is None:
        vertex = tuple(((md.A, md.B, md.f),) for md in modes)
        gap_lo = gap_hi = np.zeros(n)
        levels = ()
    else:
        vertex = model.vertex_models
        gap_lo, gap_hi, levels = gap_bound(model, phase, modes, n)
    return Uncertainty(parameters=dict(parameters), disturbance_lo=disturbance_lo,
                       disturbance_hi=disturbance_hi, vertex_models=vertex, gap_lo=gap_lo,
                       gap_hi=gap_hi, gap_levels=tuple(
                           (lv.points_per_axis, lv.max_lo.copy(), lv.max_hi.copy())
                           for lv in levels))
