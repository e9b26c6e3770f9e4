"""Exceptions raised by the geometry layer (it imports nothing else of pwactl)."""


class GeometryError(ValueError):
    """An operation was asked something that is not defined (wrong shapes, unbounded input)."""


class SolverError(RuntimeError):
    """An LP/QP backend failed on a problem it should have solved (all fallbacks tried)."""
