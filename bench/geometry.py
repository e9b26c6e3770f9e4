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


def infeasible_unbounded_lps(rng, count):
    """Half infeasible (two parallel rows cut the set away), half unbounded (-e0 recedes)."""
    out = []
    for k in range(count):
        n = int(rng.integers(2, 7))
        m = int(rng.integers(10, 41))
        A = rng.standard_normal((m, n))
        x0 = rng.standard_normal(n)
        b = A @ x0 + rng.uniform(0.01, 2.0, m)
        if k % 2:
            a = rng.standard_normal(n)
            A = np.vstack([A, a, -a])
            b = np.concatenate([b, [a @ x0 - 1.0, -(a @ x0) - 0.5]])
            c = rng.standard_normal(n)
        else:
            A[:, 0] = np.abs(A[:, 0]) + 0.1
            c = np.eye(n)[0]
        out.append((c, A, b))
    return out


_BARE: dict = {}


def bare_daqp(p):
    """daqp.solve alone (cached zero H / lower bounds / senses): the floor for the LP core."""
    import daqp

    c, A, b = p
    m, n = A.shape
    ws = _BARE.get((m, n))
    if ws is None:
        ws = _BARE[(m, n)] = (np.zeros((n, n)), np.full(m, -1e30), np.zeros(m, dtype=np.int32))
    return daqp.solve(ws[0], c, A, b, ws[1], ws[2])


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


def timed(fn, items, reps=1):
    """Seconds per item, best of ``reps`` passes (the machine is shared)."""
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        for it in items:
            fn(it)
        best = min(best, (time.perf_counter() - t) / len(items))
    return best


def main():
    rng = np.random.default_rng(0)
    rows = []
    lps = tiny_lps(rng, 3000)
    ok = [p for p in lps[:600] if linprog(p[0], A_ub=p[1], b_ub=p[2], bounds=(None, None),
                                          method="highs").status == 0]
    ok = (ok * 5)[:2000]
    t_fast = timed(lambda p: solve_lp_ineq(p[0], p[1], p[2]), ok, reps=3)
    t_gen = timed(lambda p: solve_lp(p[0], p[1], p[2]), ok, reps=3)
    t_hi = timed(lambda p: linprog(p[0], A_ub=p[1], b_ub=p[2], bounds=(None, None),
                                   method="highs"), ok[:300])
    t_bare = timed(bare_daqp, ok, reps=3)
    rows.append(("tiny LP, solve_lp_ineq (dim 2-6, 10-60 rows)", f"{1 / t_fast:,.0f} LP/s",
                 f"{t_hi / t_fast:.0f}x linprog"))
    rows.append(("  per call: solve_lp_ineq vs bare daqp.solve", f"{t_fast * 1e6:.1f} us",
                 f"bare {t_bare * 1e6:.1f} us"))
    rows.append(("tiny LP, solve_lp (general wrapper)", f"{1 / t_gen:,.0f} LP/s",
                 f"{t_hi / t_gen:.0f}x linprog"))
    rows.append(("tiny LP, scipy linprog (HiGHS)", f"{1 / t_hi:,.0f} LP/s", "1x"))
    bad = infeasible_unbounded_lps(rng, 200)
    reset_lp_counts()
    t_bad = timed(lambda p: solve_lp_ineq(p[0], p[1], p[2]), bad)
    n_hi = lp_counts().get("highs", 0)
    t_bad_hi = timed(lambda p: linprog(p[0], A_ub=p[1], b_ub=p[2], bounds=(None, None),
                                       method="highs"), bad[:100])
    rows.append(("infeasible/unbounded LP, solve_lp_ineq", f"{t_bad * 1e6:.0f} us/LP",
                 f"{n_hi}/{len(bad)} to HiGHS"))
    rows.append(("infeasible/unbounded LP, scipy linprog", f"{t_bad_hi * 1e6:.0f} us/LP",
                 f"{t_bad_hi / t_bad:.0f}x slower"))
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
