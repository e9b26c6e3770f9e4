"""Re-export: the scaling lives in :mod:`pwactl.scaling` (shared by reach and law)."""

from pwactl.scaling import Scaling

__all__ = ["Scaling"]
