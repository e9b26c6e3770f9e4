"""The results of a synthesis, read by every later layer (law, store, verify, simulate).

Layer ``L_0`` is a phase's target; layer ``L_j`` holds the states that reach the target in
``j`` steps and not fewer, as convex pieces, each with the mode applied in it and the index
of the layer-``j-1`` piece it maps into.  ``K_j`` is the union of ``L_0 .. L_j``.
"""

from __future__ import annotations

from dataclasses import dataclass

from pwactl.geometry.polytope import Polytope

__all__ = ["Piece", "StepRow", "PhaseLayers", "SynthesisResult", "STEP_COLUMNS"]

#: Column names of the per-step diagnostics table, in order.
STEP_COLUMNS = ("step", "generated", "pruned", "merged", "pieces", "total_pieces",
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
    total_pieces : int
        Pieces in ``L_1 .. L_j`` (each becomes one or more regions of the law).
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
    total_pieces: int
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
    def unreachable(self) -> bool:
        """No state of X outside the target reaches it in one step under U (every mode's
        pre-set of the target is empty or lies in the target): the phase converged with no
        piece, its law is empty."""
        return self.stop_reason == "converged" and self.n_pieces == 0

    @property
    def n_pieces(self) -> int:
        """Number of pieces in layers 1..N (not law regions: a piece's law has several)."""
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
