"""Geometry-kernel benchmark: `python bench/geometry.py` prints one table.

Rows: LPs/s of the LP core (fast path and general wrapper) vs scipy.optimize.linprog
(HiGHS) on the same tiny LPs in the same run; minimal() and one-input projection
(5-D -> 4-D, then minimal) per polytope with 20-60 rows; covering tests on 64 and
96 pieces in 4-D.  Timings are wall-clock on whatever else the machine is doing.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import linprog

from pwactl.geometry import (Polytope, covers, lp_counts, minimal, project, reset_lp_counts,
                             solve_lp, solve_lp_ineq)


def tiny_lps(rng, count):
    out = []
    for _ in range(count):
        n = int(rng.integers(2, 7))
        m = int(rng.integers(10, 61))
        A = rng.standard_normal((m, n))
        A /= np.linalg.norm(A, axis=1)[:, None]
        b = rng.uniform(0.1, 1.0, m)  # origin interior; bounded w.h.p. with m >> n
        out.append((rng.standard_normal(n), A, b))
    return out


def random_polytope(rng, n, m):
    """Box [-1,1]^n ∩ (m - 2n) random halfspaces at distance 0.3-1 from the origin."""
    k = max(m - 2 * n, 0)
    A = rng.standard_normal((k, n))
    A /= np.linalg.norm(A, axis=1)[:, None]
    eye = np.eye(n)
    return Polytope(np.vstack([eye, -eye, A]), np.concatenate([np.ones(2 * n),
                                                              rng.uniform(0.3, 1.0, k)]))


def grid(shape):
    cells = []
    for idx in np.ndindex(*shape):
        lo = np.array(idx, float) / np.array(shape)
        cells.append(Polytope.from_box(lo, lo + 1 / np.array(shape)))
    return cells


def timed(fn, items):
    t = time.perf_counter()
    for it in items:
        fn(it)
    return (time.perf_counter() - t) / len(items)


def main():
    rng = np.random.default_rng(0)
    rows = []
    lps = tiny_lps(rng, 3000)
    ok = [p for p in lps[:600] if linprog(p[0], A_ub=p[1], b_ub=p[2], bounds=(None, None),
                                          method="highs").status == 0]
    ok = (ok * 5)[:2000]
    t_fast = timed(lambda p: solve_lp_ineq(p[0], p[1], p[2]), ok)
    t_gen = timed(lambda p: solve_lp(p[0], p[1], p[2]), ok)
    t_hi = timed(lambda p: linprog(p[0], A_ub=p[1], b_ub=p[2], bounds=(None, None),
                                   method="highs"), ok[:300])
    rows.append(("tiny LP, solve_lp_ineq (dim 2-6, 10-60 rows)", f"{1 / t_fast:,.0f} LP/s",
                 f"{t_hi / t_fast:.0f}x linprog"))
    rows.append(("tiny LP, solve_lp (general wrapper)", f"{1 / t_gen:,.0f} LP/s",
                 f"{t_hi / t_gen:.0f}x linprog"))
    rows.append(("tiny LP, scipy linprog (HiGHS)", f"{1 / t_hi:,.0f} LP/s", "1x"))
    for m in (20, 40, 60):
        polys = [random_polytope(rng, 4, m) for _ in range(40)]
        reset_lp_counts()
        t = timed(minimal, polys)
        nlp = sum(lp_counts().values()) / len(polys)
        rows.append((f"minimal(), 4-D, {m} rows", f"{t * 1e3:.2f} ms/polytope",
                     f"{nlp:.0f} LPs/polytope"))
    for m in (20, 40, 60):
        polys = [random_polytope(rng, 5, m) for _ in range(20)]
        reset_lp_counts()
        t = timed(lambda P: project(P, [0, 1, 2, 3]), polys)
        nlp = sum(lp_counts().values()) / len(polys)
        rows.append((f"project 5-D -> 4-D + minimal, {m} rows", f"{t * 1e3:.2f} ms/polytope",
                     f"{nlp:.0f} LPs/polytope"))
    B = Polytope.from_box(np.zeros(4), np.ones(4))
    for shape in ((4, 4, 2, 2), (4, 3, 2, 4)):
        cells = grid(shape)
        k = len(cells)
        reset_lp_counts()
        t = time.perf_counter()
        yes = covers(B, cells)
        t_yes = time.perf_counter() - t
        n_yes = sum(lp_counts().values())
        reset_lp_counts()
        t = time.perf_counter()
        no = covers(B, cells[:k // 2] + cells[k // 2 + 1:])
        t_no = time.perf_counter() - t
        assert yes and not no
        rows.append((f"covers, 4-D box by {k} cells (covered)", f"{t_yes * 1e3:.0f} ms",
                     f"{n_yes} LPs"))
        rows.append((f"covers, {k - 1} cells (one missing)", f"{t_no * 1e3:.0f} ms",
                     f"{sum(lp_counts().values())} LPs"))
    w = max(len(r[0]) for r in rows)
    print(f"{'benchmark':<{w}}  {'figure':>20}  {'ratio / count':>18}")
    print("-" * (w + 42))
    for name, fig, ratio in rows:
        print(f"{name:<{w}}  {fig:>20}  {ratio:>18}")


if __name__ == "__main__":
    main()
