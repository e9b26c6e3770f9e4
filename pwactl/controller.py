"""The on-line controller: the explicit laws of a result, evaluated at states.

``ctrl = pwactl.load("out.h5")`` gives a :class:`Controller`;
``ctrl.evaluate(X)`` returns the input, region, layer and phase for one state
or a batch.  Point location is first-hit in the stored region order
(ascending layer), so the lowest layer containing a state wins (minimum
time); see :mod:`pwactl.law.point_location`.  Containment is tested in the
problem's scaled coordinates (:mod:`pwactl.locate.frame`): a state is accepted
at most ``CONTAIN_TOL`` outside a region, in scaled units.  The input is the
region's law brought into the phase's admissible inputs
(:mod:`pwactl.locate.inputs`); a state in the phase's target has layer 0.
Batches use the phase's search tree (:mod:`pwactl.locate`, built on the first
batch of at least ``TREE_MIN_BATCH`` states, the same structure ``pwactl
export`` writes as C); smaller calls use the sequential search.  Both give the
same answers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.tolerances import CONTAIN_TOL
from pwactl.law.table import law_inputs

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
    Python ints.  Outside the controllable set and the target of every
    searched phase: ``u`` NaN, ``region = layer = phase = -1``.

    Attributes
    ----------
    u : numpy.ndarray
        The region's law ``F x + G`` where it is admissible, else its projection
        onto the phase's admissible inputs (clipped to the bounds for box inputs):
        never outside the input constraints.  NaN where no region holds the state
        (a state in the target but in no region).
    region : numpy.ndarray or int
        Index into the phase's law (``ctrl.laws[name].regions``), -1 where no region
        holds the state (or no admissible input exists there).
    layer : numpy.ndarray or int
        Steps to the phase's target: 0 for a state in the target (whether or not a
        region holds it), else the region's layer.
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
        self._tables = {}
        self._scaling = None

    @property
    def scaling(self):
        """The problem's scaled coordinates (:func:`pwactl.locate.frame.problem_scaling`)."""
        if self._scaling is None:
            from pwactl.locate.frame import problem_scaling

            self._scaling = problem_scaling(self.problem)
        return self._scaling

    @property
    def frame(self):
        """The coordinates of point location: the state part of :attr:`scaling`."""
        from pwactl.locate.frame import LocateFrame

        return LocateFrame.of_scaling(self.scaling)

    def phase_tables(self, phase):
        """The regions and the target of a phase in :attr:`frame` and its admissible inputs
        (:class:`PhaseTables`, built once)."""
        name = self._phase_name(phase)
        if name not in self._tables:
            self._tables[name] = PhaseTables(self.problem, self.laws[name], self.scaling)
        return self._tables[name]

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
                self._locators[name] = build_search_tree(self.laws[name], boxes=boxes,
                                                         frame=self.frame)
            except GeometryError:
                self._locators[name] = SequentialLocator(self.laws[name].regions,
                                                         frame=self.frame)
        return self._locators[name]

    def _phase_name(self, phase):
        if isinstance(phase, (bool, np.bool_)):
            raise TypeError(f"phase must be a name or an index, not {phase!r}")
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
            or target contains it — which phase is *active* is the supervisor's
            concern (``pwactl simulate``), not this method's.

        Returns
        -------
        EvalResult
        """
        if np.iscomplexobj(X):  # numpy would keep the real part, with a warning only
            raise TypeError("states must be real numbers, got a complex array")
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
        Z2 = self.frame.to_z(X2)
        for name in names:
            if todo.size == 0:
                break
            law, tables = self.laws[name], self.phase_tables(name)
            every = todo.size == N  # the whole batch in this phase: no gathers of it
            Zt, Xt = (Z2, X2) if every else (Z2[todo], X2[todo])
            if name in self._locators or todo.size >= TREE_MIN_BATCH:
                r = self.locator(name).locate_scaled(Zt)
            else:  # a few states (the supervisor's steps): no tree build for them
                r = tables.locate_sequential(Zt)
            hit = np.flatnonzero(r >= 0)
            all_hit = hit.size == r.size
            uh = law_inputs(law, r if all_hit else r[hit], Xt if all_hit else Xt[hit])
            uh, ok = tables.inputs.project(Zt if all_hit else Zt[hit], uh)
            r[hit[~ok]] = -1
            in_target = tables.in_target(Zt)
            covered = (r >= 0) | in_target
            if not ok.all():
                hit, uh = hit[ok], uh[ok]
            at = todo[hit] if not (every and hit.size == N) else slice(None)
            u[at] = uh
            region[todo] = np.where(covered, r, -1)
            layer[at] = law.layer[r[hit]]
            layer[todo[in_target]] = 0
            which[todo[covered]] = self.phase_names.index(name)
            todo = todo[~covered]
        if single:
            return EvalResult(u[0], int(region[0]), int(layer[0]), int(which[0]))
        return EvalResult(u, region, layer, which)


class PhaseTables:
    """One phase's law as evaluation needs it, in the controller's frame.

    Attributes
    ----------
    scaled_regions : PolytopeStack
        The law's regions in ``z`` (rows unit-norm there).
    target_A, target_b : numpy.ndarray
        The phase's target in ``z`` (no rows, i.e. no target test, for a law without a
        phase definition).
    inputs : AdmissibleInputs
        The phase's admissible inputs (unconstrained without a phase definition).
    """

    def __init__(self, problem, law, scaling):
        from pwactl.geometry.polytope import Polytope
        from pwactl.locate.frame import LocateFrame
        from pwactl.locate.inputs import AdmissibleInputs

        n, m, sc = problem.n, problem.m, scaling
        frame = LocateFrame.of_scaling(sc)
        self.scaled_regions = frame.stack(law.regions)
        ph = next((p for p in problem.phases if p.name == law.phase), None)
        if ph is None:
            self.target_A, self.target_b = np.zeros((0, n)), np.zeros(0)
            self.inputs = AdmissibleInputs(Polytope(np.zeros((0, n + m)), np.zeros(0)), n, m, sc)
        else:
            self.target_A, self.target_b = frame.rows(ph.target.A, ph.target.b)
            self.inputs = AdmissibleInputs(ph.constraints, n, m, sc)
        self.has_target = ph is not None
        self._pool = None
    def locate_sequential(self, Z):
        """First region holding each state of ``Z`` (frame coordinates), with the tree's and
        the C's row test on the same merged rows (compiled): the tree's answer for every
        state, at the tolerance's edge too (numpy's matrix product rounds differently, and
        gave another region there for 1 state in 6 exactly ``CONTAIN_TOL`` outside a facet)."""
        from pwactl.locate.hyperplanes import pool_hyperplanes
        from pwactl.locate.tree_kernel import locate_pool_sequential

        if self._pool is None:
            self._pool = pool_hyperplanes(self.scaled_regions)
        return locate_pool_sequential(self._pool, Z, CONTAIN_TOL)

    def in_target(self, Z):
        """True for the states (frame coordinates) in the phase's target, within
        ``CONTAIN_TOL`` (compiled; the exported C's test, in the same order)."""
        from pwactl.locate.tree_kernel import rows_hold

        return rows_hold(Z, self.target_A, self.target_b, CONTAIN_TOL)


def load(path) -> Controller:
    """Open a result file and return its :class:`Controller` (problem rebuilt from the file alone).

    Parameters
    ----------
    path : str or os.PathLike
        A result file written by ``pwactl synth`` / :func:`pwactl.build`.

    Returns
    -------
    Controller
        ``evaluate(X)`` gives the law at states; ``laws``, ``layers``, ``problem``,
        ``diagnostics`` and ``checks`` hold what the file stores.

    Raises
    ------
    pwactl.errors.ResultFileError
        When ``path`` is not a complete pwactl result of a supported schema.
    """
    from pwactl.store.reader import read_result

    res = read_result(path)
    return Controller(res.problem, res.laws, res.layers, res.attrs, res.law_geometry, res.checks)
