"""pwactl's mp-QP solver beside PPOPT on the same problems, in the same run.

    python bench/mpqp.py [--quick] [--timeout SEC] [--json FILE]

Installs PPOPT (``pip install ppopt``, also the ``bench`` extra of pyproject)
when it is missing, and builds the ahead-of-time compiled functions of the
solver (``python -m pwactl.mpqp.aot_build``) when there is no current build.
Problems: the condensed double-integrator MPC for N = 2..12, a 4-state
drivetrain in positive contact (the powertrain of the reference paper,
ZOH-discretised, regulated to an equilibrium) for N = 2..6, and random mp-QPs
with 2-5 parameters and 2-10 variables.

Two figures per tool, both the tool's own solve time:

* **fresh process**, as a user runs it: ``pwactl mpqp PROBLEM.npz -o SOL.h5
  --json`` in a new process (its reported ``seconds``; median of 3 runs while a
  run takes under 1 s; the whole command's wall time beside it), and each serial
  PPOPT algorithm (combinatorial, graph, geometric, combinatorial_graph) in a
  new process, its first solve (program construction excluded; median of 3
  processes for the fastest algorithm while under 1 s; killed after
  ``--timeout`` seconds);
* **in process**: best of 3 solves while a solve takes under 1 s, in a process
  that has solved before (pwactl: this one; PPOPT: the same fresh process,
  after its first solve).

The ratio is PPOPT's fastest algorithm over pwactl.  The optimisers are
compared at 200 sampled parameters (points where exactly one of the two says
"feasible" are counted apart), pwactl's from the file the command wrote.  The
machine is shared, so times are noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from pwactl.geometry.polytope import Polytope
from pwactl.law.linear_mpc import condensed_mpqp
from pwactl.model import zoh_discretize
from pwactl.mpqp import solve_mpqp
from pwactl.mpqp.solution_file import read_mpqp_solution

import scipy.optimize  # noqa: E402,F401  (the LPs' HiGHS fallback: imported by the command too)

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


def ensure_aot_build():
    """Which build of the compiled functions a fresh process uses, after building one if
    there is none for the current sources."""
    code = "import pwactl.mpqp.compiled as c; print(c.KERNELS)"
    which = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True).stdout.split()[-1]
    if which != "aot":
        print("building the ahead-of-time compiled functions (about a minute) ...", flush=True)
        subprocess.run([sys.executable, "-m", "pwactl.mpqp.aot_build"], check=True,
                       stdout=subprocess.DEVNULL)
        which = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                               check=True).stdout.split()[-1]
    return which


def save_problem(prob, path):
    H, f, F, A, b, B, Th = prob
    np.savez(path, H=H, f=f, F=F, A=A, b=b, B=B, Ath=Th.A, bth=Th.b)


def run_pwactl(prob, points):
    """In process: best of 3 while under 1 s."""
    best, sol = np.inf, None
    for _ in range(3):
        s = solve_mpqp(*prob)
        if s.seconds < best:
            best, sol = s.seconds, s
        if s.seconds > 1.0:
            break
    return sol, best


_CLI = "import sys; from pwactl.cli import main; sys.exit(main())"


def run_pwactl_fresh(npz, out, points):
    """``pwactl mpqp npz -o out --json`` in a fresh process: (reported seconds, wall seconds of
    the command, regions, optimiser at the points), medians of 3 runs while under 1 s."""
    secs, walls = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", _CLI, "mpqp", npz, "-o", out, "--json"],
                           capture_output=True, text=True, check=True)
        walls.append(time.perf_counter() - t0)
        report = json.loads(r.stdout)
        secs.append(report["seconds"])
        if report["seconds"] > 1.0:
            break
    sol = read_mpqp_solution(out)
    Z = np.array([sol.optimizer(x) for x in points])
    return statistics.median(secs), statistics.median(walls), report["regions"], Z


_PPOPT_CHILD = r"""
import json, os, sys, time
import numpy as np
from ppopt.mp_solvers.solve_mpqp import mpqp_algorithm, solve_mpqp
from ppopt.mpqp_program import MPQP_Program
npz, points, algorithm, warm = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4] == "1"
d = np.load(npz)
H, f, F, A, b, B, Ath, bth = (d[k] for k in ("H", "f", "F", "A", "b", "B", "Ath", "bth"))
out = os.dup(1)
os.dup2(os.open(os.devnull, os.O_WRONLY), 1)          # PPOPT prints progress lines
times = []
for _ in range(3 if warm else 1):
    prog = MPQP_Program(A, b.reshape(-1, 1), f.reshape(-1, 1), F, H, Ath, bth.reshape(-1, 1), B)
    t0 = time.perf_counter()
    sol = solve_mpqp(prog, getattr(mpqp_algorithm, algorithm))
    times.append(time.perf_counter() - t0)
    if times[-1] > 1.0:
        break
Z = []
for x in np.load(points):
    z = sol.evaluate(x.reshape(-1, 1))
    Z.append([float("nan")] * H.shape[0] if z is None else np.asarray(z).reshape(-1).tolist())
os.write(out, (json.dumps({"regions": len(sol.critical_regions), "first": times[0],
                           "best": min(times), "Z": Z}) + "\n").encode())
"""


def run_ppopt(npz, points_file, algorithm, timeout, warm=True):
    """One fresh process: ``(result, status)``; result has ``first`` (its first solve),
    ``best`` (best of 3 in that process while under 1 s), ``regions`` and ``Z``."""
    try:
        r = subprocess.run([sys.executable, "-c", _PPOPT_CHILD, npz, points_file, algorithm,
                            "1" if warm else "0"], capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, "timeout"
    if r.returncode != 0:
        return None, f"crashed (exit {r.returncode}): {r.stderr.strip().splitlines()[-1:]}"
    res = json.loads(r.stdout.strip().splitlines()[-1])
    res["Z"] = np.array(res["Z"], dtype=float)
    return res, "ok"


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
    print(f"compiled functions of a fresh pwactl process: {ensure_aot_build()}")
    for warm in (double_integrator(2), random_problem(3, 3, 3, 10)):   # this process's kernels
        solve_mpqp(*warm)
    rows = []
    timed_out = set()
    hdr = (f"{'problem':32s} {'nθ':>2s} {'nz':>2s} {'m':>3s} {'reg pw':>6s} {'reg pp':>6s} | "
           f"{'pwactl':>8s} {'wall':>6s} {'PPOPT':>8s} {'algo':>19s} {'ratio':>6s} | "
           f"{'pw in':>8s} {'pp in':>8s} {'ratio':>6s} | {'max|Δz|':>8s} {'1-sided':>7s}")
    print("fresh process: pwactl = `pwactl mpqp --json` seconds, wall = whole command; "
          "PPOPT = first solve\nin process: pw in / pp in = best of 3 in a warm process")
    print(hdr)
    print("-" * len(hdr))
    tmp = tempfile.mkdtemp(prefix="bench-mpqp-")
    for i, (name, prob) in enumerate(problems(args.quick)):
        H, f, F, A, b, B, Th = prob
        points = sample_points(Th, 200)
        npz, pts, out = (os.path.join(tmp, f"p{i}{ext}") for ext in (".npz", ".npy", ".h5"))
        save_problem(prob, npz)
        np.save(pts, points)
        sol, t_in = run_pwactl(prob, points)
        t_fresh, wall, n_fresh, Z = run_pwactl_fresh(npz, out, points)
        row = {"problem": name, "ntheta": F.shape[1], "nz": H.shape[0], "m": A.shape[0],
               "regions_pwactl": len(sol.regions), "regions_pwactl_fresh": n_fresh,
               "seconds_pwactl": t_in, "seconds_pwactl_fresh": t_fresh, "wall_pwactl_fresh": wall,
               "counters_pwactl": sol.counters, "ppopt": {}}
        family = name.split(" N=")[0] if " N=" in name else None
        if have_ppopt:
            for alg in PPOPT_ALGORITHMS:
                if (family, alg) in timed_out:
                    row["ppopt"][alg] = {"status": "skipped: timed out on a smaller instance"}
                    continue
                res, status = run_ppopt(npz, pts, alg, args.timeout)
                if status == "timeout" and family is not None:
                    timed_out.add((family, alg))
                if res is None:
                    row["ppopt"][alg] = {"status": status}
                    continue
                diff, one = compare(Z, res["Z"])
                row["ppopt"][alg] = {"status": "ok", "regions": res["regions"],
                                     "seconds_fresh": res["first"], "seconds": res["best"],
                                     "max_dz": diff, "one_sided": one}
        done = {a: r for a, r in row["ppopt"].items() if r["status"] == "ok"}
        if done:
            alg = min(done, key=lambda a: done[a]["seconds_fresh"])
            r = done[alg]
            if r["seconds_fresh"] < 1.0:          # median of 3 fresh processes, as for pwactl
                more = [run_ppopt(npz, pts, alg, args.timeout, warm=False)[0] for _ in range(2)]
                r["seconds_fresh"] = statistics.median(
                    [r["seconds_fresh"]] + [m["first"] for m in more if m is not None])
            in_alg = min(done, key=lambda a: done[a]["seconds"])
            row["fastest_ppopt"] = alg
            row["ratio_fresh"] = r["seconds_fresh"] / t_fresh
            row["ratio"] = done[in_alg]["seconds"] / t_in
            print(f"{name:32s} {F.shape[1]:2d} {H.shape[0]:2d} {A.shape[0]:3d} {len(sol.regions):6d} "
                  f"{r['regions']:6d} | {t_fresh:8.4f} {wall:6.2f} {r['seconds_fresh']:8.3f} "
                  f"{alg:>19s} {row['ratio_fresh']:6.1f} | {t_in:8.4f} "
                  f"{done[in_alg]['seconds']:8.3f} {row['ratio']:6.1f} | "
                  f"{r['max_dz']:8.1e} {r['one_sided']:7d}")
        else:
            why = ", ".join(f"{a}: {r['status']}" for a, r in row["ppopt"].items()) or "no PPOPT"
            if row["ppopt"] and all(r["status"] != "ok" for r in row["ppopt"].values()) and any(
                    r["status"].startswith(("timeout", "skipped")) for r in row["ppopt"].values()):
                row["ratio_fresh_above"] = args.timeout / t_fresh   # PPOPT took longer than this
                why = f"PPOPT > {args.timeout:g} s: ratio > {row['ratio_fresh_above']:.0f}; {why}"
            print(f"{name:32s} {F.shape[1]:2d} {H.shape[0]:2d} {A.shape[0]:3d} {len(sol.regions):6d} "
                  f"{'-':>6s} | {t_fresh:8.4f} {wall:6.2f}   ({why})")
        if n_fresh != len(sol.regions):
            print(f"  !! the command found {n_fresh} regions, this process {len(sol.regions)}")
        sys.stdout.flush()
        rows.append(row)
    for key, what in (("ratio_fresh", "fresh processes"), ("ratio", "in process")):
        # a PPOPT timeout counts with its lower bound (fresh: timeout / pwactl's time)
        ratios = [r.get(key, r.get(key + "_above")) for r in rows
                  if key in r or key + "_above" in r]
        if ratios:
            big = [r.get(key, r.get(key + "_above")) for r in rows
                   if (key in r or key + "_above" in r) and r["regions_pwactl"] >= 50]
            print(f"\nratio to PPOPT's fastest algorithm, {what}: min {min(ratios):.1f}x, "
                  f"median {np.median(ratios):.1f}x, max {max(ratios):.1f}x over {len(ratios)} "
                  f"problems; min {min(big, default=float('nan')):.1f}x over the {len(big)} "
                  f"with >= 50 regions")
    failed = [(r["problem"], a, v["status"]) for r in rows for a, v in r["ppopt"].items()
              if v["status"] != "ok"]
    for p, a, s in failed:
        print(f"PPOPT {a} on {p}: {s}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
