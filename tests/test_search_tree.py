"""Search tree for point location: same answers as first-hit search, layers, outside, stats."""

import numpy as np
import pytest

from pwactl.locate import build_search_tree
from pwactl.locate.hyperplanes import pool_hyperplanes
from pwactl.export.synthetic import grid_law, law_from_regions, triangulated_law
from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.law.point_location import locate_sequential
from pwactl.geometry.tolerances import CONTAIN_TOL


def first_hit(law, X):
    """Independent reference: regions in order, Polytope.contains_points."""
    out = np.full(X.shape[0], -1)
    for r in range(len(law) - 1, -1, -1):  # reverse: the lowest index written last wins
        out[law.regions[r].contains_points(X, CONTAIN_TOL)] = r
    return out


def check_against_reference(law, tree, X):
    got = tree.locate(X)
    ref = first_hit(law, X)
    # documented guarantee: identical everywhere (states in a band go to the sequential search)
    assert np.array_equal(got, ref)
    assert tree.in_band(X).mean() < 0.01
    # a returned region contains the state
    hit = got >= 0
    for r in np.unique(got[hit]):
        assert law.regions[r].contains_points(X[got == r], CONTAIN_TOL).all()
    return got, ref


@pytest.mark.parametrize("n,cells", [(2, 5), (3, 4)])
def test_grid_with_holes_and_overlap(n, cells):
    rng = np.random.default_rng(n)
    law = grid_law(np.zeros(n), np.arange(1, n + 1), cells, m=2, rng=rng, hole_fraction=0.2,
                   overlap_cells=2)
    tree = build_search_tree(law)
    X = rng.uniform(-0.3, n + 0.3, (20000, n))
    got, ref = check_against_reference(law, tree, X)
    assert (ref == -1).any() and (ref >= 0).any()
    # lowest layer wins: inside a fine (layer 1) cell the coarse layer-2 region is never returned
    fine = np.flatnonzero(law.layer == 1)
    in_fine = np.zeros(X.shape[0], bool)
    for r in fine:
        in_fine |= law.regions[r].contains_points(X, -1e-6)
    assert in_fine.any()
    assert np.all(law.layer[got[in_fine]] == 1)
    # holes of the fine grid are answered by the coarse layer
    in_box = np.all((X > 0) & (X < np.arange(1, n + 1)), axis=1)
    assert np.all(law.layer[got[in_box & ~in_fine & (got >= 0)]] >= 1)
    assert np.any(law.layer[got[in_box & (got >= 0)]] == 2)


def test_holes_without_cover_are_outside():
    rng = np.random.default_rng(5)
    law = grid_law([0, 0], [1, 1], 6, rng=rng, hole_fraction=0.3)
    tree = build_search_tree(law)
    X = rng.uniform(-0.5, 1.5, (20000, 2))
    got, ref = check_against_reference(law, tree, X)
    inside_box = np.all((X > 0) & (X < 1), axis=1)
    assert np.any(inside_box & (got == -1))  # states in holes
    assert np.all(got[~np.all((X >= -CONTAIN_TOL) & (X <= 1 + CONTAIN_TOL), axis=1)] == -1)


def test_nested_layers_lowest_wins():
    """Three nested boxes (layers 1, 2, 3) and a box overlapping all of them."""
    rng = np.random.default_rng(0)
    polys = [Polytope.from_box([-s, -s], [s, s]) for s in (1.0, 2.0, 3.0)]
    polys.append(Polytope.from_box([0.5, -4], [4, 0.5]))
    law = law_from_regions(polys, [1, 2, 3, 2], 1, rng)
    tree = build_search_tree(law)
    X = rng.uniform(-5, 5, (20000, 2))
    got, ref = check_against_reference(law, tree, X)
    lay = np.where(got >= 0, law.layer[got], 0)
    r_inf = np.abs(X).max(axis=1)
    assert np.all(lay[r_inf < 1 - 1e-6] == 1)
    assert np.all(lay[(r_inf > 1 + 1e-6) & (r_inf < 2 - 1e-6)] == 2)


def test_triangulation_3d_and_statistics():
    rng = np.random.default_rng(1)
    law = triangulated_law(n=3, cells=3, m=1, rng=rng)
    tree = build_search_tree(law)
    X = rng.uniform(-1.2, 1.2, (20000, 3))
    got, ref = check_against_reference(law, tree, X)
    st = tree.stats()
    assert st.regions == len(law)
    assert st.entries == tree.entry_region.size
    # every child code names a node or a stored leaf; group roots name region-tree codes
    kids = tree.node_child.ravel()
    assert np.all(kids < st.nodes) and np.all(kids >= -max(st.leaves, st.group_leaves))
    assert np.all(tree.group_root < st.nodes) and np.all(tree.group_root >= -st.leaves)
    # leaves hold candidates in ascending (layer) order
    for l in range(st.leaves):
        e = tree.entry_region[tree.leaf_offsets[l]:tree.leaf_offsets[l + 1]]
        assert np.all(np.diff(e) > 0)
    counts = tree.evaluation_counts(X[:3000])
    assert counts[~tree.in_band(X[:3000])].max() <= st.worst_evaluations
    assert st.depth <= st.worst_evaluations
    # far fewer hyperplane evaluations than a sequential search would need
    assert st.mean_evaluations < 0.2 * tree.pool.refs.size


def test_explicit_mpc_partition():
    """A real mp-QP partition (double integrator explicit MPC): neighbours share facets."""
    from pwactl.law.linear_mpc import condensed_mpqp
    from pwactl.mpqp import solve_mpqp

    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    data = condensed_mpqp(A, B, np.eye(2), np.array([[0.1]]), np.eye(2), 5,
                          [-5, -5], [5, 5], [-1], [1])
    sol = solve_mpqp(*data)
    polys = [cr.polytope for cr in sol.regions]
    rng = np.random.default_rng(2)
    law = law_from_regions(polys, [1] * len(polys), 1, rng)
    F = np.array([cr.K[:1] for cr in sol.regions])
    G = np.array([cr.k[:1] for cr in sol.regions])
    law = type(law)(phase="mpc", regions=law.regions, F=F, G=G, layer=law.layer, mode=law.mode,
                    piece=law.piece, successor=law.successor)
    tree = build_search_tree(law)
    pool = pool_hyperplanes(law.regions)
    assert pool.count < law.regions.rows.shape[0]  # shared facets were pooled
    X = rng.uniform(-6, 6, (20000, 2))
    got, ref = check_against_reference(law, tree, X)
    assert (ref >= 0).mean() > 0.2


def test_unbounded_region_is_rejected():
    from pwactl.geometry.errors import GeometryError

    rng = np.random.default_rng(0)
    law = law_from_regions([Polytope(np.array([[1.0, 0.0]]), np.array([1.0]))], [1], 1, rng)
    with pytest.raises(GeometryError, match="unbounded"):
        build_search_tree(law)


def test_hyperplane_pool_reproduces_rows():
    rng = np.random.default_rng(4)
    law = triangulated_law(n=3, cells=2, rng=rng)
    pool = pool_hyperplanes(law.regions)
    assert pool.count < law.regions.rows.shape[0]
    assert pool.max_normal_change <= 1e-10 and pool.max_offset_change <= 1e-10
    X = rng.uniform(-1, 1, (500, 3))
    direct = np.stack([(X @ P.A.T - P.b).max(axis=1) for P in law.regions], axis=1)
    np.testing.assert_allclose(pool.region_margins(X), direct, atol=1e-12)
    for r in (0, 7, len(law) - 1):
        A, b = pool.region_rows(r)
        np.testing.assert_allclose(A, law.regions[r].A, atol=1e-10)
        np.testing.assert_allclose(b, law.regions[r].b, atol=1e-10)


@pytest.mark.slow
def test_four_dimensional_law_scales():
    """752 regions in 4-D (perturbed triangulation + an overlapping coarser layer)."""
    import time

    rng = np.random.default_rng(0)
    law = triangulated_law(n=4, cells=2, rng=rng)
    t0 = time.process_time()
    tree = build_search_tree(law)
    assert time.process_time() - t0 < 120
    X = rng.uniform(-1.1, 1.1, (5000, 4))
    check_against_reference(law, tree, X)
    st = tree.stats()
    assert st.worst_evaluations < 0.05 * tree.pool.refs.size


def test_tree_in_a_scaled_frame_equals_the_sequential_search_there():
    """Regions of very different axis scales (1e-3 and 1e3): the tree built in the frame
    z = x / scale answers what the first-hit search over the regions in z answers."""
    from pwactl.locate.frame import LocateFrame

    rng = np.random.default_rng(11)
    scale = np.array([1e-3, 1e3])
    polys = []
    for _ in range(40):
        c = rng.uniform(-1, 1, 2)
        A = rng.normal(size=(6, 2))
        A /= np.linalg.norm(A, axis=1)[:, None]
        P = Polytope(np.vstack([A, Polytope.from_box(c - 0.5, c + 0.5).A]),
                     np.concatenate([A @ c + rng.uniform(0.05, 0.4, 6),
                                     Polytope.from_box(c - 0.5, c + 0.5).b]))
        polys.append(Polytope(P.A / scale, P.b))          # the same region in x = scale * z
    stack = PolytopeStack.from_list(polys)
    frame = LocateFrame(np.zeros(2), scale)
    tree = build_search_tree(stack, frame=frame)
    X = rng.uniform(-1.3, 1.3, (5000, 2)) * scale
    ref = locate_sequential(frame.stack(stack), frame.to_z(X))
    np.testing.assert_array_equal(tree.locate(X), ref)
    assert (ref >= 0).mean() > 0.2


def _polygon(radius, centre, facets, phase):
    """A regular polygon with ``facets`` facets (many rows per region)."""
    t = phase + 2 * np.pi * np.arange(facets) / facets
    A = np.column_stack([np.cos(t), np.sin(t)])
    return Polytope(A, radius + A @ np.asarray(centre, dtype=float))


def many_row_law(rng):
    """Nested and overlapping polygons of 12 to 90 rows in four layers."""
    polys, layers = [], []
    for k, (rad, facets) in enumerate([(0.6, 12), (1.1, 40), (1.7, 90), (2.4, 70)]):
        for c in ([0.0, 0.0], [0.8, -0.5]):
            polys.append(_polygon(rad, c, facets, 0.1 * k))
            layers.append(k + 1)
    return law_from_regions(polys, layers, 1, rng)


@pytest.mark.parametrize("width", [8, 16, 32, 64])
def test_every_mask_width_equals_the_first_hit(width, monkeypatch):
    """Whatever mask width the tree stores (the last bit standing for every row from it
    on), the tree answers as the first-hit search, and an entry tests at most its
    region's rows."""
    import pwactl.locate.build as build

    monkeypatch.setattr(build, "MASK_WIDTHS", (width,))
    rng = np.random.default_rng(width)
    law = many_row_law(rng)
    tree = build_search_tree(law, leaf_rows=24)
    assert tree.mask_bits == width
    assert np.all(tree.entry_mask < np.uint64(2) ** np.uint64(width) if width < 64 else True)
    X = rng.uniform(-3.5, 3.5, (20000, 2))
    check_against_reference(law, tree, X)
    rows = np.diff(tree.pool.offsets)
    for e in range(tree.entry_region.size):
        assert tree.entry_rows(e).size <= rows[tree.entry_region[e]]


def clipped_many_row_law(rng):
    """:func:`many_row_law` as a clipped law: one region per piece (each its own
    (layer, piece) run) and one lower input bound row per region."""
    from dataclasses import replace

    from pwactl.law.table import InputBounds

    law = many_row_law(rng)
    R = len(law)
    bounds = InputBounds(F=rng.normal(size=(R, 2)), G=rng.normal(size=R),
                         side=np.full(R, -1, dtype=np.int8),
                         offsets=np.arange(R + 1, dtype=np.int64))
    return replace(law, bounds=bounds, piece=np.arange(R))


def test_clipped_law_tree_has_a_group_per_piece_and_equals_the_first_hit():
    """A clipped law's many-row pieces are groups of their own (their box and hull rows
    reject a state outside them), and the tree built with the clipped defaults (split
    only for a real decrease of the rows, a few forced planes) answers as the first-hit
    search, on random states and on states on the pieces' facets."""
    import pwactl.locate.build as build

    rng = np.random.default_rng(11)
    law = clipped_many_row_law(rng)
    tree = build_search_tree(law)
    assert tree.stats().groups == len(law)
    assert tree.build_info["split_gain"] == build.CLIPPED_SPLIT_GAIN
    assert tree.build_info["max_must"] == build.CLIPPED_MAX_MUST
    assert tree.build_info["leaf_rows"] == build.CLIPPED_LEAF_ROWS
    X = rng.uniform(-3.5, 3.5, (20000, 2))
    P = law.regions[4]                       # the 90-row polygon centred at 0
    t = rng.uniform(0, 1, (2000, 1))
    # points on its facets: around each facet's midpoint a_k b_k
    k = rng.integers(0, P.A.shape[0], 2000)
    on = P.A[k] * P.b[k, None]
    tang = np.column_stack([-P.A[k, 1], P.A[k, 0]])
    F = on + (t - 0.5) * 0.05 * tang
    check_against_reference(law, tree, np.vstack([X, F]))


@pytest.mark.parametrize("kw", [{"split_gain": 0.5}, {"max_must": 1},
                                {"split_gain": 0.8, "max_must": 2, "leaf_rows": 24}])
def test_tree_options_keep_the_first_hit(kw):
    """The stop rule and the forced-plane cap change the tree's shape, never its answers."""
    rng = np.random.default_rng(5)
    law = many_row_law(rng)
    tree = build_search_tree(law, **kw)
    for key, v in kw.items():
        assert tree.build_info[key] == v
    check_against_reference(law, tree, rng.uniform(-3.5, 3.5, (20000, 2)))
