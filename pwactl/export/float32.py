"""Single-precision tables: rounding a law to float32 and the resulting error bound.

``pwactl export --float32`` stores every table entry (hyperplanes, feedback
gains, box) as a C ``float`` and computes in ``double``.  The exported code is
then *exactly* the controller of the rounded law (the search tree is built on
the rounded law), and the rounded law differs from the double one by at most
one float32 rounding (relative ``2**-24``) per entry:

- a row test ``a'x - b`` (unit-norm ``a``) moves by at most
  ``2**-24 (||x||_2 + |b|)``, so regions can only differ for states that close
  to a facet;
- ``u = F x + G`` moves by at most ``(2**-24 + (n+2) 2**-53) (|F| |x| + |G|)``
  componentwise (the second term covers the double-precision evaluation).
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.polytope import PolytopeStack
from pwactl.law.table import PiecewiseAffineLaw

__all__ = ["FLOAT32_UNIT", "round_law_float32", "float32_row_bound", "float32_u_bound",
           "round_box_outward"]

FLOAT32_UNIT = 2.0 ** -24
"""Unit roundoff of IEEE single precision (round to nearest)."""


def _f32(a):
    return np.asarray(a, dtype=np.float64).astype(np.float32).astype(np.float64)


def round_law_float32(law: PiecewiseAffineLaw) -> PiecewiseAffineLaw:
    """The law with regions, ``F`` and ``G`` rounded to float32 (held as float64)."""
    st = law.regions
    regions = PolytopeStack(_f32(st.rows), _f32(st.b), st.offsets)
    return PiecewiseAffineLaw(phase=law.phase, regions=regions, F=_f32(law.F), G=_f32(law.G),
                              layer=law.layer, mode=law.mode, piece=law.piece,
                              successor=law.successor)


def round_box_outward(lo, hi):
    """``(lo, hi)`` rounded outward to float32-representable values (as float64)."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    lo32 = lo.astype(np.float32)
    hi32 = hi.astype(np.float32)
    lo32 = np.where(lo32.astype(np.float64) > lo, np.nextafter(lo32, np.float32(-np.inf)), lo32)
    hi32 = np.where(hi32.astype(np.float64) < hi, np.nextafter(hi32, np.float32(np.inf)), hi32)
    return lo32.astype(np.float64), hi32.astype(np.float64)


def float32_row_bound(X, max_abs_b):
    """Bound on the change of any row test ``a'x - b`` at the states ``X``: (N,)."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    return FLOAT32_UNIT * (np.linalg.norm(X, axis=1) + max_abs_b)


def float32_u_bound(law: PiecewiseAffineLaw, X, region):
    """Componentwise bound on ``|u_float32 - u_double|`` for states ``X`` in ``region``: (N, m).

    Rows with ``region < 0`` get NaN.
    """
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    region = np.asarray(region, dtype=np.int64)
    n = X.shape[1]
    out = np.full((X.shape[0], law.G.shape[1]), np.nan)
    ok = region >= 0
    r = region[ok]
    mag = np.einsum("kij,kj->ki", np.abs(law.F[r]), np.abs(X[ok])) + np.abs(law.G[r])
    out[ok] = (FLOAT32_UNIT + (n + 2) * 2.0 ** -53) * mag
    return out
