"""Fast exact pre-sets for one input and decoupled constraints: Minkowski sum with a segment.

When the phase's mixed constraints split into rows on x alone and rows on u
alone, and there is one input (``m = 1``, ``U = [u_lo, u_hi]``), the pre-set
of a piece ``P = {y : a_k y <= b_k}`` under ``x+ = A x + B u + f`` is

    Pre(P) = Dx ∩ {x : A x + f ∈ P ⊕ (-B U)},

with ``Dx`` the mode's domain, X and the state-only rows.  Fourier–Motzkin
elimination of ``u`` from the lifted system combines every row with
``a_k B > 0`` with every row with ``a_k B < 0``: ``|pos| |neg|`` candidates,
almost all redundant, and the LP redundancy removal of those candidates is
what made the reference pre-set cost thousands of LPs per piece.  But the
facets of ``P ⊕ S`` for a segment ``S`` are only

* the facets of ``P``, shifted by ``max_{s ∈ S} a_k s`` (the FM combinations
  of a piece row with a bound of ``u``), and
* one facet per *silhouette ridge* of ``P``: a pair of **adjacent** facets
  ``i, j`` with ``(a_i B)(a_j B) < 0`` (their FM combination).

So only adjacent pairs are combined.  Adjacency comes from the vertex/facet
incidence of ``P`` (qhull's halfspace intersection from the Chebyshev
centre): two facets that appear together in one (triangulated) dual facet.
Triangulation can only add pairs, never lose a ridge, so the candidate rows
contain every facet of the exact pre-set, and :func:`minimal` removes the
rest — the result is the same set as the lifted projection.  Whenever
qhull is not applicable (thin piece, qhull error) every pair is combined,
which is plain FM.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import empty_polytope, intersect, minimal
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.projection import project
from pwactl.geometry.tolerances import EMPTY_TOL, MIN_RADIUS, ZERO_ROW_TOL

__all__ = ["pre_set", "lifted_pre_set", "robust_lifted_pre_set", "DecoupledInput", "decouple", "adjacent_pairs",
           "segment_pre_set", "INCIDENCE_SLACK"]


def lifted_pre_set(A, B, f, domain: Polytope, constraints: Polytope, target: Polytope) -> Polytope:
    """The lifted polytope ``{(x, u) : x ∈ domain, (x, u) ∈ constraints, A x + B u + f ∈ target}``.

    ``domain`` should already include the state constraints X.
    """
    n, m = np.asarray(B).reshape(len(f), -1).shape
    B = np.asarray(B, dtype=np.float64).reshape(n, m)
    rows_dom = np.hstack([domain.A, np.zeros((domain.n_rows, m))])
    rows_tgt = np.hstack([target.A @ A, target.A @ B])
    rhs_tgt = target.b - target.A @ f
    lifted = Polytope(np.vstack([rows_dom, rows_tgt]), np.concatenate([domain.b, rhs_tgt]))
    return intersect(lifted, constraints)


def robust_lifted_pre_set(models, domain: Polytope, constraints: Polytope,
                          target: Polytope) -> Polytope:
    """The lifted polytope of a robust pre-set: the ``(x, u)`` with ``x ∈ domain``,
    ``(x, u) ∈ constraints`` and ``A_v x + B_v u + f_v ∈ target`` for every vertex model
    ``(A_v, B_v, f_v)`` of ``models``.

    Its projection onto ``x`` holds the states from which ONE input steers every vertex
    model into ``target``; with ``target`` already eroded by the disturbance box
    (:func:`pwactl.geometry.operations.erode_by_box`), every model of the vertices'
    convex hull plus any disturbance of the box lands in the uneroded target (the
    successor is affine in the model for fixed ``(x, u)``, so the hull's images lie in
    the convex target whenever the vertices' do).
    """
    n = domain.dim
    m = constraints.dim - n
    rows = [np.hstack([domain.A, np.zeros((domain.n_rows, m))])]
    rhs = [domain.b]
    for A, B, f in models:
        B = np.asarray(B, dtype=np.float64).reshape(n, m)
        rows.append(np.hstack([target.A @ A, target.A @ B]))
        rhs.append(target.b - target.A @ np.asarray(f, dtype=np.float64).reshape(n))
    return intersect(Polytope(np.vstack(rows), np.concatenate(rhs)), constraints)


def pre_set(problem, phase, mode_index: int, target_piece) -> Polytope:
    """One-step pre-set of a target piece under one mode.

    ``Pre_i(P) = {x ∈ D_i ∩ X : ∃u, (x, u) ∈ phase.constraints, A_i x + B_i u + f_i ∈ P}``,
    the projection onto x of the lifted ``(x, u)`` polytope (Fourier–Motzkin
    with Chernikov pruning for the m eliminated inputs, then redundancy removal).

    Parameters
    ----------
    problem : pwactl.model.Problem
    phase : pwactl.model.Phase or str
    mode_index : int
        Index into ``problem.modes``.
    target_piece : Piece or Polytope

    Returns
    -------
    Polytope
        In minimal form; the canonical empty polytope when no state qualifies.
    """
    if isinstance(phase, str):
        phase = problem.phase(phase)
    P = target_piece.polytope if hasattr(target_piece, "polytope") else target_piece
    md = problem.modes[mode_index]
    dom = intersect(md.domain, phase.X)
    lifted = lifted_pre_set(md.A, md.B, md.f, dom, phase.constraints, P)
    return project(lifted, list(range(problem.n)))


#: A facet counts as incident to a vertex when the vertex is within this distance of its
#: hyperplane (generous on purpose: extra pairs cost a few redundant candidate rows, a
#: missed pair could lose a facet).
INCIDENCE_SLACK = 10.0 * MIN_RADIUS
QHULL_OPTIONS = ""


class DecoupledInput:
    """The split of a phase's (x, u) constraints for :func:`segment_pre_set` (m = 1).

    Attributes
    ----------
    Ax, bx : ndarray
        State-only rows (domain, X and mixed rows without u), unit norm.
    u_lo, u_hi : float
        Input bounds (scaled coordinates).
    """

    def __init__(self, Ax, bx, u_lo, u_hi):
        self.Ax, self.bx, self.u_lo, self.u_hi = Ax, bx, float(u_lo), float(u_hi)


def decouple(domain: Polytope, constraints: Polytope, n: int, m: int):
    """A :class:`DecoupledInput` when ``constraints`` (in (x, u)) has no row coupling x and u
    and ``m == 1`` with finite input bounds; else None (use the lifted projection)."""
    if m != 1:
        return None
    C = constraints.A
    cx, cu = C[:, :n], C[:, n:]
    has_x = np.abs(cx).max(axis=1, initial=0.0) > ZERO_ROW_TOL
    has_u = np.abs(cu).max(axis=1, initial=0.0) > ZERO_ROW_TOL
    if np.any(has_x & has_u):
        return None
    u_lo, u_hi = -np.inf, np.inf
    for k in np.flatnonzero(has_u):
        c, bk = cu[k, 0], constraints.b[k]
        if c > 0:
            u_hi = min(u_hi, bk / c)
        else:
            u_lo = max(u_lo, bk / c)
    if not (np.isfinite(u_lo) and np.isfinite(u_hi)) or u_hi < u_lo:
        return None
    xr = ~has_u & has_x
    Ax = np.vstack([domain.A, cx[xr]])
    bx = np.concatenate([domain.b, constraints.b[xr]])
    return DecoupledInput(Ax, bx, u_lo, u_hi)


def adjacent_pairs(P: Polytope, centre, radius):
    """Boolean (rows x rows) matrix: True where facets i, j may be adjacent in ``P``
    (a superset of the true ridges), or None when it cannot be computed
    (then every pair must be treated as adjacent)."""
    from scipy.spatial import HalfspaceIntersection
    from scipy.spatial import QhullError

    m, n = P.A.shape
    if n < 2 or not (np.isfinite(radius) and radius > 10.0 * MIN_RADIUS):
        return None
    try:
        hs = HalfspaceIntersection(np.hstack([P.A, -P.b[:, None]]), np.asarray(centre, float),
                                   qhull_options=QHULL_OPTIONS)
    except (QhullError, ValueError):
        return None
    V = hs.intersections
    if V.shape[0] == 0 or not np.all(np.isfinite(V)):
        return None
    # near-incidence (within INCIDENCE_SLACK): qhull merges nearly coplanar facets, so a
    # facet touching the polytope only in a tiny sliver may lack its own vertices
    inc = (P.b[:, None] - P.A @ V.T) <= INCIDENCE_SLACK
    fi = inc.astype(np.float32)  # float: BLAS (exact for counts below 2^24)
    adj = (fi @ fi.T) >= n - 1 - 0.5  # a ridge has at least n - 1 vertices
    for fac in hs.dual_facets:
        f = np.asarray(fac, dtype=np.int64)
        adj[np.ix_(f, f)] = True
    return adj


def segment_pre_set(Az, Bz, fz, dec: DecoupledInput, P: Polytope, centre, radius):
    """Exact ``Pre(P)`` (see the module docstring), in minimal form.

    Returns
    -------
    Polytope
        Canonical empty polytope when no state qualifies.
    """
    n = Az.shape[0]
    Bv = np.asarray(Bz, dtype=np.float64).reshape(n)
    A, b = P.A, P.b
    # x-rows of the lifted system a_k (A x + B u + f) <= b_k: (a_k A) x + (a_k B) u <= b_k - a_k f
    RA = A @ Az
    g = A @ Bv
    rb = b - A @ fz
    # a row with g > 0 combined with u >= u_lo, g < 0 with u <= u_hi, g = 0 as it is
    shift = np.where(g > 0, g * dec.u_lo, g * dec.u_hi)
    rows = [dec.Ax, RA]
    rhs = [dec.bx, rb - shift]
    tol = ZERO_ROW_TOL * np.abs(A).max(initial=1.0)
    pos = np.flatnonzero(g > tol)
    neg = np.flatnonzero(g < -tol)
    if pos.size and neg.size:
        adj = adjacent_pairs(P, centre, radius)
        if adj is None:
            ii, jj = np.meshgrid(pos, neg, indexing="ij")
            ii, jj = ii.ravel(), jj.ravel()
        else:
            sub = adj[np.ix_(pos, neg)]
            pi, nj = np.nonzero(sub)
            ii, jj = pos[pi], neg[nj]
        if ii.size:
            wi = -g[jj]  # > 0
            wj = g[ii]   # > 0
            CA = wi[:, None] * RA[ii] + wj[:, None] * RA[jj]
            cb = wi * rb[ii] + wj * rb[jj]
            # a combination whose normal cancels (relative to its parents) is 0 <= cb
            scale = wi * np.linalg.norm(RA[ii], axis=1) + wj * np.linalg.norm(RA[jj], axis=1)
            zero = np.linalg.norm(CA, axis=1) <= ZERO_ROW_TOL * scale
            if np.any(cb[zero] < -EMPTY_TOL * scale[zero]):
                return empty_polytope(n)
            rows.append(CA[~zero])
            rhs.append(cb[~zero])
    Q = Polytope(np.vstack(rows), np.concatenate(rhs))
    return minimal(Q)
