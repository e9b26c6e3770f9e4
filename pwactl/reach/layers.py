"""Minimum-time layers of a PWA system: the data classes and the one-step pre-set.

Layer ``L_0`` is the phase's target; layer ``L_j`` holds the states that reach
the target in ``j`` steps and not fewer, stored as convex pieces, each with
the mode applied in it and the index of the layer-``j-1`` piece it maps into.
``K_j`` is the union of ``L_0 .. L_j``.  Pieces of layer ``j`` may overlap
``K_{j-1}`` and each other; a first-hit search in layer order therefore gives
minimum time (see ``docs/reach.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.operations import intersect
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.projection import project

__all__ = ["Piece", "StepRow", "PhaseLayers", "SynthesisResult", "pre_set", "lifted_pre_set",
           "STEP_COLUMNS"]

#: Column names of the per-step diagnostics table, in order.
STEP_COLUMNS = ("step", "generated", "pruned", "merged", "pieces", "total_regions",
                "volume_fraction", "volume_method", "lps", "seconds")


@dataclass(frozen=True, eq=False)
class Piece:
    """One convex piece of a layer.

    Attributes
    ----------
    polytope : Polytope
        The piece, in state coordinates x (dimension n).
    layer : int
        Steps to the target (0 for target pieces).
    mode : int
        Index into ``Problem.modes`` of the dynamics used from this piece;
        -1 for layer-0 (target) pieces.
    successor : int
        Index, within layer ``layer - 1``, of the piece every state of this
        piece can be steered into with ``mode``; -1 for layer 0.
    """

    polytope: Polytope
    layer: int
    mode: int
    successor: int


@dataclass(frozen=True)
class StepRow:
    """Diagnostics of one completed step (one layer).

    Attributes
    ----------
    step : int
        Layer index j.
    generated : int
        Full-dimensional pre-sets computed in this step.
    pruned : int
        Of those, pieces wholly covered by ``K_{j-1}`` (dropped).
    merged : int
        Pieces absorbed by the other pieces of the same layer (wholly covered
        by ``K_{j-1}`` together with the layer's earlier pieces; dropped).
    pieces : int
        Pieces kept in layer j.
    total_regions : int
        Pieces in ``L_1 .. L_j`` (the regions the law will have).
    volume_fraction : float
        Volume of ``K_j ∩ X`` relative to the constraint set X.
    volume_method : str
        How ``volume_fraction`` was obtained (e.g. ``"mc:20000:seed=0"``).
    lps : int
        LPs/QPs solved in this step, summed over all workers.
    seconds : float
        Wall time of the step (summed over resumed sessions).
    approx_loss : float
        Largest estimated fraction of a kept piece's exact pre-set given up by
        the inner approximation of pieces with many facets (0.0: every piece
        exact; :mod:`pwactl.reach.simplify`).  Not part of the result file's
        diagnostics table (kept in the run manifest and the printed table).
    """

    step: int
    generated: int
    pruned: int
    merged: int
    pieces: int
    total_regions: int
    volume_fraction: float
    volume_method: str
    lps: int
    seconds: float
    approx_loss: float = 0.0


@dataclass(frozen=True, eq=False)
class PhaseLayers:
    """All layers of one phase.

    Attributes
    ----------
    phase : str
    layers : tuple of tuple of Piece
        ``layers[0]`` are the target pieces; ``layers[j]`` the pieces of L_j.
    diagnostics : tuple of StepRow
        One row per computed step (j = 1, 2, ...).
    stop_reason : str
        The stop rule that ended the phase: ``"converged"``, ``"covers"``,
        ``"max_steps"``, ``"max_regions"`` or ``"time_limit"``.
    handover : dict or None
        ``{"next": name, "holds": bool, "witness": list | None}`` for a phase
        that hands over to another: whether this phase's target lies in the
        next phase's ``K_N`` (witness: a target point outside it).
    """

    phase: str
    layers: tuple
    diagnostics: tuple
    stop_reason: str
    handover: dict | None = None

    @property
    def n_regions(self) -> int:
        """Number of pieces in layers 1..N (the law's regions)."""
        return sum(len(layer) for layer in self.layers[1:])


@dataclass(frozen=True, eq=False)
class SynthesisResult:
    """The layers of every phase of a problem (phases in the problem's order)."""

    problem: object
    phases: tuple

    def phase(self, name: str) -> PhaseLayers:
        for ph in self.phases:
            if ph.phase == name:
                return ph
        raise KeyError(name)


def lifted_pre_set(A, B, f, domain: Polytope, constraints: Polytope, target: Polytope) -> Polytope:
    """The lifted polytope ``{(x, u) : x ∈ domain, (x, u) ∈ constraints, A x + B u + f ∈ target}``.

    ``domain`` should already include the state constraints X.
    """
    n, m = np.asarray(B).reshape(len(f), -1).shape
    B = np.asarray(B, dtype=np.float64).reshape(n, m)
    rows_dom = np.hstack([domain.A, np.zeros((domain.n_rows, m))])
    rows_tgt = np.hstack([target.A @ A, target.A @ B])
    rhs_tgt = target.b - target.A @ f
    lifted = Polytope(np.vstack([rows_dom, rows_tgt]), np.concatenate([domain.b, rhs_tgt]))
    return intersect(lifted, constraints)


def pre_set(problem, phase, mode_index: int, target_piece) -> Polytope:
    """One-step pre-set of a target piece under one mode.

    ``Pre_i(P) = {x ∈ D_i ∩ X : ∃u, (x, u) ∈ phase.constraints, A_i x + B_i u + f_i ∈ P}``,
    the projection onto x of the lifted ``(x, u)`` polytope (Fourier–Motzkin
    with Chernikov pruning for the m eliminated inputs, then redundancy removal).

    Parameters
    ----------
    problem : pwactl.model.Problem
    phase : pwactl.model.Phase or str
    mode_index : int
        Index into ``problem.modes``.
    target_piece : Piece or Polytope

    Returns
    -------
    Polytope
        In minimal form; the canonical empty polytope when no state qualifies.
    """
    if isinstance(phase, str):
        phase = problem.phase(phase)
    P = target_piece.polytope if isinstance(target_piece, Piece) else target_piece
    md = problem.modes[mode_index]
    dom = intersect(md.domain, phase.X)
    lifted = lifted_pre_set(md.A, md.B, md.f, dom, phase.constraints, P)
    return project(lifted, list(range(problem.n)))
