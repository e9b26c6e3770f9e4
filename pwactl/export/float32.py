"""Single-precision tables: rounding a law to float32 and the resulting error bound.

``pwactl export --float32`` stores the hyperplanes, feedback gains and box of
a law as C ``float`` and computes in ``double``.  A clipped law's bounds are
mostly references to its successors' rows (:mod:`pwactl.export.bound_refs`):
those are then computed from the *rounded* rows, in double, and the rounded law
holds them recomputed so (:func:`rounded_law`).  The bounds left explicit stay
``double``: a bound ``u <= (b - a'(A x + f)) / a'B`` from a successor facet
nearly parallel to ``B`` has coefficients up to ~1e8 that cancel, so rounding
them to float32 moved the powertrain's input by up to 0.02 Nm at sampled states.
Rounding the unit row instead moves the successor's row test by ~1e-7 (well
inside the phase's margin), but the input at which the successor meets that
facet by up to 0.04 Nm on the powertrain (1e-4 of its range): the rounded
law's own claims are proven again by ``pwactl verify --float32``.  The
exported code is then *exactly* the controller of the rounded law (the search
tree is built on the rounded law), and the rounded law differs from the double
one by at most one float32 rounding (relative ``2**-24``) per rounded entry:

- a row test ``a'z - b`` (unit-norm ``a``) moves by at most
  ``2**-24 (||z||_2 + |b|)``, so regions can only differ for states that close
  to a facet;
- ``F x + G`` moves by at most ``e = (2**-24 + (n+2) 2**-53) (|F| |x| + |G|)``
  componentwise (the second term covers the double-precision evaluation), and a
  double bound row ``F_b x + G_b`` by its evaluation error
  ``(n+2) 2**-53 (|F_b| |x| + |G_b|)``, plus, for a recomputed one, the
  difference of the two bounds at ``x`` (:func:`float32_u_bound` with
  ``rounded``);
- a clipped law's input ``clip(F x + G, max lower, min upper)`` moves by at most
  the largest of those over the gain and the region's bound rows: ``max`` and
  ``min`` of values each moved by at most ``e_k`` move by at most ``max_k e_k``,
  and the clip is a composition of them.

The projection onto the admissible inputs that follows (box clipping; for one
input with mixed rows, the projection onto an interval in ``w = (u - cu) / su``)
is 1-Lipschitz and its tables stay double, so the bound holds for the returned
input too, wherever both precisions locate the same region.  What it does *not*
give: that the rounded law passes ``pwactl verify``'s checks (input and decrease
over whole pieces); only the distance to the verified double law is bounded.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pwactl.geometry.polytope import PolytopeStack
from pwactl.geometry.tolerances import CONTAIN_TOL
from pwactl.law.table import InputBounds, PiecewiseAffineLaw

__all__ = ["FLOAT32_UNIT", "round_law_float32", "rounded_law", "float32_row_bound",
           "float32_u_bound", "round_box_outward"]

FLOAT32_UNIT = 2.0 ** -24
"""Unit roundoff of IEEE single precision (round to nearest)."""


def _f32(a):
    return np.asarray(a, dtype=np.float64).astype(np.float32).astype(np.float64)


#: Bound on ``|z|`` (each axis) over the regions, in the frame's scaled coordinates: the
#: regions lie in the state constraints, which the frame maps into ``[-1, 1]``.
FRAME_REACH = 1.0 + 1e-3


def _rows_inward(A, b):
    """``(A32, b32)``, float32-representable, with ``{A32 z <= b32 + t} ⊆ {A z <= b + t}``
    on ``|z| <= FRAME_REACH``: ``a z <= a32 z + |a - a32|_1 FRAME_REACH``, so ``b32`` is
    ``b`` lowered by that and by the double evaluation's error, then rounded down.  A
    convex accepted set that stays inside the box on its boundary cannot leave it, so the
    inclusion holds everywhere."""
    A32 = _f32(A)
    n = A.shape[1] if A.ndim == 2 else 0
    shift = np.abs(A - A32).sum(axis=1) * FRAME_REACH
    shift += (n + 2) * 2.0 ** -53 * (np.abs(A32).sum(axis=1) * FRAME_REACH + np.abs(b))
    want = b - shift
    b32 = want.astype(np.float32)
    b32 = np.where(b32.astype(np.float64) > want, np.nextafter(b32, np.float32(-np.inf)), b32)
    return A32, b32.astype(np.float64)


def round_law_float32(law: PiecewiseAffineLaw) -> PiecewiseAffineLaw:
    """The law with regions, ``F`` and ``G`` rounded to float32 (held as float64); a
    clipped law's bound rows are kept as they are (double).  Region rows (in the frame's
    scaled coordinates, where the export rounds them) are rounded *inward*
    (:func:`_rows_inward`): every state the float tables accept, the double law accepts,
    so its verified claims hold there (``pwactl verify --float32`` proves them again)."""
    st = law.regions
    regions = PolytopeStack(*_rows_inward(st.rows, st.b), st.offsets)
    return PiecewiseAffineLaw(phase=law.phase, regions=regions, F=_f32(law.F), G=_f32(law.G),
                              layer=law.layer, mode=law.mode, piece=law.piece,
                              successor=law.successor, bounds=law.bounds)


def rounded_law(law_z, refs, frame, problem=None):
    """``(law, refs)``: the law ``pwactl export --float32`` runs, from ``law_z`` (regions in
    ``frame``'s coordinates) and its bound references (None: none): rows, ``F`` and ``G``
    rounded (:func:`round_law_float32`), every referenced bound recomputed from the
    rounded row it references (:func:`pwactl.export.bound_refs.bounds_from_rows`).  With
    ``problem``, a region law's offsets ``G`` are then moved back inside the phase's input
    rows (:func:`gains_inside_inputs`)."""
    from pwactl.locate.hyperplanes import pool_hyperplanes

    from .bound_refs import bounds_from_rows, merge_shift

    law = round_law_float32(law_z)
    if problem is not None and law.bounds is None:
        law = gains_inside_inputs(law, problem, frame)
    if refs is None:
        return law, None
    bounds, refs = bounds_from_rows(law, refs, frame, exact=law_z.regions,
                                    merge=merge_shift(pool_hyperplanes(law.regions)), float32=True)
    return replace(law, bounds=bounds), refs


def gains_inside_inputs(law32, problem, frame):
    """A rounded region law with each ``G`` moved so that ``u = F x + G`` keeps every input
    row of the phase on the region's accepted set, as the double law does.

    Rounding ``F`` and ``G`` to nearest moves ``u`` by a few units in the last place; where
    the double law's input touches a bound (it saturates on a face of the region), that
    left it up to 3e-7 outside (scaled), and ``verify --float32`` failed ``inputs``.  Per
    violated row ``[Cx Cu] (z, w) <= d`` (unit rows in the scaled coordinates verify uses)
    the scaled offset moves by the violation along ``-Cu`` (HiGHS LP over the accepted set,
    status checked; a row whose LP does not end optimal is left to ``verify``), and the new
    ``G`` is rounded in the direction of the move.  The regions' rows are not touched."""
    from pwactl.geometry.lp import solve_lp
    from pwactl.locate.frame import problem_scaling

    ph = next((p for p in problem.phases if p.name == law32.phase), None)
    if ph is None:
        return law32
    n, m = problem.n, problem.m
    sc = problem_scaling(problem)
    C = sc.joint_set(ph.constraints)
    rows = np.flatnonzero(np.any(C.A[:, n:] != 0, axis=1))
    if rows.size == 0:
        return law32
    Cx, Cu, d = C.A[rows, :n], C.A[rows, n:], C.b[rows]
    st = law32.regions
    F, G = np.asarray(law32.F), np.array(law32.G, dtype=np.float64)
    Fz = F * sc.sx[None, None, :] / sc.su[None, :, None]  # w = Fz z + Gz in scaled units
    for r in range(len(law32)):
        A, b = st.rows[st.offsets[r]:st.offsets[r + 1]], st.b[st.offsets[r]:st.offsets[r + 1]]
        if A.shape[0] == 0:
            continue
        b = b + CONTAIN_TOL  # the accepted set, where the claims must hold
        shift = np.zeros(m)
        for k in range(rows.size):
            Gz = (F[r] @ sc.cx + G[r] + shift * sc.su - sc.cu) / sc.su
            c = Cx[k] + Cu[k] @ Fz[r]
            res = solve_lp(-c, A, b, backend="highs")
            if res.status != "optimal":
                continue
            excess = -res.fun + Cu[k] @ Gz - d[k]
            if excess > 0:  # move along -Cu by the excess, plus the LP's own accuracy
                shift -= (excess + 1e-12) * Cu[k] / (Cu[k] @ Cu[k])
        if np.any(shift != 0):
            want = G[r] + shift * sc.su
            g32 = want.astype(np.float32)
            down = (shift < 0) & (g32.astype(np.float64) > want)
            up = (shift > 0) & (g32.astype(np.float64) < want)
            g32 = np.where(down, np.nextafter(g32, np.float32(-np.inf)), g32)
            g32 = np.where(up, np.nextafter(g32, np.float32(np.inf)), g32)
            G[r] = g32.astype(np.float64)
    return replace(law32, G=G)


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


def _affine_bound(F, G, X, unit=FLOAT32_UNIT):
    """``(unit + (n+2) 2**-53) (|F| |x| + |G|)`` at the states ``X``: (N, m) for ``F``
    (N, m, n), ``G`` (N, m); ``unit = 0``: the double evaluation's error alone."""
    n = X.shape[1]
    return (unit + (n + 2) * 2.0 ** -53) * (
        np.einsum("kij,kj->ki", np.abs(F), np.abs(X)) + np.abs(G))


def float32_u_bound(law: PiecewiseAffineLaw, X, region, rounded=None, unit=FLOAT32_UNIT):
    """Componentwise bound on ``|u_float32 - u_double|`` for states ``X`` in ``region``: (N, m).

    For a clipped law (``law.bounds``), the largest of that and its region's (double)
    bound rows' evaluation errors; with ``rounded`` (the law :func:`rounded_law` gives, its
    bounds recomputed from rounded rows), each bound's error also counts the difference of
    its two values at the state.  ``unit = 0`` with ``rounded`` the float64 export's law
    (``prepare_phase(...).law``): the same bound for the float64 code, whose gains are the
    stored ones.  Rows with ``region < 0`` get NaN.
    """
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    region = np.asarray(region, dtype=np.int64)
    out = np.full((X.shape[0], law.G.shape[1]), np.nan)
    ok = np.flatnonzero(region >= 0)
    r = region[ok]
    out[ok] = _affine_bound(law.F[r], law.G[r], X[ok], unit=unit)
    if rounded is not None and rounded.bounds is None:  # G moved back inside the inputs
        out[ok] += np.abs(rounded.G[r] - _f32(law.G[r]))
    if law.bounds is not None:
        other = None if rounded is None else rounded.bounds
        _widen_by_bounds(law.bounds, X, region, out, other)
    return out


def _widen_by_bounds(bounds: InputBounds, X, region, out, other=None):
    off = bounds.offsets
    for i in np.flatnonzero(region >= 0):
        a, b = off[region[i]], off[region[i] + 1]
        if b > a:
            x = np.broadcast_to(X[i], (b - a, X.shape[1]))
            e = _affine_bound(bounds.F[a:b, None, :], bounds.G[a:b, None], x, unit=0.0)[:, 0]
            if other is not None and other is not bounds:
                e = e + _affine_bound(other.F[a:b, None, :], other.G[a:b, None], x, unit=0.0)[:, 0]
                e = e + np.abs((bounds.F[a:b] - other.F[a:b]) @ X[i] + bounds.G[a:b] - other.G[a:b])
            out[i, 0] = max(out[i, 0], float(e.max()))
