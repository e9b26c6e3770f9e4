"""Per-region LP checks: regions are full-dimensional, lie in their mode's domain
and the phase's state constraints, and the affine law respects the input and
mixed constraints everywhere on the region.

Each check is a pair ``items(ctx, phase) -> list`` and
``evaluate(ctx, phase, item) -> (margin, Failure | None[, notes])``; margins are
the worst slack of the tested rows in scaled coordinates (positive: holds):
distances in scaled state units for the domain and X, the constraint's own
scaled violation for the inputs (see :mod:`pwactl.verify.exact`).  A failure is reported
only when confirmed by an exact HiGHS LP and a witness checked by direct
evaluation (:mod:`pwactl.verify.exact`, tolerance ``VERIFY_TOL``).
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import chebyshev_ball
from pwactl.geometry.tolerances import MIN_RADIUS

from .clipped import clipped_inputs_evaluate, is_clipped
from .exact import exact_chebyshev, inside_depth, max_over
from .report import Failure

__all__ = ["regions_items", "regions_evaluate", "containment_evaluate", "inputs_evaluate"]


def regions_items(ctx, phase):
    """One item per law region."""
    return list(range(len(ctx.phases[phase].polys)))


def regions_evaluate(ctx, phase, r):
    """Region ``r`` is non-empty and full-dimensional (Chebyshev radius > MIN_RADIUS);
    its law is finite and of the right shape."""
    pd = ctx.phases[phase]
    n, m = ctx.problem.n, ctx.problem.m
    F, G = np.asarray(pd.law.F[r]), np.asarray(pd.law.G[r])
    if F.shape != (m, n) or G.shape != (m,) or not (np.all(np.isfinite(F)) and np.all(np.isfinite(G))):
        return -np.inf, Failure(r, f"law not finite or of wrong shape (F {F.shape}, G {G.shape})")
    if is_clipped(pd):
        Fb, Gb, side = pd.law.bounds.rows_of(r)
        if m != 1 or not (np.all(np.isfinite(Fb)) and np.all(np.isfinite(Gb))) \
                or not np.all(np.isin(side, (-1, 1))):
            return -np.inf, Failure(r, "clipped law's input bounds not finite, of wrong side, "
                                    f"or the system has {m} inputs (one needed)")
    centre, radius = chebyshev_ball(pd.polys[r])
    if radius <= MIN_RADIUS:  # confirm with the exact LP and the ball's centre evaluated
        centre, radius = exact_chebyshev(pd.polys[r])
        if np.all(np.isfinite(centre)) and np.isfinite(radius):
            radius = min(radius, -inside_depth(pd.polys[r], centre))
    margin = radius - MIN_RADIUS
    if radius <= MIN_RADIUS:
        what = "empty" if radius < 0 else "not full-dimensional"
        w = centre if np.all(np.isfinite(centre)) else None
        return margin, Failure(r, f"region is {what} (Chebyshev radius {radius:.3e})", w)
    if not np.isfinite(radius):
        return -np.inf, Failure(r, "region is unbounded", centre)
    return margin, None


def containment_evaluate(ctx, phase, r):
    """Region ``r`` lies in its mode's domain and in the phase's state constraints X,
    and its mode is one the phase may use."""
    pd = ctx.phases[phase]
    i = int(pd.law.mode[r])
    modes = ctx.problem.modes
    if not 0 <= i < len(modes):
        return -np.inf, Failure(r, f"mode index {i} is not a mode of the problem")
    md = modes[i]
    if md.name not in pd.phase.modes:
        return -np.inf, Failure(r, f"mode {md.name!r} is not one of the phase's modes {pd.phase.modes}")
    P = pd.polys[r]
    worst, fail, unconfirmed = np.inf, None, 0
    for label, S in ((f"domain of mode {md.name}", md.domain), ("state constraints X", pd.phase.X)):
        mg = max_over(P, S.A, S.b, box=pd.box(r), outer=pd.outer(r))
        unconfirmed += mg.unconfirmed
        if mg.failed and (fail is None or mg.value < worst):
            fail = Failure(r, f"leaves the {label} (row {mg.row}) by {-mg.value:.3e}",
                           _wit(mg.point))
        worst = min(worst, mg.value)
    return worst, fail, {"unconfirmed": unconfirmed}


def _input_rows(ctx, phase, r):
    """Rows of the (x, u) constraints that involve u, with u = F x + G substituted."""
    pd = ctx.phases[phase]
    n = ctx.problem.n
    C = pd.phase.constraints
    mixed = np.any(C.A[:, n:] != 0, axis=1)
    Ax, Au, b = C.A[mixed, :n], C.A[mixed, n:], C.b[mixed]
    U = pd.phase.U
    Ax = np.vstack([Ax, np.zeros((U.n_rows, n))])
    Au = np.vstack([Au, U.A])
    b = np.concatenate([b, U.b])
    F, G = pd.law.F[r], pd.law.G[r]
    return Ax + Au @ F, b - Au @ G


def inputs_evaluate(ctx, phase, r):
    """``u = F x + G`` satisfies the input bounds and every mixed (x, u) constraint
    on the whole region: ``max over the region of (Cx + Cu F) x <= d - Cu G``.  The
    rows ``[Cx Cu]`` are unit rows in scaled (z, w) coordinates and are *not*
    re-normalised after the substitution, so the margin is the constraint's own slack
    at ``(x, u(x))`` in those units (for a bound ``|w| <= 1``: a fraction of the input's
    half-range).  Normalising ``Cx + Cu F``, which is round-off (~1e-11) where the input
    saturates, would turn round-off into O(1) "distances".  A clipped law's input is
    projected onto ``U(x)``: :func:`pwactl.verify.clipped.clipped_inputs_evaluate`."""
    pd = ctx.phases[phase]
    if is_clipped(pd):
        return clipped_inputs_evaluate(ctx, phase, r)
    C, d = _input_rows(ctx, phase, r)
    if C.shape[0] == 0:
        return np.inf, None
    mg = max_over(pd.polys[r], C, d, box=pd.box(r), outer=pd.outer(r))
    notes = {"unconfirmed": mg.unconfirmed}
    if mg.failed:
        x = mg.point
        if x is None:  # a constant law (zero row) outside the bounds: any point of the region
            x = exact_chebyshev(pd.polys[r])[0]
        u = pd.law.F[r] @ x + pd.law.G[r] if np.all(np.isfinite(x)) else None
        extra = "" if u is None else f" (scaled u = {np.array2string(u, precision=6)})"
        return mg.value, Failure(r, f"input/mixed constraint row {mg.row} violated by "
                                 f"{-mg.value:.3e} (scaled constraint units){extra}", _wit(x)), notes
    return mg.value, None, notes


def _wit(x):
    if x is None:
        return None
    x = np.asarray(x, dtype=float).reshape(-1)
    return [float(v) for v in x] if np.all(np.isfinite(x)) else None
