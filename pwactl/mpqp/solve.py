"""Multi-parametric quadratic programming (mp-QP) by geometric facet exploration.

Problem::

    min_z  ½ z'Hz + (f + Fθ)'z   s.t.   A z <= b + Bθ,   θ ∈ Θ,      H positive definite.

Algorithm
---------
Start from a point in the interior of the feasible parameter set, find the
critical region around it, and explore: for each facet of a region, take a
point ``p`` in the facet's relative interior, step a small distance across it,
solve the QP there (DAQP) and take its optimal active set; the region of that
active set is the neighbour.  A facet is *certified* shared in full with its
neighbour, without LPs, when it is a simple facet (one row of the unreduced
description) of a multiplier ``λ_j`` or a constraint ``i`` and the neighbour's
active set is ``𝒜 \\ {j}`` or ``𝒜 ∪ {i}`` (on that hyperplane both active sets
give the same KKT point, so the two regions' facets coincide).  Otherwise the
part of the facet the neighbour covers is cut away by LPs and the rest explored
again, so the result has no holes even where the facet-to-facet property fails.

Scaling
-------
The exploration runs in scaled coordinates: θ = c + D θ̂ maps Θ's bounding box
to [-1, 1]^n and z = S ẑ gives H a unit diagonal, so the facet steps
(``MPQP_STEP``, ``MPQP_MIN_STEP``) and ``MIN_RADIUS`` are relative to Θ's extent
in each coordinate.  Regions and laws are mapped back to the original units.

Why this algorithm
------------------
Measured on the double-integrator MPC (N = 2..12) and random problems: the
cost of the geometric method grows with the number of regions (about one QP
and a few LPs per facet), while the combinatorial enumeration grows with the
number of candidate active sets, which for MPC problems with dozens of
constraints is orders of magnitude larger than the number of regions (the
brute-force enumeration in ``tests/test_mpqp_mpc.py`` examines ~7000 active
sets for 13 regions at N = 5).  DAQP makes the point QPs nearly free.

Cost per region
---------------
What a region costs is mostly fixed Python overhead per small operation, so the
solver avoids operations rather than flops: the law and LICQ test of an active
set are cached (the degenerate-subset enumeration asks for the same sets again
and again), so are active sets whose region turned out empty or
lower-dimensional (on the drivetrain most facet steps land in the same few
slivers); a point is first looked up in the regions found so far (one stacked
product) before a QP is solved there; facets on Θ's boundary are found for a
whole region at once; in two parameters the minimal form of a region is the
half-plane intersection sweep (no LP beyond the Chebyshev ball) and a facet's
LPs are closed-form on its segment; the value functions of all regions are
mapped back in a few stacked products at the end.

The small per-region and per-facet work runs in compiled numba kernels
(:mod:`pwactl.mpqp.certified_lps`, :mod:`pwactl.mpqp.region_geometry`; bound by
:mod:`pwactl.mpqp.compiled` to their ahead-of-time build, else numba's JIT): the
assembly of a region's rows and the law of an active set (Cholesky of the KKT
system's Schur complement), the parallel-row filter, the ray and polygon tests,
the point look-ups, the acceptance test of a point QP, and the small LPs
(redundant rows, the bounding box, rows of a neighbour cutting a facet, the
Chebyshev balls of regions; the facet points and the starting point keep
DAQP's Chebyshev centres, which decide the order in which regions are found).  Those LPs are solved by a primal
active-set method whose optimum is accepted only with a checked certificate
(primal feasibility, dual feasibility, duality gap); uncertified ones, and
answers within ``MPQP_KERNEL_MARGIN`` / ``MPQP_KERNEL_REDUNDANT_MARGIN`` /
``MPQP_KERNEL_RADIUS_MARGIN`` of their threshold, are re-solved through the
status-checked :func:`~pwactl.geometry.lp.solve_lp_ineq`, so every decision
near a threshold is the one the DAQP path takes.  (A region's Chebyshev centre
from the kernel may differ from DAQP's where the optimal centre is not unique;
on the benchmark problems and the powertrain law the regions, their order and
their laws are those of the DAQP-only solver up to round-off, and the order of
a few regions' rows.)  A region's rows are assembled, normalised, filtered and
given their Chebyshev ball in one compiled call
(:func:`~pwactl.mpqp.region_geometry.region_rows`); a facet step tests Θ and
looks the point up among the regions found in one call
(:func:`~pwactl.mpqp.region_geometry.probe_step`); the DAQP LPs skip the
generic wrapper's result object.  Once one of the two facets on a hyperplane is found to
contain the other and vice versa, the second one is not explored again
(``mirrored_facets``).

Facets that need no step across them: rows of Θ; facets certified on the
boundary of the feasible parameter set by a Farkas vector built from the
region's own active set (``feasible_boundary_facets``, see
:meth:`~pwactl.mpqp.explore.Explorer._skipped_facets`); and simple facets
whose neighbour across (active set ``𝒜 \\ {j}`` or ``𝒜 ∪ {i}``) has already been
found with the matching simple facet on the same hyperplane
(``certified_known``).

Degeneracy
----------
* weakly active constraints / LICQ violations at the QP solution: when DAQP's
  working set does not give a full-dimensional region containing the point,
  LICQ subsets of the primal active set are tried (cheap KKT filter first);
* lower-dimensional regions are never accepted (Chebyshev radius must exceed
  ``MIN_RADIUS``);
* two full-dimensional regions can only overlap when both are degenerate (an
  inactive constraint active, or a multiplier zero, on the whole region); such
  regions are checked against each other and overlaps are cut away, leaving
  convex pieces with the same law;
* regions thinner than ``MIN_RADIUS`` (scaled units) count as lower-dimensional
  and are dropped; a facet whose neighbour lies beyond such a sliver is counted
  in ``sliver_facets``, and one whose neighbour could not be identified at all
  in ``unresolved_facets`` (a possible hole of that size; 0 on well-scaled
  problems).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import CONTAIN_TOL
from pwactl.geometry.operations import bounding_box

from .explore import Explorer
from .regions import MPQPData

__all__ = ["CriticalRegion", "MPQPSolution", "solve_mpqp", "validate_mpqp"]


@dataclass(frozen=True, eq=False)
class CriticalRegion:
    """One critical region: on ``polytope`` the optimiser is ``z = K θ + k``.

    Attributes
    ----------
    polytope : Polytope
        Minimal H-representation in θ (unit rows).
    K : numpy.ndarray, shape (nz, nθ)
    k : numpy.ndarray, shape (nz,)
    active : tuple of int
        Indices of the constraints (rows of ``A``) active on the region.
    Vq, Vl, Vc : numpy.ndarray, numpy.ndarray, float
        Optimal value ``V(θ) = θ' Vq θ + Vl' θ + Vc`` (no factor ½; ``Vq`` symmetric).
    """

    polytope: Polytope
    K: np.ndarray
    k: np.ndarray
    active: tuple
    Vq: np.ndarray
    Vl: np.ndarray
    Vc: float

    def value(self, theta):
        """Optimal value at θ (one point)."""
        t = np.asarray(theta, dtype=np.float64)
        return float(t @ self.Vq @ t + self.Vl @ t + self.Vc)


@dataclass(frozen=True, eq=False)
class MPQPSolution:
    """Explicit solution of an mp-QP.

    Attributes
    ----------
    regions : list of CriticalRegion
        Full-dimensional regions; interiors pairwise disjoint, union = the
        feasible parameter set (up to sets thinner than ``MIN_RADIUS``).
    counters : dict
        ``lps``, ``qps``, ``regions_explored`` (candidate regions built),
        ``active_sets_tried``, ``facets``, ``facet_steps``, ``certified_facets``,
        ``lower_dim``, ``licq_rejected``, ``overlaps_cut``, ``unresolved_facets``, ...
    seconds : float
        Wall time of the solve.
    nz, ntheta : int
    """

    regions: list
    counters: dict
    seconds: float
    nz: int
    ntheta: int

    def locate(self, theta, tol=CONTAIN_TOL) -> int:
        """Index of the first region containing θ, or -1."""
        t = np.asarray(theta, dtype=np.float64).reshape(-1)
        for i, r in enumerate(self.regions):
            if r.polytope.contains_point(t, tol):
                return i
        return -1

    def optimizer(self, theta):
        """``z*(θ)`` from the explicit solution (NaN outside the feasible set)."""
        t = np.asarray(theta, dtype=np.float64).reshape(-1)
        i = self.locate(t)
        if i < 0:
            return np.full(self.nz, np.nan)
        r = self.regions[i]
        return r.K @ t + r.k


def validate_mpqp(H, f, F, A, b, B, theta_set):
    """Check shapes, finiteness and positive definiteness; return float64 arrays.

    Raises
    ------
    ValueError
        With a message naming the offending argument.
    """
    H = np.atleast_2d(np.asarray(H, dtype=np.float64))
    nz = H.shape[0]
    if H.ndim != 2 or H.shape != (nz, nz):
        raise ValueError(f"H must be square, got shape {H.shape}")
    if not isinstance(theta_set, Polytope):
        raise ValueError("theta_set must be a Polytope")
    nth = theta_set.dim
    f = np.asarray(f, dtype=np.float64).reshape(-1)
    F = np.asarray(F, dtype=np.float64)
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    B = np.asarray(B, dtype=np.float64)
    m = b.size
    if F.size == nz * nth:
        F = F.reshape(nz, nth)
    if A.size == m * nz:
        A = A.reshape(m, nz)
    if B.size == m * nth:
        B = B.reshape(m, nth)
    for name, arr, shape in (("f", f, (nz,)), ("F", F, (nz, nth)), ("A", A, (m, nz)),
                             ("b", b, (m,)), ("B", B, (m, nth))):
        if arr.shape != shape:
            raise ValueError(f"{name} must have shape {shape} (nz={nz}, ntheta={nth}, m={m}), "
                             f"got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} has non-finite entries")
    if not np.all(np.isfinite(H)):
        raise ValueError("H has non-finite entries")
    absH = np.abs(H)
    if not np.all(np.abs(H - H.T) <= 1e-12 * max(1.0, absH.max()) + 1e-9 * absH.T):   # allclose
        raise ValueError("H must be symmetric")
    H = 0.5 * (H + H.T)
    ev = np.linalg.eigvalsh(H)
    if not ev[0] > 1e-12 * max(1.0, ev[-1]):
        raise ValueError(f"H must be positive definite (smallest eigenvalue {ev[0]:.3g})")
    return H, f, F, A, b, B


def solve_mpqp(H, f, F, A, b, B, theta_set: Polytope, *, seed: int = 0) -> MPQPSolution:
    """Solve ``min_z ½ z'Hz + (f + Fθ)'z  s.t.  A z <= b + Bθ``, θ ∈ ``theta_set``.

    Parameters
    ----------
    H : array_like, shape (nz, nz)
        Symmetric positive definite.
    f : array_like, shape (nz,)
    F : array_like, shape (nz, nθ)
    A : array_like, shape (m, nz)
    b : array_like, shape (m,)
    B : array_like, shape (m, nθ)
    theta_set : Polytope
        Bounded parameter set Θ in R^nθ.
    seed : int
        Seed of the random perturbations used only when a starting point lies
        on a region boundary (results do not depend on it otherwise).

    Returns
    -------
    MPQPSolution
        Empty ``regions`` when no θ ∈ Θ is feasible (or the feasible set is
        lower-dimensional).

    Raises
    ------
    ValueError
        Bad shapes, non-finite data, H not positive definite, Θ unbounded.
    """
    t0 = time.perf_counter()
    H, f, F, A, b, B = validate_mpqp(H, f, F, A, b, B, theta_set)
    counters = Counter()
    lo, hi = bounding_box(theta_set)
    counters["lps"] += 2 * theta_set.dim
    if np.any(lo > hi):                       # Θ empty
        return MPQPSolution([], dict(counters, regions=0), time.perf_counter() - t0,
                            H.shape[0], theta_set.dim)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("theta_set must be bounded")
    sc = _Scaling(H, F, lo, hi)
    d = MPQPData(*sc.forward(H, f, F, A, b, B, theta_set))
    d.theta_box = sc.box
    explorer = Explorer(d, counters, seed)
    regions = explorer.run()
    out = _critical_regions(H, f, F, sc, regions)
    counters["regions"] = len(out)
    return MPQPSolution(out, dict(counters), time.perf_counter() - t0, H.shape[0], theta_set.dim)


class _Scaling:
    """θ = c + D θ̂ maps Θ's bounding box to [-1, 1]^n; z = S ẑ gives H a unit diagonal.

    The exploration runs in (θ̂, ẑ), where steps and tolerances are relative to
    the size of Θ in each coordinate; regions and laws are mapped back."""

    def __init__(self, H, F, lo, hi):
        self.c = 0.5 * (lo + hi)
        half = 0.5 * (hi - lo)
        self.D = np.where(half > 0, half, 1.0)
        self.S = 1.0 / np.sqrt(np.diag(H))
        n = lo.size
        self.box = (np.where(half > 0, -1.0, 0.0), np.where(half > 0, 1.0, 0.0)) if n else None

    def forward(self, H, f, F, A, b, B, theta_set):
        S, D, c = self.S, self.D, self.c
        Hs = S[:, None] * H * S[None, :]
        Hs = 0.5 * (Hs + Hs.T)
        fs = S * (f + F @ c)
        Fs = S[:, None] * F * D[None, :]
        As = A * S[None, :]
        bs = b + B @ c
        Bs = B * D[None, :]
        nr = np.linalg.norm(As, axis=1)
        nr = np.where(nr > 0, nr, 1.0)
        As, bs, Bs = As / nr[:, None], bs / nr, Bs / nr[:, None]
        th = Polytope(theta_set.A * D[None, :], theta_set.b - theta_set.A @ c)
        return Hs, fs, Fs, As, bs, Bs, th.A, th.b


def _critical_regions(H, f, F, sc: _Scaling, regions):
    """The explored regions in the original coordinates, with their value functions
    (all regions at once: a few stacked products instead of a dozen small ones each)."""
    if not regions:
        return []
    sizes = [r.rows.shape[0] for r in regions]
    cuts = np.cumsum(sizes)[:-1]
    Dinv = 1.0 / sc.D
    rows = np.vstack([r.rows for r in regions]) * Dinv[None, :]
    rhs = np.concatenate([r.rhs for r in regions]) + rows @ sc.c
    nr = np.sqrt(np.einsum("ij,ij->i", rows, rows))   # non-zero: unit rows in scaled units
    rows /= nr[:, None]
    rhs /= nr
    K = np.stack([r.K for r in regions]) * (sc.S[None, :, None] * Dinv[None, None, :])
    k = np.stack([r.k for r in regions]) * sc.S[None, :] - np.einsum("rij,j->ri", K, sc.c)
    HK = np.einsum("ij,rjk->rik", H, K)
    FK = np.einsum("ji,rjk->rik", F, K)
    Vq = 0.5 * np.einsum("rji,rjk->rik", K, HK) + 0.5 * (FK + FK.transpose(0, 2, 1))
    Vq = 0.5 * (Vq + Vq.transpose(0, 2, 1))
    Vl = np.einsum("rji,rj->ri", HK, k) + np.einsum("rji,j->ri", K, f) + k @ F
    Vc = 0.5 * np.einsum("ri,ij,rj->r", k, H, k) + k @ f
    out = []
    for i, (R, b) in enumerate(zip(np.split(rows, cuts), np.split(rhs, cuts))):
        out.append(CriticalRegion(Polytope(R, b, normalise=False), K[i], k[i], regions[i].active,
                                  Vq[i], Vl[i], float(Vc[i])))
    return out
