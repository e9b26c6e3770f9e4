"""Backward reachable (minimum-time) layers of PWA systems: pre-sets, pruning,
stop rules, checkpoints and resume, serial / process / dask execution.

Library entry points: :func:`synthesize` (a new run) and :func:`resume`
(continue a run directory).  See ``docs/reach.md``.
"""

from .layers import STEP_COLUMNS, Piece, PhaseLayers, StepRow, SynthesisResult, pre_set
from .progress import Progress, format_table
from .synthesis import phase_order, resume, synthesize

__all__ = ["Piece", "StepRow", "PhaseLayers", "SynthesisResult", "pre_set", "synthesize",
           "resume", "phase_order", "Progress", "format_table", "STEP_COLUMNS"]
