"""Certified outer boxes and the box-ordered early exit of verify's exact margins:
the margin must be the one computed row by row with an independent LP (scipy HiGHS)."""

import numpy as np
import pytest
from scipy.optimize import linprog

from pwactl.geometry.operations import chebyshev_ball
from pwactl.geometry.polytope import Polytope
from pwactl.verify.context import certified_bbox
from pwactl.verify.exact import max_over


def _region(rng, n):
    A = np.vstack([rng.standard_normal((3 * n, n)), np.eye(n), -np.eye(n)])
    b = np.concatenate([np.ones(3 * n) + rng.uniform(0, 0.5, 3 * n), np.full(2 * n, 3.0)])
    return Polytope(A, b)


@pytest.mark.parametrize("seed", range(8))
def test_outer_box_contains_region_and_early_exit_keeps_margin(seed):
    rng = np.random.default_rng(seed)
    n = 2 + seed % 3
    P = _region(rng, n)
    assert np.isfinite(chebyshev_ball(P)[1])
    lo, hi, olo, ohi = certified_bbox(P)
    assert np.all(olo <= lo) and np.all(ohi >= hi)
    for j in range(n):  # independent LPs: the true box lies inside the outer box
        e = np.zeros(n)
        e[j] = 1.0
        top = -linprog(-e, A_ub=P.A, b_ub=P.b, bounds=[(None, None)] * n).fun
        bot = linprog(e, A_ub=P.A, b_ub=P.b, bounds=[(None, None)] * n).fun
        assert olo[j] <= bot + 1e-12 and top <= ohi[j] + 1e-12
    C = rng.standard_normal((40, n))
    d = rng.uniform(0.2, 6.0, 40)
    d[:3] = -0.1 if seed % 2 else d[:3]  # odd seeds: some rows fail
    # rows as given (max_over does not re-normalise: the caller's unit is the margin's unit)
    ref = min(d[k] + linprog(-C[k], A_ub=P.A, b_ub=P.b, bounds=[(None, None)] * n).fun
              for k in range(len(d)))
    full = max_over(P, C, d, box=(lo, hi), stop_at_failure=False)
    fast = max_over(P, C, d, box=(olo, ohi), outer=(olo, ohi), stop_at_failure=False)
    assert fast.failed == full.failed == (ref < -1e-7)
    assert abs(fast.value - ref) < 1e-7 and abs(full.value - ref) < 1e-7
