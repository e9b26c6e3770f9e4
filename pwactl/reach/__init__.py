"""Backward reachable (minimum-time) layers of PWA systems: pre-sets, pruning,
stop rules, checkpoints and resume, serial / process / dask execution.

Library entry points: :func:`synthesize` (a new run) and :func:`resume`
(continue a run directory).  See ``docs/reach.md``.
"""

from importlib import import_module

#: Public name -> the submodule that defines it.  Imported on first use (PEP 562), so that
#: ``pwactl.reach.executor`` can be imported, and its worker processes started, before
#: numpy, scipy and the geometry are (``pwactl synth`` starts its workers first).
_WHERE = {"Piece": "layers", "StepRow": "layers", "PhaseLayers": "layers",
          "SynthesisResult": "layers", "pre_set": "layers", "STEP_COLUMNS": "layers",
          "Progress": "progress", "format_table": "progress", "synthesize": "synthesis",
          "resume": "synthesis", "phase_order": "synthesis"}

__all__ = list(_WHERE)


def __getattr__(name):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted([*globals(), *__all__])
