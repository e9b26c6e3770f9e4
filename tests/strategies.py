"""Hypothesis strategies for polytopes (built constructively) and brute-force oracles.

Strategies (others may append theirs below):

- ``bounded_polytopes``: a box around an interior point ``c`` intersected with
  random halfspaces ``a (x - c) <= d`` (``d > 0``) — bounded, full-dimensional.
- ``boxes``: axis-aligned boxes.
- ``thin_polytopes``: a bounded polytope squeezed to width 0 (lower-dimensional)
  or to a width far below ``MIN_RADIUS`` along a random direction.
- ``duplicated_polytopes``: a bounded polytope with repeated, scaled-repeated
  and slightly looser copies of its rows, shuffled.
- ``empty_polytopes``: a polytope plus a halfspace that cuts it away entirely.
- ``unbounded_polytopes``: random halfspaces through/around a point, no box.
- ``any_polytopes``: a mix of all of the above.

Oracles (independent of pwactl's own algorithms; used only by the tests):
HiGHS via ``scipy.optimize.linprog`` and qhull via ``scipy.spatial``.
"""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, reject, settings
from hypothesis.control import currently_in_test_context
from hypothesis import strategies as st
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from pwactl.geometry.polytope import Polytope


def geometry_settings(max_examples: int):
    """Hypothesis settings for the geometry property tests.

    Derandomized (the examples are a function of the test's source, the same in every run,
    so the test command's verdict is reproducible) unless ``PWACTL_HYPOTHESIS_RANDOM`` is set:
    then each run draws new examples, to explore (``--hypothesis-seed=N`` reproduces one)."""
    return settings(max_examples=max_examples, deadline=None,
                    derandomize=not os.environ.get("PWACTL_HYPOTHESIS_RANDOM"),
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# --------------------------------------------------------------------------- strategies
_unit = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def _normals(draw, k, n):
    vals = draw(st.lists(_unit, min_size=k * n, max_size=k * n))
    A = np.array(vals, dtype=float).reshape(k, n)
    norms = np.linalg.norm(A, axis=1)
    A[norms < 1e-3] = np.eye(n)[0]
    return A


@st.composite
def bounded_polytopes(draw, dims=(2, 4), extra_rows=(0, 12), scale=1.0):
    """Box of half-widths in [0.2, 2] around ``c`` ∩ random halfspaces a(x-c) <= d, d in [0.05, 1.5]."""
    n = draw(st.integers(*dims))
    k = draw(st.integers(*extra_rows))
    c = np.array(draw(st.lists(st.floats(-2, 2, width=64), min_size=n, max_size=n)))
    w = np.array(draw(st.lists(st.floats(0.2, 2.0, width=64), min_size=n, max_size=n)))
    A = _normals(k, n)
    Ak = draw(A) if k else np.zeros((0, n))
    d = np.array(draw(st.lists(st.floats(0.05, 1.5, width=64), min_size=k, max_size=k)))
    eye = np.eye(n)
    Afull = np.vstack([eye, -eye, Ak])
    bfull = np.concatenate([c + w, -(c - w), Ak @ c + d * np.linalg.norm(Ak, axis=1)])
    return Polytope(Afull * scale, bfull * scale)


@st.composite
def boxes(draw, dims=(1, 4)):
    n = draw(st.integers(*dims))
    lo = np.array(draw(st.lists(st.floats(-3, 3, width=64), min_size=n, max_size=n)))
    w = np.array(draw(st.lists(st.floats(0.05, 3, width=64), min_size=n, max_size=n)))
    return Polytope.from_box(lo, lo + w)


@st.composite
def thin_polytopes(draw, dims=(2, 4)):
    """Bounded polytope ∩ a slab ``|a (x - c)| <= eps`` with eps = 0 or 1e-9 (radius << MIN_RADIUS)."""
    P = draw(bounded_polytopes(dims=dims, extra_rows=(0, 6)))
    n = P.dim
    a = draw(_normals(1, n))[0]
    a /= np.linalg.norm(a)
    x = _interior_point(P.A, P.b)
    eps = draw(st.sampled_from([0.0, 1e-9]))
    A = np.vstack([P.A, a, -a])
    b = np.concatenate([P.b, [a @ x + eps, -(a @ x) + eps]])
    return Polytope(A, b)


@st.composite
def duplicated_polytopes(draw, dims=(2, 4)):
    """Rows repeated exactly, scaled by a positive factor, and slightly looser; then shuffled."""
    P = draw(bounded_polytopes(dims=dims, extra_rows=(0, 8)))
    m = P.n_rows
    idx = draw(st.lists(st.integers(0, m - 1), min_size=1, max_size=m))
    scale = draw(st.lists(st.floats(0.1, 10, width=64), min_size=len(idx), max_size=len(idx)))
    loose = draw(st.lists(st.sampled_from([0.0, 0.0, 1e-3, 0.5]), min_size=len(idx),
                          max_size=len(idx)))
    s = np.array(scale)[:, None]
    A = np.vstack([P.A, P.A[idx] * s])
    b = np.concatenate([P.b, (P.b[idx] + np.array(loose)) * s[:, 0]])
    perm = np.array(draw(st.permutations(range(A.shape[0]))))
    return Polytope(A[perm], b[perm])


@st.composite
def empty_polytopes(draw, dims=(1, 4)):
    """A bounded polytope plus a halfspace beyond its support in that direction (gap >= 1e-6)."""
    P = draw(bounded_polytopes(dims=dims, extra_rows=(0, 6)))
    a = draw(_normals(1, P.dim))[0]
    a /= np.linalg.norm(a)
    h = -linprog(-a, A_ub=P.A, b_ub=P.b, bounds=[(None, None)] * P.dim, method="highs").fun
    gap = draw(st.sampled_from([1e-6, 1e-3, 1.0]))
    return Polytope(np.vstack([P.A, -a]), np.append(P.b, -(h + gap)))


@st.composite
def unbounded_polytopes(draw, dims=(2, 4)):
    """Halfspaces ``a (x - c) <= d`` with all normals in one open halfspace (so unbounded)."""
    n = draw(st.integers(*dims))
    k = draw(st.integers(1, 2 * n))
    A = draw(_normals(k, n))
    A[:, 0] = np.abs(A[:, 0]) + 0.1  # every normal has a positive first entry: -e0 is a ray
    c = np.array(draw(st.lists(st.floats(-2, 2, width=64), min_size=n, max_size=n)))
    d = np.array(draw(st.lists(st.floats(0.05, 1.5, width=64), min_size=k, max_size=k)))
    return Polytope(A, A @ c + d)


def any_polytopes(dims=(2, 4)):
    return st.one_of(bounded_polytopes(dims=dims), boxes(dims=dims), thin_polytopes(dims=dims),
                     duplicated_polytopes(dims=dims), empty_polytopes(dims=dims),
                     unbounded_polytopes(dims=dims))


# --------------------------------------------------------------------------- oracles
def _interior_point(A, b):
    """Chebyshev centre by HiGHS (independent of pwactl's LP core)."""
    x, r = highs_chebyshev(A, b)
    return x


def highs_chebyshev(A, b, big=1e6):
    """(centre, radius) of the largest ball in {A x <= b} (rows of any norm), by HiGHS."""
    A = np.asarray(A, float)
    b = np.asarray(b, float)
    n = A.shape[1]
    norms = np.linalg.norm(A, axis=1)
    c = np.zeros(n + 1)
    c[-1] = -1
    for method in ("highs", "highs-ds", "highs-ipm"):
        res = linprog(c, A_ub=np.hstack([A, norms[:, None]]), b_ub=b,
                      bounds=[(None, None)] * n + [(None, big)], method=method)
        if res.status in (0, 2, 3):
            break
    if res.status == 4 and currently_in_test_context():
        # HiGHS "model status unknown" with every method (seen on a slab with a 1e-9
        # coefficient): the oracle cannot decide this example, so it is discarded
        reject()
    assert res.status == 0, res.message
    return res.x[:n], res.x[n]


def highs_max(a, A, b):
    """max a x over {A x <= b} by HiGHS: (value, status) — value inf when unbounded."""
    n = A.shape[1]
    for method in ("highs", "highs-ds", "highs-ipm"):  # another HiGHS method when one gives up
        res = linprog(-np.asarray(a, float), A_ub=A, b_ub=b, bounds=[(None, None)] * n,
                      method=method)
        if res.status in (0, 2, 3):
            break
    else:  # the oracle cannot decide this LP (seen: coefficients of 1e-9 beside 1): no reference
        reject()
    if res.status == 3:
        return np.inf, "unbounded"
    if res.status == 2:  # HiGHS' presolve may say "infeasible" for "infeasible or unbounded"
        feas = linprog(np.zeros(n), A_ub=A, b_ub=b, bounds=[(None, None)] * n, method="highs")
        if feas.status == 0:
            return np.inf, "unbounded"
        return -np.inf, "infeasible"
    assert res.status == 0, res.message
    return -res.fun, "optimal"


def qhull_vertices(P: Polytope) -> np.ndarray:
    """Vertices of a bounded full-dimensional P by qhull's halfspace intersection."""
    x, r = highs_chebyshev(P.A, P.b)
    assert r > 1e-9, "qhull oracle needs a full-dimensional polytope"
    if P.dim == 1:
        lo = highs_max(-np.ones(1), P.A, P.b)[0]
        hi = highs_max(np.ones(1), P.A, P.b)[0]
        return np.array([[-lo], [hi]])
    H = np.hstack([P.A, -P.b[:, None]])
    try:
        V = HalfspaceIntersection(H, x).intersections
    except QhullError:
        # a precision error of qhull's exact merging on a nearly degenerate input: joggled
        # input gives the same vertices to ~1e-11 (the comparisons allow far more)
        V = HalfspaceIntersection(H, x, qhull_options="QJ").intersections
    return np.unique(np.round(V, 9), axis=0)


def hull_inequalities(V: np.ndarray):
    """(A, b) of the convex hull of the points V (full-dimensional), by qhull."""
    if V.shape[1] == 1:
        return np.array([[1.0], [-1.0]]), np.array([V.max(), -V.min()])
    h = ConvexHull(V)
    return h.equations[:, :-1], -h.equations[:, -1]


def sample_box(rng, lo, hi, k):
    """k uniform points in the box [lo, hi]."""
    return rng.uniform(lo, hi, size=(k, len(lo)))


def margin(P: Polytope, X) -> np.ndarray:
    """min_i (b_i - a_i x) for each row of X (positive inside; rows of P have unit norm)."""
    if P.n_rows == 0:
        return np.full(len(X), np.inf)
    return np.min(P.b[None, :] - X @ P.A.T, axis=1)


@st.composite
def polytope_families(draw, dims=(2, 3), count=(1, 5), extra_rows=(0, 5)):
    """(P, [Q1..Qk]) of one dimension: bounded pieces scattered around P (some may be thin/empty)."""
    n = draw(st.integers(*dims))
    P = draw(bounded_polytopes(dims=(n, n), extra_rows=extra_rows))
    k = draw(st.integers(*count))
    Qs = []
    for _ in range(k):
        Qs.append(draw(st.one_of(bounded_polytopes(dims=(n, n), extra_rows=extra_rows),
                                 bounded_polytopes(dims=(n, n), extra_rows=extra_rows),
                                 boxes(dims=(n, n)), thin_polytopes(dims=(n, n)))))
    return P, Qs


@st.composite
def grid_cells(draw, dims=(2, 3)):
    """A box cut into a grid of cells (some dropped); the union is then usually non-convex."""
    n = draw(st.integers(*dims))
    cuts = [sorted(set(draw(st.lists(st.floats(0.05, 0.95, width=64), min_size=0, max_size=2))))
            for _ in range(n)]
    edges = [np.array([0.0] + c + [1.0]) for c in cuts]
    cells = []
    for idx in np.ndindex(*[len(e) - 1 for e in edges]):
        lo = np.array([edges[d][i] for d, i in enumerate(idx)])
        hi = np.array([edges[d][i + 1] for d, i in enumerate(idx)])
        cells.append(Polytope.from_box(lo, hi))
    drop = draw(st.lists(st.integers(0, len(cells) - 1), max_size=2, unique=True))
    kept = [c for i, c in enumerate(cells) if i not in drop] or cells[:1]
    return kept, len(drop) == 0


@st.composite
def many_row_polytopes(draw, dims=(2, 5), rows=(20, 90)):
    """Bounded polytopes with many (mostly redundant) rows — enough for minimal()'s qhull vertex
    filter to run: a box ∩ random halfspaces, optionally with rows through one boundary point
    (degenerate vertex), exact/scaled duplicates and rows tangent to the box (weakly redundant)."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(*dims))
    m = draw(st.integers(*rows))
    kind = draw(st.sampled_from(["random", "degenerate", "duplicates", "tangent"]))
    A = rng.standard_normal((m, n))
    A /= np.linalg.norm(A, axis=1)[:, None]
    b = rng.uniform(0.2, 1.5, m)
    eye = np.eye(n)
    if kind == "degenerate":  # many rows through one point p: normals in a cone around u
        u = rng.standard_normal(n)
        u /= np.linalg.norm(u)
        p = 0.5 * rng.uniform(-1, 1, n)
        k = m // 3
        Ak = u + 0.3 * rng.standard_normal((k, n))
        A[:k] = Ak / np.linalg.norm(Ak, axis=1)[:, None]
        b[:k] = A[:k] @ p
        b[k:] = np.maximum(b[k:], A[k:] @ p + 0.05)
    elif kind == "duplicates":
        k = m // 3
        A[:k] = A[k:2 * k] * rng.uniform(0.5, 3.0, (k, 1))
        b[:k] = b[k:2 * k] * np.linalg.norm(A[:k], axis=1)
    elif kind == "tangent":  # rows touching the box in a vertex or an edge only
        k = m // 3
        s = rng.choice([-1.0, 1.0], size=(k, n))
        A[:k] = s * rng.uniform(0.1, 1.0, (k, n))
        b[:k] = np.abs(A[:k]).sum(axis=1)
    return Polytope(np.vstack([eye, -eye, A]), np.concatenate([np.ones(2 * n), b]))


def minimal_reference(P: Polytope) -> Polytope:
    """Slow reference redundancy removal by HiGHS: drop row i when max a_i x over the remaining rows
    (capped at b_i + 1) is <= b_i + 1e-9, one row at a time (after exact/scaled duplicates)."""
    A, b = np.array(P.A), np.array(P.b)
    keep = np.ones(len(b), dtype=bool)
    for i in range(len(b)):
        mask = keep.copy()
        mask[i] = False
        if not np.any(mask):
            continue
        Ai = np.vstack([A[mask], A[i]])
        bi = np.append(b[mask], b[i] + 1.0)
        val, status = highs_max(A[i], Ai, bi)
        if status == "optimal" and val <= b[i] + 1e-9:
            keep[i] = False
    return Polytope(A[keep], b[keep], normalise=False)


# --- appended by the geometry engineer, round 3 (tests/test_geometry_scaling.py) ------------
from hypothesis import assume  # noqa: E402


@st.composite
def scaled_polytopes(draw, dims=(2, 4)):
    """``(P, V)``: a well-conditioned :func:`bounded_polytopes` ``Q`` (half of them cut to a slab
    of width 1e-6..1e-2 through an interior point) mapped by ``x = t + S z``
    (``S`` diagonal with entries ``10**u``, ``u`` in [-2, 2]: axis ratios up to 1e4;
    ``|t_j| <= 1e3``), and ``P``'s vertices ``t + S v`` from qhull's vertices ``v`` of ``Q``."""
    Q = draw(bounded_polytopes(dims=dims))
    n = Q.dim
    if draw(st.booleans()):  # cut to a slab |a (z - z0)| <= w / 2, w in [1e-6, 1e-2] (a thin region)
        a = draw(_normals(1, n))[0]
        a /= np.linalg.norm(a)
        z0 = _interior_point(Q.A, Q.b)
        w = 10.0 ** draw(st.floats(-6.0, -2.0, width=64))
        Q = Polytope(np.vstack([Q.A, a, -a]),
                     np.concatenate([Q.b, [a @ z0 + 0.5 * w, -(a @ z0) + 0.5 * w]]))
    u = np.array(draw(st.lists(st.floats(-2.0, 2.0, width=64), min_size=n, max_size=n)))
    t = np.array(draw(st.lists(st.floats(-1e3, 1e3, width=64), min_size=n, max_size=n)))
    S = 10.0 ** u
    AS = Q.A / S[None, :]
    P = Polytope(AS, Q.b + AS @ t)
    try:
        V = qhull_vertices(Q)
    except AssertionError:  # the HiGHS oracle's rare "unknown" status on a degenerate Q
        assume(False)
    return P, t + V * S[None, :]
