"""pwactl's mp-QP solver beside PPOPT on the same problems, in the same run.

    python bench/mpqp.py [--quick] [--timeout SEC] [--json FILE]

Installs PPOPT (``pip install ppopt``, also the ``bench`` extra of pyproject)
when it is missing.  Problems: the condensed double-integrator MPC for
N = 2..12, a 4-state drivetrain in positive contact (the powertrain of the
reference paper, ZOH-discretised, regulated to an equilibrium) for N = 2..6,
and random mp-QPs with 2-5 parameters and 2-10 variables.

For every problem: pwactl's region count and time (best of 3 while a run takes
under 1 s), each serial PPOPT algorithm (combinatorial, graph, geometric,
combinatorial_graph; each in its own process, killed after ``--timeout``
seconds; its solve time only, best of 3 by the same rule, the program's
construction and PPOPT's own constraint post-processing excluded), the ratio to the fastest PPOPT
algorithm, and the largest optimiser difference at 200 sampled parameters
(points where exactly one of the two says "feasible" are counted apart).
The machine is shared, so times are noisy.  Before the first timing, two small
problems are solved once untimed so that pwactl's compiled (numba) kernels are
loaded from numba's cache — or compiled, on a first run — as PPOPT's imports
and program construction are left out of its times.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import subprocess
import sys
import time

import numpy as np

from pwactl.geometry.polytope import Polytope
from pwactl.law.linear_mpc import condensed_mpqp
from pwactl.mpqp import solve_mpqp
from pwactl.model import zoh_discretize

PPOPT_ALGORITHMS = ("combinatorial", "graph", "geometric", "combinatorial_graph")


def ensure_ppopt():
    try:
        import ppopt  # noqa: F401
        return True, ""
    except ImportError:
        pass
    r = subprocess.run([sys.executable, "-m", "pip", "install", "ppopt"], capture_output=True,
                       text=True)
    try:
        import importlib

        importlib.invalidate_caches()
        importlib.import_module("ppopt")
        return True, "installed now"
    except ImportError:
        return False, (r.stderr or r.stdout).strip().splitlines()[-1:]


# -- problems --------------------------------------------------------------------------
def double_integrator(N):
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    return condensed_mpqp(A, B, np.eye(2), 1.0, np.eye(2), N, -5.0, 5.0, -1.0, 1.0)


def drivetrain(N):
    """Positive-contact powertrain (x = ω_m, ω_l, θ_d, T_m), regulated to the equilibrium
    with T_m = 20 Nm; θ = x0 - x_e over a modest box around it."""
    Jm, Jl, bm, bl, k, i, alpha, tau, Ts = 0.3, 140.0, 0.0, 5.6, 1e4, 12.0, 0.03, 0.1, 0.01
    Ac = np.array([[-bm / Jm, 0.0, -k / (Jm * i), 1.0 / Jm],
                   [0.0, -bl / Jl, k / Jl, 0.0],
                   [1.0 / i, -1.0, 0.0, 0.0],
                   [0.0, 0.0, 0.0, -1.0 / tau]])
    Bc = np.array([[0.0], [0.0], [0.0], [1.0 / tau]])
    fc = np.array([k * alpha / (Jm * i), -k * alpha / Jl, 0.0, 0.0])
    A, B, f = zoh_discretize(Ac, Bc, fc, Ts)
    ue = 20.0
    wl = i * ue / bl
    xe = np.array([i * wl, wl, alpha + bl * wl / k, ue])
    assert np.allclose(A @ xe + B[:, 0] * ue + f, xe, atol=1e-8)
    xlo = np.array([xe[0] - 60.0, xe[1] - 5.0, alpha, -20.0])
    xhi = np.array([xe[0] + 60.0, xe[1] + 5.0, alpha + 0.06, 150.0])
    Q = np.diag([1e-2, 1.0, 1e3, 1e-4])
    R = np.array([[1e-4]])
    return condensed_mpqp(A, B, Q, R, Q, N, xlo - xe, xhi - xe, -200.0 - ue, 150.0 - ue)


def random_problem(seed, nth, nz, m):
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((nz, nz))
    H = M @ M.T + 0.5 * np.eye(nz)
    f = rng.standard_normal(nz)
    F = rng.standard_normal((nz, nth))
    A = rng.standard_normal((m, nz))
    b = rng.uniform(0.5, 2.0, m)
    B = rng.standard_normal((m, nth))
    return H, f, F, A, b, B, Polytope.from_box(-np.ones(nth), np.ones(nth))


RANDOM = [(1, 2, 2, 8), (2, 2, 4, 10), (3, 3, 3, 10), (4, 3, 6, 12), (5, 4, 2, 8),
          (6, 4, 5, 10), (7, 5, 3, 8), (8, 5, 6, 10), (9, 2, 10, 12), (10, 3, 8, 10)]


def problems(quick):
    out = [(f"double integrator N={N}", double_integrator(N))
           for N in (range(2, 13) if not quick else (2, 6, 12))]
    out += [(f"drivetrain co+ N={N}", drivetrain(N)) for N in (range(2, 7) if not quick else (2, 4))]
    out += [(f"random s{s} nθ={a} nz={b} m={c}", random_problem(s, a, b, c))
            for s, a, b, c in (RANDOM if not quick else RANDOM[:4])]
    return out


# -- runners ---------------------------------------------------------------------------
def sample_points(theta, n, seed=0):
    from pwactl.geometry.operations import bounding_box

    lo, hi = bounding_box(theta)
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        X = rng.uniform(lo, hi, (4 * n, lo.size))
        pts.extend(X[theta.contains_points(X, 0.0)])
    return np.array(pts[:n])


def run_pwactl(prob, points):
    best, sol = np.inf, None
    for _ in range(3):
        s = solve_mpqp(*prob)
        if s.seconds < best:
            best, sol = s.seconds, s
        if s.seconds > 1.0:
            break
    Z = np.array([sol.optimizer(x) for x in points])
    return sol, best, Z


def _ppopt_child(prob, points, algorithm, queue):
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)   # PPOPT prints progress lines
    os.dup2(devnull, 1)
    from ppopt.mp_solvers.solve_mpqp import mpqp_algorithm, solve_mpqp as pp_solve
    from ppopt.mpqp_program import MPQP_Program

    H, f, F, A, b, B, Th = prob
    prog = MPQP_Program(A, b.reshape(-1, 1), f.reshape(-1, 1), F, H, Th.A, Th.b.reshape(-1, 1), B)
    dt = np.inf
    for _ in range(3):                 # best of 3 while fast, exactly as for pwactl
        t0 = time.perf_counter()
        sol = pp_solve(prog, getattr(mpqp_algorithm, algorithm))
        dt = min(dt, time.perf_counter() - t0)
        if dt > 1.0:
            break
    Z = []
    for x in points:
        z = sol.evaluate(x.reshape(-1, 1))
        Z.append(np.full(H.shape[0], np.nan) if z is None else np.asarray(z).reshape(-1))
    queue.put((len(sol.critical_regions), dt, np.array(Z)))


def run_ppopt(prob, points, algorithm, timeout):
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_ppopt_child, args=(prob, points, algorithm, q))
    p.start()
    t0 = time.perf_counter()
    result = None
    while time.perf_counter() - t0 < timeout:
        try:
            result = q.get(timeout=0.5)
            break
        except Exception:
            if not p.is_alive():
                break
    if result is None:
        status = "timeout" if p.is_alive() else f"crashed (exit {p.exitcode})"
        if p.is_alive():
            p.terminate()
        p.join(5)
        return None, status
    p.join(5)
    return result, "ok"


def compare(Z1, Z2):
    both = ~np.isnan(Z1[:, 0]) & ~np.isnan(Z2[:, 0])
    one = np.isnan(Z1[:, 0]) != np.isnan(Z2[:, 0])
    diff = float(np.abs(Z1[both] - Z2[both]).max()) if both.any() else float("nan")
    return diff, int(one.sum())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few problems only")
    ap.add_argument("--timeout", type=float, default=180.0, help="seconds per PPOPT run")
    ap.add_argument("--json", help="also write the rows as JSON here")
    args = ap.parse_args(argv)
    have_ppopt, note = ensure_ppopt()
    if not have_ppopt:
        print(f"PPOPT could not be installed: {note}; running pwactl only")
    for warm in (double_integrator(2), random_problem(3, 3, 3, 10)):   # load the numba kernels
        solve_mpqp(*warm)
    rows = []
    timed_out = set()
    hdr = (f"{'problem':34s} {'nθ':>2s} {'nz':>2s} {'m':>3s} {'reg pw':>6s} {'reg pp':>6s} "
           f"{'t pwactl':>9s} {'t PPOPT':>9s} {'algo':>19s} {'ratio':>7s} {'max|Δz|':>8s} {'1-sided':>7s}")
    print(hdr)
    print("-" * len(hdr))
    for name, prob in problems(args.quick):
        H, f, F, A, b, B, Th = prob
        points = sample_points(Th, 200)
        sol, t_pw, Z = run_pwactl(prob, points)
        row = {"problem": name, "ntheta": F.shape[1], "nz": H.shape[0], "m": A.shape[0],
               "regions_pwactl": len(sol.regions), "seconds_pwactl": t_pw,
               "counters_pwactl": sol.counters, "ppopt": {}}
        family = name.split(" N=")[0] if " N=" in name else None
        if have_ppopt:
            for alg in PPOPT_ALGORITHMS:
                if (family, alg) in timed_out:
                    row["ppopt"][alg] = {"status": "skipped: timed out on a smaller instance"}
                    continue
                res, status = run_ppopt(prob, points, alg, args.timeout)
                if status == "timeout" and family is not None:
                    timed_out.add((family, alg))
                if res is None:
                    row["ppopt"][alg] = {"status": status}
                    continue
                n, dt, Zp = res
                diff, one = compare(Z, Zp)
                row["ppopt"][alg] = {"status": "ok", "regions": n, "seconds": dt,
                                     "max_dz": diff, "one_sided": one}
        done = {a: r for a, r in row["ppopt"].items() if r["status"] == "ok"}
        if done:
            alg = min(done, key=lambda a: done[a]["seconds"])
            r = done[alg]
            row["fastest_ppopt"] = alg
            row["ratio"] = r["seconds"] / t_pw
            print(f"{name:34s} {F.shape[1]:2d} {H.shape[0]:2d} {A.shape[0]:3d} {len(sol.regions):6d} "
                  f"{r['regions']:6d} {t_pw:9.4f} {r['seconds']:9.3f} {alg:>19s} "
                  f"{row['ratio']:7.1f} {r['max_dz']:8.1e} {r['one_sided']:7d}")
        else:
            why = ", ".join(f"{a}: {r['status']}" for a, r in row["ppopt"].items()) or "no PPOPT"
            print(f"{name:34s} {F.shape[1]:2d} {H.shape[0]:2d} {A.shape[0]:3d} {len(sol.regions):6d} "
                  f"{'-':>6s} {t_pw:9.4f}   ({why})")
        sys.stdout.flush()
        rows.append(row)
    ratios = [r["ratio"] for r in rows if "ratio" in r]
    if ratios:
        print(f"\nratio to PPOPT's fastest algorithm: min {min(ratios):.1f}x, "
              f"median {np.median(ratios):.1f}x, max {max(ratios):.1f}x over {len(ratios)} problems")
    failed = [(r["problem"], a, v["status"]) for r in rows for a, v in r["ppopt"].items()
              if v["status"] != "ok"]
    for p, a, s in failed:
        print(f"PPOPT {a} on {p}: {s}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
