"""Exactness at every region (``python bench/mpqp_centres.py``): pwactl's optimizer and
PPOPT's at the Chebyshev centre of each of pwactl's regions, against a direct QP solve
(cvxpy + Clarabel), on the degenerate drivetrain problems of ``bench/mpqp.py``.

``bench/mpqp.py`` compares the two tools at 200 uniform samples of Θ, which seldom fall in
thin regions; here every region of pwactl's partition is visited once.  The centres are
computed in pwactl's scaled θ (Θ's box mapped to [-1, 1]^n), where the LPs are well
conditioned.  Needs PPOPT (``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from mpqp import drivetrain  # noqa: E402  (the same problems as bench/mpqp.py)

TOL = 1e-5  # relative: |z - z_QP| / (1 + max |z_QP|)


def _ppopt(prob, algorithm):
    from ppopt.mp_solvers.solve_mpqp import mpqp_algorithm, solve_mpqp as pp_solve
    from ppopt.mpqp_program import MPQP_Program

    H, f, F, A, b, B, Th = prob
    prog = MPQP_Program(A, b.reshape(-1, 1), f.reshape(-1, 1), F, H, Th.A, Th.b.reshape(-1, 1), B)
    devnull = os.open(os.devnull, os.O_WRONLY)
    out = os.dup(1)
    os.dup2(devnull, 1)  # PPOPT prints progress lines
    try:
        return pp_solve(prog, getattr(mpqp_algorithm, algorithm))
    finally:
        os.dup2(out, 1)


def main():
    import cvxpy as cp

    from pwactl.geometry.operations import bounding_box, chebyshev_ball
    from pwactl.geometry.polytope import Polytope
    from pwactl.mpqp import solve_mpqp

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizons", default="2,3,4", help="drivetrain N values (default 2,3,4)")
    args = ap.parse_args()
    print(f"{'problem':18s} {'regions pw/pp':>13s} {'pwactl off':>10s} {'PPOPT none':>10s} "
          f"{'PPOPT off':>9s}")
    for N in (int(v) for v in args.horizons.split(",")):
        prob = drivetrain(N)
        H, f, F, A, b, B, Th = prob
        sol = solve_mpqp(*prob)
        pp = _ppopt(prob, "combinatorial_graph" if N <= 3 else "graph")
        lo, hi = bounding_box(Th)
        c0, D = 0.5 * (lo + hi), np.where(hi > lo, 0.5 * (hi - lo), 1.0)
        z, th = cp.Variable(H.shape[0]), cp.Parameter(F.shape[1])
        qp = cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(0.5 * (H + H.T)))
                                    + (f + F @ th) @ z), [A @ z <= b + B @ th])
        ours = none = theirs = 0
        for r in sol.regions:
            P = r.polytope
            cz, _ = chebyshev_ball(Polytope(P.A * D, P.b - P.A @ c0))
            c = c0 + D * cz
            th.value = c
            qp.solve(solver=cp.CLARABEL)
            if qp.status != "optimal":
                raise SystemExit(f"drivetrain N={N}: the QP at a region centre is {qp.status}")
            scale = 1.0 + np.abs(z.value).max()
            ours += np.abs(r.K @ c + r.k - z.value).max() / scale > TOL
            zp = pp.evaluate(c.reshape(-1, 1))
            if zp is None:
                none += 1
            elif np.abs(np.asarray(zp).ravel() - z.value).max() / scale > TOL:
                theirs += 1
        print(f"drivetrain N={N:<7d} {len(sol.regions):6d}/{len(pp.critical_regions):<6d} "
              f"{ours:10d} {none:10d} {theirs:9d}", flush=True)
    print(f"(counts of pwactl's region centres; 'off': optimizer differs from the QP by more "
          f"than {TOL:g} relative; 'none': PPOPT's partition has no region there)")


if __name__ == "__main__":
    main()
