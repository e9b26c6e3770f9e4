"""The compiled problem: discrete-time PWA modes, constraints, phases.

This is what the spec compiles into (:func:`pwactl.load_spec`) and what
every later stage reads.  All sets are :class:`~pwactl.geometry.Polytope`;
all matrices are float64 numpy arrays.  Objects are frozen; nothing here
reads files.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from pwactl.geometry.polytope import Polytope

__all__ = ["Mode", "Cost", "CoverSet", "StopRules", "Phase", "Simulation", "Problem",
           "Uncertainty", "zoh_discretize"]


def zoh_discretize(Ac, Bc, fc, Ts):
    """Exact zero-order-hold discretization of ``dx/dt = Ac x + Bc u + fc``.

    Uses the matrix exponential of the augmented matrix
    ``[[Ac, Bc, fc], [0, 0, 0]] * Ts``, so the affine term is integrated
    exactly even when ``Ac`` is singular.

    Returns
    -------
    A, B, f : numpy.ndarray
        ``x[k+1] = A x[k] + B u[k] + f``.
    """
    Ac = np.asarray(Ac, dtype=np.float64)
    Bc = np.asarray(Bc, dtype=np.float64)
    fc = np.asarray(fc, dtype=np.float64).reshape(-1)
    n, m = Bc.shape
    M = np.zeros((n + m + 1, n + m + 1))
    M[:n, :n] = Ac
    M[:n, n:n + m] = Bc
    M[:n, n + m] = fc
    E = expm(M * Ts)
    return E[:n, :n].copy(), E[:n, n:n + m].copy(), E[:n, n + m].copy()


@dataclass(frozen=True, eq=False)
class Mode:
    """One affine dynamics ``x+ = A x + B u + f`` valid on ``domain``.

    ``Ac, Bc, fc`` hold the continuous-time model when the spec gave one
    (used by ``pwactl simulate``); they are ``None`` for discrete-only specs.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    f: np.ndarray
    domain: Polytope
    Ac: np.ndarray | None = None
    Bc: np.ndarray | None = None
    fc: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Cost:
    """Per-region one-step cost of the mp-QP, 2-norm:
    ``(x+ - x_ref)' P (x+ - x_ref) + (u - u_ref)' R (u - u_ref)``.

    ``Q`` is the stage weight on the current state (constant over a region's
    QP in u, kept for completeness and for the reported value); ``P`` is the
    terminal weight applied to the successor state.
    """

    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray


@dataclass(frozen=True, eq=False)
class CoverSet:
    """What a phase's "until it covers" rule must cover: exactly one of ``points``
    (k x n), ``box`` (a Polytope), ``phase`` (another phase's target) or ``polytope`` (a
    set of inequalities, or the convex hull of ``hull_points`` k x n, in H-representation)."""

    points: np.ndarray | None = None
    box: Polytope | None = None
    phase: str | None = None
    polytope: Polytope | None = None
    hull_points: np.ndarray | None = None

    @property
    def region(self):
        """The set to cover when it is a polytope of this phase (box, set or hull)."""
        return self.box if self.box is not None else self.polytope


@dataclass(frozen=True, eq=False)
class StopRules:
    """When to stop iterating a phase's layers (first rule that fires wins)."""

    max_steps: int | None = None
    max_regions: int | None = None
    time_limit: float | None = None
    until_converged: bool = True
    until_covers: CoverSet | None = None


@dataclass(frozen=True)
class SynthesisOptions:
    """How a phase's layers are computed (``[phases.NAME.synthesis]``).

    ``sliver_ratio``
        Drop a new candidate piece whose Chebyshev radius is below this
        fraction of the step's largest candidate's radius, unless it meets the
        phase's ``until_covers`` set.  ``0`` keeps every piece (the layers are
        then exact up to the row budget); a positive value trades completeness
        of ``K_j`` (it stays sound: every kept state still reaches the target
        within its layer index) for far fewer pieces and regions.
    ``max_rows``
        Row budget of a piece; pieces with more rows are replaced by an inner
        approximation (``pwactl/reach/simplify.py``).  None: ``12 n``.
    ``margin``
        Every state of a layer-j piece can be steered at least this far inside
        its successor piece (Euclidean distance in the scaled coordinates of
        :class:`pwactl.scaling.Scaling`, where the constraint box is
        ``[-1, 1]`` per axis); the law steers that deep too.  A closed loop
        whose one-step model error stays below it never leaves ``K_N`` (the
        discrete model vs. the continuous plant when a mode switches inside a
        sample).  ``0``: pieces are the exact pre-sets.
    ``law``
        The explicit law's form: ``"regions"``, the one-step mp-QP's critical regions
        of every piece (:mod:`pwactl.law.region_law`), or ``"clipped"`` (one input),
        one region per piece holding the QP's unconstrained minimiser clipped to the
        bounds of the piece's rows (:mod:`pwactl.law.clipped_law`): the same input at
        every state, in a table that grows with the pieces only.
    """

    sliver_ratio: float = 0.0
    max_rows: int | None = None
    margin: float = 0.0
    law: str = "regions"
    approx_depth: float | None = None
    row_growth: float = 3.0
    exact_steps: int = 0


def _readonly(a, shape=None):
    a = np.array(a, dtype=np.float64)
    if shape is not None:
        a = a.reshape(shape)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Uncertainty:
    """A phase's uncertain plant: every discrete model ``x+ = A x + B u + f + w`` with
    ``(A, B, f)`` in the convex hull of a mode's vertex models and ``w`` in the box
    ``[w_lo, w_hi]`` (state units).  Built by :func:`pwactl.uncertainty.compile_uncertainty`;
    the bound and its conservatism are described in ``docs/robust.md``.

    Attributes
    ----------
    parameters : dict
        name -> ``(lo, hi)``, the spec's parameter intervals (user values).
    disturbance_lo, disturbance_hi : numpy.ndarray, shape (n,)
        The spec's additive disturbance box per sample (0 where none).
    vertex_models : tuple
        Per mode index (``problem.modes`` order) a tuple of discrete ``(A, B, f)``: the
        model at each vertex of the parameter box (vertex ``v`` sets parameter ``j`` to
        its upper bound when bit ``j`` of ``v`` is set, parameters in ``parameters``
        order); the nominal ``(A, B, f)`` alone for a mode no uncertain parameter touches.
    gap_lo, gap_hi : numpy.ndarray, shape (n,)
        Bound of the distance between the discretised model at an interior parameter
        value and the vertex hull, over the phase's states and inputs (0 where exact).
    gap_levels : tuple
        How the gap bound converged: per grid level ``(points_per_axis, max_lo, max_hi)``,
        the grid's extreme errors per state before the safety margin (empty when the gap
        is exactly zero).
    """

    parameters: dict
    disturbance_lo: np.ndarray
    disturbance_hi: np.ndarray
    vertex_models: tuple
    gap_lo: np.ndarray
    gap_hi: np.ndarray
    gap_levels: tuple = ()

    def __post_init__(self):
        for name in ("disturbance_lo", "disturbance_hi", "gap_lo", "gap_hi"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))
        object.__setattr__(self, "vertex_models", tuple(
            tuple((_readonly(A), _readonly(B), _readonly(f, -1)) for A, B, f in models)
            for models in self.vertex_models))
        object.__setattr__(self, "parameters", {str(k): (float(lo), float(hi))
                                                for k, (lo, hi) in self.parameters.items()})
        object.__setattr__(self, "gap_levels", tuple(
            (int(g), _readonly(lo), _readonly(hi)) for g, lo, hi in self.gap_levels))

    @property
    def w_lo(self) -> np.ndarray:
        """Lower corner of the box ``W`` every robust check erodes by (disturbance + gap)."""
        return self.disturbance_lo + self.gap_lo

    @property
    def w_hi(self) -> np.ndarray:
        """Upper corner of ``W``."""
        return self.disturbance_hi + self.gap_hi


@dataclass(frozen=True, eq=False)
class Phase:
    """One synthesis phase.

    Attributes
    ----------
    constraints : Polytope
        All constraints in the joint space ``(x, u)`` of dimension ``n + m``:
        state bounds, input bounds, mixed inequalities, global and this
        phase's extras.
    X : Polytope
        The state-only rows of ``constraints`` (the constrained state space).
    U : Polytope
        The input-only rows of ``constraints``.
    uncertainty : Uncertainty or None
        The phase's uncertain plant (``[uncertainty]``, or the phase's own
        ``[phases.NAME.uncertainty]``); None for a nominal phase.
    """

    name: str
    modes: tuple[str, ...]
    constraints: Polytope
    X: Polytope
    U: Polytope
    target: Polytope
    cost: Cost
    stop: StopRules
    hands_over_to: str | None = None
    synthesis: SynthesisOptions = SynthesisOptions()
    uncertainty: Uncertainty | None = None


@dataclass(frozen=True, eq=False)
class Simulation:
    """The ``[simulation]`` section: scenario for ``pwactl simulate``.

    ``u0`` is the input held before t = 0 (the quasi-steady input, or the
    given one; None if the spec gave none); ``initial_condition`` the label of
    the initial condition, ``initial_mode`` the mode a quasi-steady condition
    was computed in; ``lq_mode`` the mode whose model the back-up LQ is
    designed on (None: not given).  ``options`` holds ``[simulation.options]``
    with numbers/expressions evaluated to float.
    """

    x0: np.ndarray
    t_end: float
    setpoints: dict = field(default_factory=dict)
    lq_Q: np.ndarray | None = None
    lq_R: np.ndarray | None = None
    lq_Qi: float | None = None
    options: dict = field(default_factory=dict)
    u0: np.ndarray | None = None
    initial_condition: str | None = None
    initial_mode: str | None = None
    lq_mode: str | None = None


@dataclass(frozen=True, eq=False)
class Problem:
    """A compiled spec.

    Attributes
    ----------
    states, inputs : tuple of str
    units : dict
        name -> unit string for states and inputs that declared one.
    Ts : float
        Sample time [s].
    modes : tuple of Mode
    phases : tuple of Phase, in order
    parameters : dict
        name -> float, after evaluation.
    simulation : Simulation or None
    spec_text, spec_hash, source : str
        The spec file's text, its SHA-256 hex digest and path.
    discretization : str
        ``"zoh"`` (modes carry ``Ac, Bc, fc``) or ``"discrete"``.
    description : str
        The spec's optional ``description``.
    input_delay : int
        ``[system] input_delay``: samples the plant applies each input late.  When > 0 the
        last ``m * input_delay`` states are the input buffer ``<input>_delay<j>`` (the
        inputs applied j samples ago, most recent first), ``modes`` are the augmented
        discrete models (no continuous ``Ac``: the plant is the delay-free system on the
        first ``n - m * input_delay`` states) and ``simulation.x0`` holds the plant state
        then the buffer.
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    units: dict
    Ts: float
    modes: tuple[Mode, ...]
    phases: tuple[Phase, ...]
    parameters: dict
    simulation: Simulation | None
    spec_text: str
    spec_hash: str
    source: str
    discretization: str = "zoh"
    description: str = ""
    input_delay: int = 0

    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def m(self) -> int:
        return len(self.inputs)

    @property
    def n_plant(self) -> int:
        """States of the plant itself (without the input-delay buffer)."""
        return self.n - self.m * self.input_delay

    def mode(self, name: str) -> Mode:
        for md in self.modes:
            if md.name == name:
                return md
        raise KeyError(name)

    def phase(self, name: str) -> Phase:
        for ph in self.phases:
            if ph.name == name:
                return ph
        raise KeyError(name)
