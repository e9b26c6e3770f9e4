"""The on-line controller: the explicit laws of a result, evaluated at states.

``ctrl = pwactl.load("out.h5")`` gives a :class:`Controller`;
``ctrl.evaluate(X)`` returns the input, region, layer and phase for one state
or a batch.  Point location is first-hit in the stored region order
(ascending layer), so the lowest layer containing a state wins (minimum
time); see :mod:`pwactl.law.point_location`.  Batches use the phase's search
tree (:mod:`pwactl.locate`, built on the first batch of at least
``TREE_MIN_BATCH`` states, the same structure ``pwactl export`` writes as C);
smaller calls use the sequential search.  Both give the same answers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.law.point_location import locate_sequential

__all__ = ["Controller", "EvalResult", "load", "TREE_MIN_BATCH"]

#: Batches of at least this many states build (once per phase) and use the search tree;
#: smaller ones are located sequentially.  Both cost about the same per region: building the
#: tree ~10-20 ms, the sequential search ~0.05 us per state, so the build pays for itself
#: from a few 10^5 states on (the powertrain's contact phase: 20 s of build against 56 us
#: per state); a tree already built is used for any batch.
TREE_MIN_BATCH = 200_000


@dataclass(frozen=True, eq=False)
class EvalResult:
    """Result of :meth:`Controller.evaluate`.

    For a batch ``X`` of shape (N, n): ``u`` (N, m), ``region``, ``layer``,
    ``phase`` (N,) int64.  For one state of shape (n,): ``u`` (m,) and
    Python ints.  Outside the controllable set of every searched phase:
    ``u`` NaN, ``region = layer = phase = -1``.

    Attributes
    ----------
    u : numpy.ndarray
    region : numpy.ndarray or int
        Index into the phase's law (``ctrl.laws[name].regions``).
    layer : numpy.ndarray or int
        Steps to the phase's target.
    phase : numpy.ndarray or int
        Index into ``ctrl.phase_names``.
    """

    u: np.ndarray
    region: np.ndarray
    layer: np.ndarray
    phase: np.ndarray


class Controller:
    """Explicit piecewise-affine controller of all phases of one result.

    Build one with :func:`pwactl.load` (from a file) or directly from
    objects in memory.

    Parameters
    ----------
    problem : pwactl.model.Problem
    laws : dict of str to PiecewiseAffineLaw
    layers : dict of str to PhaseLayers, optional
    attrs : dict, optional
        Root attributes of the file (``schema_version``, ``pwactl_version``,
        ``spec_hash``, ``created``).
    law_geometry : dict, optional
        Per phase ``{"bbox_lo", "bbox_hi", ...}`` as stored in the file; bounding
        boxes are computed by LPs when absent.
    checks : dict or None, optional

    Attributes
    ----------
    phase_names : tuple of str
        Phases in spec order (``problem.phases``) that have a law; the index
        reported in :attr:`EvalResult.phase` refers to this tuple.
    diagnostics : dict of str to tuple of StepRow
    """

    def __init__(self, problem, laws, layers=None, attrs=None, law_geometry=None, checks=None):
        self.problem = problem
        self.laws = dict(laws)
        self.layers = dict(layers or {})
        self.attrs = dict(attrs or {})
        self.checks = checks
        self.law_geometry = dict(law_geometry or {})
        order = [ph.name for ph in problem.phases if ph.name in self.laws]
        order += [name for name in self.laws if name not in order]
        self.phase_names = tuple(order)
        self.diagnostics = {name: pl.diagnostics for name, pl in self.layers.items()}
        self._locators = {}

    def __repr__(self):
        sizes = ", ".join(f"{k}: {len(self.laws[k])} regions" for k in self.phase_names)
        return f"Controller({self.problem.name!r}; {sizes})"

    def locator(self, phase):
        """The (lazily built) point locator of a phase: its
        :class:`~pwactl.locate.SearchTree` (the structure ``pwactl export`` writes as C),
        or, for a law with unbounded regions, the sequential search
        (:class:`~pwactl.law.point_location.SequentialLocator`)."""
        from pwactl.geometry.errors import GeometryError
        from pwactl.law.point_location import SequentialLocator
        from pwactl.locate import build_search_tree

        name = self._phase_name(phase)
        if name not in self._locators:
            geo = self.law_geometry.get(name, {})
            boxes = None
            if geo.get("bbox_lo") is not None and geo.get("bbox_hi") is not None:
                boxes = (geo["bbox_lo"], geo["bbox_hi"])
            try:
                self._locators[name] = build_search_tree(self.laws[name], boxes=boxes)
            except GeometryError:
                self._locators[name] = SequentialLocator(self.laws[name].regions)
        return self._locators[name]

    def _phase_name(self, phase):
        if isinstance(phase, (int, np.integer)):
            if not 0 <= int(phase) < len(self.phase_names):
                raise KeyError(f"phase index {phase} out of range 0..{len(self.phase_names) - 1}")
            return self.phase_names[int(phase)]
        if phase not in self.laws:
            raise KeyError(f"no law for phase {phase!r}; phases: {', '.join(self.phase_names)}")
        return phase

    def evaluate(self, X, phase=None) -> EvalResult:
        """Evaluate the explicit law at one state or a batch.

        Parameters
        ----------
        X : array_like, shape (n,) or (N, n)
        phase : str or int, optional
            Evaluate in this phase only.  Without it every state is evaluated
            in the first phase, in spec order (:attr:`phase_names`), whose law
            contains it — which phase is *active* is the supervisor's concern
            (``pwactl simulate``), not this method's.

        Returns
        -------
        EvalResult
        """
        X = np.asarray(X, dtype=np.float64)
        single = X.ndim == 1
        X2 = np.atleast_2d(X)
        n, m = self.problem.n, self.problem.m
        if X2.ndim != 2 or X2.shape[1] != n:
            raise ValueError(f"states must have {n} coordinates ({', '.join(self.problem.states)}); "
                             f"got shape {X.shape}")
        N = X2.shape[0]
        u = np.full((N, m), np.nan)
        region = np.full(N, -1, dtype=np.int64)
        layer = np.full(N, -1, dtype=np.int64)
        which = np.full(N, -1, dtype=np.int64)
        names = self.phase_names if phase is None else (self._phase_name(phase),)
        todo = np.arange(N)
        for name in names:
            if todo.size == 0:
                break
            law = self.laws[name]
            if name in self._locators or todo.size >= TREE_MIN_BATCH:
                r = self.locator(name).locate(X2[todo])
            else:  # a few states (the supervisor's steps): no tree build for them
                r = locate_sequential(law.regions, X2[todo])
            hit = r >= 0
            idx, rr = todo[hit], r[hit]
            u[idx] = np.einsum("pij,pj->pi", law.F[rr], X2[idx]) + law.G[rr]
            region[idx] = rr
            layer[idx] = law.layer[rr]
            which[idx] = self.phase_names.index(name)
            todo = todo[~hit]
        if single:
            return EvalResult(u[0], int(region[0]), int(layer[0]), int(which[0]))
        return EvalResult(u, region, layer, which)


def load(path) -> Controller:
    """Open a result file and return its :class:`Controller` (problem rebuilt from the file alone).

    Raises
    ------
    pwactl.errors.ResultFileError
        When ``path`` is not a complete pwactl result of a supported schema.
    """
    from pwactl.store.reader import read_result

    res = read_result(path)
    return Controller(res.problem, res.laws, res.layers, res.attrs, res.law_geometry, res.checks)
