"""What eval accepts is what verify proves: stored regions are inset by the acceptance
tolerance, verify checks them relaxed by it, and float32 rounding only shrinks them."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pwactl.export.float32 import FRAME_REACH, _rows_inward
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import ACCEPT_SLACK, CONTAIN_TOL
from pwactl.law.region_law import stored_region
from pwactl.scaling import Scaling
from pwactl.verify.scaled import accepted_set


def test_accepted_set_of_a_stored_region_is_the_computed_region_and_the_slack():
    rng = np.random.default_rng(3)
    sc = Scaling(np.array([300.0, 30.0, 0.0]), np.array([400.0, 25.0, 0.1]),
                 np.zeros(1), np.ones(1))
    P = Polytope(rng.normal(size=(9, 3)), rng.uniform(0.5, 2.0, 9))
    got = accepted_set(sc, stored_region(P, sc))
    want = sc.state_set(P)
    np.testing.assert_allclose(got.A, want.A, atol=1e-15)
    np.testing.assert_allclose(got.b, want.b + ACCEPT_SLACK, rtol=0, atol=1e-14)
    # the stored rows are CONTAIN_TOL - ACCEPT_SLACK inside, a distance in scaled units
    Z = sc.state_set(stored_region(P, sc))
    np.testing.assert_allclose(want.b - Z.b, CONTAIN_TOL - ACCEPT_SLACK, rtol=1e-6)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 5))
def test_float32_rows_accept_only_what_the_double_rows_accept(seed, n):
    """Brute force: at states in the frame's box that the rounded rows accept (with the
    acceptance tolerance), the double rows accept too; rows rounded inward, at most a few
    float32 units."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(6, n))
    A /= np.linalg.norm(A, axis=1)[:, None]
    b = rng.uniform(-0.5, 1.0, 6)
    A32, b32 = _rows_inward(A, b)
    assert np.all(A32.astype(np.float32).astype(np.float64) == A32)
    assert np.all(b32.astype(np.float32).astype(np.float64) == b32)
    assert np.all(b32 <= b) and np.all(b - b32 <= 1e-6)
    Z = rng.uniform(-FRAME_REACH, FRAME_REACH, (4000, n))
    # states on the rounded rows' acceptance boundary, the hardest ones
    k = rng.integers(0, 6, 4000)
    Z += ((b32[k] + CONTAIN_TOL - np.einsum("ij,ij->i", A32[k], Z)) /
          np.einsum("ij,ij->i", A32[k], A32[k]))[:, None] * A32[k]
    Z = Z[np.all(np.abs(Z) <= FRAME_REACH, axis=1)]
    acc32 = np.all(Z @ A32.T - b32 <= CONTAIN_TOL, axis=1)
    acc = np.all(Z @ A.T - b <= CONTAIN_TOL, axis=1)
    assert not np.any(acc32 & ~acc)
