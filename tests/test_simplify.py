"""The row budget's inner approximation (pwactl/reach/simplify.py) and its spec keys.

References are sampled: the approximation must lie inside the piece, and with a depth
bound keep every sampled point of the piece that lies that far inside it."""

import numpy as np
import pytest

import pwactl
from pwactl.errors import SpecError
from pwactl.geometry.operations import bounding_box, chebyshev_ball, minimal
from pwactl.geometry.polytope import Polytope
from pwactl.reach.simplify import inner_simplify

from problems import zoh_double_integrator_spec


def many_facets(m, seed=0):
    """The box ``[-1, 1]^4`` with ``m`` random corners cut off at depths from 1e-4 to 0.2
    (like a pre-set: a few large facets, many small ones), redundant rows removed."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, 4))
    A /= np.linalg.norm(A, axis=1)[:, None]
    cut = np.abs(A).sum(axis=1) - np.geomspace(1e-4, 0.2, m)
    return minimal(Polytope(np.vstack([np.eye(4), -np.eye(4), A]),
                            np.concatenate([np.ones(8), cut])))


def uniform_in(P, count, seed=1):
    """Rejection samples of P from its bounding box."""
    rng = np.random.default_rng(seed)
    lo, hi = bounding_box(P)
    X = rng.uniform(lo, hi, (50 * count, P.dim))
    X = X[np.all(X @ P.A.T <= P.b, axis=1)]
    assert X.shape[0] >= count
    return X[:count]


@pytest.mark.parametrize("depth", [3e-2, 1e-2])
def test_depth_bound_keeps_every_deep_point(depth):
    P = many_facets(400)
    centre = chebyshev_ball(P)[0]
    Q, _ = inner_simplify(P, 24, centre, depth=depth, growth=3)
    assert Q.n_rows < P.n_rows
    X = uniform_in(P, 4000)
    inside_Q = np.all(X @ Q.A.T <= Q.b + 1e-12, axis=1)
    depth_in_P = np.min(P.b - X @ P.A.T, axis=1)
    assert np.all(depth_in_P[inside_Q] >= -1e-9)  # Q lies inside P
    deep = depth_in_P >= depth
    assert deep.sum() > 1000
    assert np.all(inside_Q[deep])
    assert not np.all(inside_Q)  # it is an approximation


def test_a_stricter_depth_bound_keeps_more_rows():
    P = many_facets(400)
    centre = chebyshev_ball(P)[0]
    rows = [inner_simplify(P, 24, centre, depth=d, growth=3)[0].n_rows for d in (3e-2, 1e-3)]
    assert rows[0] < rows[1]


def test_depth_bound_out_of_reach_keeps_the_row_cap():
    P = many_facets(400)
    Q, _ = inner_simplify(P, 24, chebyshev_ball(P)[0], depth=1e-9, growth=2)
    assert Q.n_rows <= 2 * 24 + 5  # the cap, plus rows without an exact dual certificate
    X = uniform_in(P, 2000)
    inside_Q = np.all(X @ Q.A.T <= Q.b + 1e-12, axis=1)
    assert inside_Q.mean() > 0.5
    assert np.all(np.min(P.b - X[inside_Q] @ P.A.T, axis=1) >= -1e-9)


def test_growth_reaching_the_row_count_keeps_the_exact_piece():
    P = many_facets(100)
    assert 24 < P.n_rows <= 48
    Q, loss = inner_simplify(P, 24, chebyshev_ball(P)[0], depth=1e-9, growth=2)
    assert loss == 0.0 and Q.n_rows == P.n_rows
    np.testing.assert_array_equal(Q.A, P.A)


def load(tmp_path, synthesis):
    p = tmp_path / "di.toml"
    p.write_text(zoh_double_integrator_spec("di", 5, "[phases.park.synthesis]\n" + synthesis))
    return pwactl.load_spec(p)


@pytest.mark.parametrize("text, key, fragment", [
    ("approx_depth = 0", "approx_depth", "expected a distance in (0, 0.1)"),
    ("approx_depth = 0.5", "approx_depth", "expected a distance in (0, 0.1)"),
    ("row_growth = 0.5", "row_growth", "expected a factor in [1, 100]"),
    ("exact_steps = -1", "exact_steps", "expected an integer >= 0"),
    ("exact_steps = 1.5", "exact_steps", "expected an integer >= 0"),
])
def test_bad_approximation_keys_name_their_key_path(tmp_path, text, key, fragment):
    with pytest.raises(SpecError) as exc:
        load(tmp_path, text + "\n")
    assert exc.value.key == f"phases.park.synthesis.{key}"
    assert fragment in str(exc.value)


def test_approximation_keys_reach_the_options_and_defaults_stay(tmp_path):
    opt = load(tmp_path, "approx_depth = 1e-5\nrow_growth = 12\nexact_steps = 4\n").phase(
        "park").synthesis
    assert (opt.approx_depth, opt.row_growth, opt.exact_steps) == (1e-5, 12.0, 4)
    plain = load(tmp_path, "").phase("park").synthesis
    assert (plain.approx_depth, plain.row_growth, plain.exact_steps) == (None, 3.0, 0)
