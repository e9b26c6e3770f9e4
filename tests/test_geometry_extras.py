"""vertices, volume, Minkowski operations and stack point location against qhull / sampling."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from pwactl.geometry.batch import first_containing, stack_contains_points
from pwactl.geometry.minkowski import minkowski_sum, pontryagin_difference
from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.geometry.vertices import vertices
from pwactl.geometry.volume import volume, volume_estimate

from strategies import (bounded_polytopes, boxes, geometry_settings, margin, qhull_vertices,
                        thin_polytopes)


def _same_point_sets(U, V, tol=1e-6):
    d = np.abs(U[:, None, :] - V[None, :, :]).max(axis=2)
    return bool(np.all(d.min(axis=1) < tol) and np.all(d.min(axis=0) < tol))


@geometry_settings(100)
@given(bounded_polytopes(dims=(1, 4)))
def test_vertices_and_volume_match_qhull(P):
    V = qhull_vertices(P)  # may hold spurious extra points on edges for near-duplicate rows
    ours = vertices(P)
    d = np.abs(ours[:, None, :] - V[None, :, :]).max(axis=2)
    assert np.all(d.min(axis=1) < 1e-6)
    if P.dim > 1:
        assert abs(ConvexHull(ours).volume - ConvexHull(V).volume) <= 1e-6 * ConvexHull(V).volume
    ref = (V.max() - V.min()) if P.dim == 1 else ConvexHull(V).volume
    assert abs(volume(P) - ref) <= 1e-6 * max(ref, 1)


@geometry_settings(40)
@given(bounded_polytopes(dims=(2, 3)))
def test_mc_volume_within_error(P):
    V = qhull_vertices(P)
    ref = ConvexHull(V).volume
    est = volume_estimate(P, method="mc", rng=np.random.default_rng(1), samples=20000)
    assert est.method == "mc" and abs(est.value - ref) <= 5 * est.stderr + 1e-6 * ref


@geometry_settings(60)
@given(thin_polytopes(dims=(2, 3)))
def test_vertices_of_thin_sets_lie_in_the_set(P):
    V = vertices(P)
    assert len(V) >= 1 and np.all(margin(P, V) > -1e-6)
    assert volume(P) == 0.0


@geometry_settings(60)
@given(bounded_polytopes(dims=(2, 3), extra_rows=(0, 6)), boxes(dims=(2, 2)), st.integers(0, 2**31))
def test_minkowski_sum_and_pontryagin_by_points(P, B, seed):
    rng = np.random.default_rng(seed)
    n = P.dim
    Q = Polytope.from_box(-0.1 * np.ones(n), 0.2 * np.ones(n))
    S = minkowski_sum(P, Q)
    W = (qhull_vertices(P)[:, None, :] + qhull_vertices(Q)[None, :, :]).reshape(-1, n)
    assert np.all(margin(S, W) > -1e-7)
    H = ConvexHull(W).equations  # S ⊆ hull(W): the vertices of S satisfy the hull's rows
    assert np.all(qhull_vertices(S) @ H[:, :-1].T + H[:, -1] <= 1e-6)
    D = pontryagin_difference(P, Q)
    X = rng.uniform(-4, 4, size=(300, n))
    VQ = qhull_vertices(Q)
    for x in X:
        md = margin(D, x[None, :])[0]
        if abs(md) < 1e-6:
            continue
        assert (md > 0) == bool(np.all(margin(P, x + VQ) > -1e-9))


def test_stack_point_location():
    polys = [Polytope.from_box([0, 0], [1, 1]), Polytope.universe(2),
             Polytope.from_box([0.5, 0.5], [2, 2])]
    st_ = PolytopeStack.from_list(polys)
    X = np.array([[0.2, 0.2], [1.5, 1.5], [5, 5]])
    M = stack_contains_points(st_, X)
    ref = np.array([[p.contains_point(x) for p in polys] for x in X])
    assert np.array_equal(M, ref)
    st2 = PolytopeStack.from_list([polys[0], polys[2]])
    assert first_containing(st2, X).tolist() == [0, 1, -1]
