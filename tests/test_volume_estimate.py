"""The synthesis' Monte Carlo volume fraction against a brute-force count of the same samples."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from pwactl.geometry.polytope import Polytope
from pwactl.reach.progress import VolumeEstimator

from strategies import bounded_polytopes, geometry_settings, qhull_vertices


def _piece(P):
    V = qhull_vertices(P)  # the box from the vertices (qhull), not from pwactl's LPs
    return SimpleNamespace(polytope=P, lo=V.min(axis=0), hi=V.max(axis=0))


@geometry_settings(40)
@given(st.integers(2, 4).flatmap(
    lambda n: st.lists(bounded_polytopes(dims=(n, n), scale=0.6), min_size=1, max_size=6)))
def test_fraction_equals_counting_every_sample_in_every_piece(polys):
    n = polys[0].dim
    X = Polytope(np.vstack([np.eye(n), -np.eye(n)]), np.full(2 * n, 2.0))
    lo, hi = np.full(n, -2.0), np.full(n, 2.0)
    est = VolumeEstimator(X, lo, hi, samples=4000, seed=3)
    half = len(polys) // 2  # added in two layers, as a synthesis does
    est.add([_piece(P) for P in polys[:half]])
    est.add([_piece(P) for P in polys[half:]])
    # brute force: the same seeded samples, every one against every piece
    rng = np.random.default_rng(3)
    pts = lo + (hi - lo) * rng.random((4000, n))
    pts = pts[X.contains_points(pts)]
    inside = np.zeros(len(pts), dtype=bool)
    for P in polys:
        inside |= P.contains_points(pts)
    assert est.fraction == inside.mean()


@st.composite
def _slabs(draw, n):
    """A bounded polytope cut to a slab ``|a x - c| <= w/2`` of width 0.02..0.3 along a
    random direction: a thin piece whose box holds many more samples than it does."""
    Q = draw(bounded_polytopes(dims=(n, n), scale=0.8))
    a = np.array(draw(st.lists(st.floats(-1.0, 1.0, width=64), min_size=n, max_size=n)))
    assume(np.linalg.norm(a) > 0.3)
    a /= np.linalg.norm(a)
    h = qhull_vertices(Q) @ a
    c = h.min() + draw(st.floats(0.2, 0.8)) * (h.max() - h.min())
    w = draw(st.floats(0.02, 0.3))
    return Polytope(np.vstack([Q.A, a, -a]), np.concatenate([Q.b, [c + w / 2, -c + w / 2]]))


@geometry_settings(40)
@given(st.integers(2, 4).flatmap(lambda n: st.lists(_slabs(n), min_size=1, max_size=5)))
def test_fraction_of_thin_pieces_equals_counting_every_sample(polys):
    """The row-by-row elimination of the candidates keeps every sample a piece holds."""
    n = polys[0].dim
    X = Polytope(np.vstack([np.eye(n), -np.eye(n)]), np.full(2 * n, 2.0))
    lo, hi = np.full(n, -2.0), np.full(n, 2.0)
    est = VolumeEstimator(X, lo, hi, samples=8000, seed=5)
    est.add([_piece(P) for P in polys])
    rng = np.random.default_rng(5)
    pts = lo + (hi - lo) * rng.random((8000, n))
    inside = np.zeros(len(pts), dtype=bool)
    for P in polys:
        inside |= P.contains_points(pts)
    assert est.fraction == inside.mean()


@geometry_settings(20)
@given(st.integers(2, 3).flatmap(
    lambda n: st.lists(bounded_polytopes(dims=(n, n), scale=0.6), min_size=2, max_size=5)))
def test_verify_re_estimates_the_synthesis_quantity(polys):
    """One definition: verify's re-estimate and the synthesis' estimator count the same set
    (the pieces of layers >= 1, not the target = layer 0), so they agree within their
    sampling error even where the target lies outside every piece."""
    from pwactl.verify.volume_check import estimate_fraction

    n = polys[0].dim
    X = Polytope(np.vstack([np.eye(n), -np.eye(n)]), np.full(2 * n, 2.0))
    target = Polytope(np.vstack([np.eye(n), -np.eye(n)]),
                      np.concatenate([np.full(n, -1.5), np.full(n, 2.0)]))  # a corner box
    est = VolumeEstimator(X, np.full(n, -2.0), np.full(n, 2.0), samples=20000, seed=1)
    est.add([_piece(P) for P in polys])
    piece = lambda P: SimpleNamespace(polytope=P)
    pd = SimpleNamespace(phase=SimpleNamespace(X=X, target=target),
                         layers=SimpleNamespace(layers=[[piece(target)], [piece(P) for P in polys]]))
    ours, accepted = estimate_fraction(pd, 20000, np.random.default_rng(2))
    assert accepted == 1.0  # X is its own box
    p = max(0.5 * (ours + est.fraction), 1e-4)
    assert abs(ours - est.fraction) <= 5 * np.sqrt(2 * p * (1 - p) / 20000)
