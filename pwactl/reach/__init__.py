"""Backward reachable (minimum-time) layers of PWA systems: pre-sets (:mod:`.preset`), the
layer step (:mod:`.step`), stop rules, the driver loop with checkpoints and resume
(:mod:`.synthesis`).  See ``docs/reach.md``."""

from pwactl.results import STEP_COLUMNS, PhaseLayers, Piece, StepRow, SynthesisResult

from .preset import pre_set
from .progress import Progress, format_table
from .synthesis import phase_order, resume, synthesize

__all__ = ["synthesize", "resume", "phase_order", "pre_set", "Progress", "format_table",
           "Piece", "StepRow", "PhaseLayers", "SynthesisResult", "STEP_COLUMNS"]
