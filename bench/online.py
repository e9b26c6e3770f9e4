"""On-line evaluation benchmark: exported C (search tree vs. sequential) and ctrl.evaluate.

Usage::

    python bench/online.py [RESULT.h5 ...] [--points 20000] [--reps 20] [--per-state 4000]
                           [--json FILE] [--leaf-rows N] [--max-candidates N]

Laws: each RESULT.h5 in turn (in one run, so that a clipped law and the region
law of the same layers are measured side by side: the first file is the
baseline of the final comparison), else ``out/powertrain.h5`` if it exists,
else a synthetic 4-D law (``pwactl.export.synthetic.triangulated_law(n=4,
cells=3)``: 2217 regions, a perturbed Kuhn triangulation in five overlapping
layers with holes).  The output says which.

Per phase:

- **Tables**: the bytes of the exported C tables, float64 and float32, by part
  (location tree and region rows, law, a clipped law's bounds, frame/target/inputs).
- **Mean C time**: a small C driver (``-O2``) loops over the states ``reps``
  times with ``clock_gettime`` around the loop (no Python or ctypes overhead),
  on states uniform in the law's box (*box*, mostly outside K_N) and on states
  inside K_N (*inside*).
- **Worst C time over states inside K_N** (``--per-state``): that many inside
  states plus up to 10 states in each region (first hit = that region: the
  deepest ones included), each timed alone (20 calls in a row, best of 3
  timings); the 20 slowest are timed again (200 calls, best of 5) and the worst
  of those is the figure, with the median and the 99.9th percentile.
- **ctrl.evaluate** of 10^6 states (box and inside; wall and CPU seconds, the
  kernel runs on every core), and on the inside states the time ``law_inputs``
  (the gain and, for a clipped law, the clip to the bounds) takes alone: the fastest of
  ``PYTHON_CALLS`` calls each.

C times are CPU time of the driver's thread (``CLOCK_THREAD_CPUTIME_ID``): the machine
is shared, and wall time counts the time other processes run.

A result file's problem gives the export its scaled coordinates, admissible
inputs and targets (as ``pwactl export`` does).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DRIVER = r"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "pwactl_controller.h"

#define MAXP 1000000
static double X[MAXP][PWACTL_N];

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);  /* CPU time: the machine is shared */
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static double T[MAXP];

/* Per-state cost of the tree function (argv[4] "perstate"; "perstate_seq": the sequential
 * search): each state is evaluated `inner` times in a row and
 * timed; the smallest of `trials` such timings (the one least disturbed by the rest of the
 * machine) divided by `inner` is the state's time, written to `out` (ns). */
static int per_state(size_t np, int inner, int trials, const char *out, int sequential)
{
    size_t i;
    int a, k;
    double u[PWACTL_M], s = 0.0;
    long sum = 0;
    FILE *f;
    for (i = 0; i < np; ++i) {
        double best = 1e30;
        for (k = 0; k < trials; ++k) {
            double t0 = now(), t;
            for (a = 0; a < inner; ++a)
                sum += sequential ? PWACTL_SEQ(X[i], u) : PWACTL_EVAL(X[i], u);
            t = now() - t0;
            s += u[0];
            if (t < best)
                best = t;
        }
        T[i] = 1e9 * best / inner;
    }
    f = fopen(out, "wb");
    if (!f) return 2;
    fwrite(T, sizeof(double), np, f);
    fclose(f);
    printf("checksum %ld %g\n", sum, s);
    return 0;
}

int main(int argc, char **argv)
{
    FILE *f;
    size_t np, i;
    int reps, r, k;
    double u[PWACTL_M], t0, t1, usum = 0.0;
    long sum[2] = {0, 0}, mismatch = 0, inside = 0;
    if (argc < 3) return 2;
    f = fopen(argv[1], "rb");
    if (!f) return 2;
    np = fread(X, sizeof(double) * PWACTL_N, MAXP, f);
    fclose(f);
    reps = atoi(argv[2]);
    if (argc == 6)
        return per_state(np, reps, atoi(argv[3]), argv[5], argv[4][8] == '_');
    for (i = 0; i < np; ++i) {
        int a = PWACTL_EVAL(X[i], u), b = PWACTL_SEQ(X[i], u);
        mismatch += (a != b);
        inside += (a >= 0);
    }
    for (k = 0; k < 2; ++k) {
        t0 = now();
        for (r = 0; r < reps; ++r)
            for (i = 0; i < np; ++i) {
                sum[k] += k == 0 ? PWACTL_EVAL(X[i], u) : PWACTL_SEQ(X[i], u);
                usum += u[0];
            }
        t1 = now();
        printf("%s %.3f\n", k == 0 ? "tree_ns" : "sequential_ns",
               1e9 * (t1 - t0) / ((double)reps * (double)np));
    }
    printf("mismatch %ld\ninside %ld\npoints %lu\nchecksum %ld %g\n", mismatch, inside,
           (unsigned long)np, sum[0] - sum[1], usum);
    return 0;
}
"""


def load_law(path):
    """(name, {phase: law}, controller or None, spec_hash, problem or None)."""
    import pwactl

    if path is not None and Path(path).exists():
        ctrl = pwactl.load(path)
        laws = {k: ctrl.laws[k] for k in ctrl.phase_names if len(ctrl.laws[k])}
        return (f"result file {path}", laws, ctrl, str(ctrl.attrs.get("spec_hash", "")),
                ctrl.problem)
    from pwactl.export.synthetic import triangulated_law

    law = triangulated_law(n=4, cells=3, m=1, rng=np.random.default_rng(0))
    return ("synthetic 4-D law (triangulated_law(n=4, cells=3))", {"synthetic": law}, None,
            "", None)


def _evaluator(ctrl, law):
    """``evaluate(X, phase) -> region``: ``ctrl.evaluate``, or for a bare law its search
    tree plus ``F x + G``."""
    if ctrl is not None:
        return lambda X, phase: ctrl.evaluate(X, phase=phase).region
    from pwactl.locate import build_search_tree

    loc = build_search_tree(law)

    def evaluate(X, phase):
        r = loc.locate(X)
        ok = r >= 0
        np.einsum("kij,kj->ki", law.F[r[ok]], X[ok])
        return r

    return evaluate


def _run(exe, pts, *args):
    run = subprocess.run([str(exe), str(pts), *map(str, args)], check=True, capture_output=True,
                         text=True)
    return dict(line.split(" ", 1) for line in run.stdout.strip().splitlines())


def region_states(evaluate, name, law, ctrl, per_region, rng):
    """Up to ``per_region`` states whose first hit is each region (sampled in the region's
    bounding box), stacked."""
    if ctrl is None:
        return np.zeros((0, law.regions.dim))
    geo = ctrl.law_geometry[name]
    out = []
    for r in range(len(law)):
        lo, hi = geo["bbox_lo"][r], geo["bbox_hi"][r]
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            continue
        P = rng.uniform(lo, hi, (2000, lo.size))
        out.append(P[evaluate(P, name) == r][:per_region])
    return np.vstack(out) if out else np.zeros((0, law.regions.dim))


def per_state_times(exe, X, work):
    """Per-state C time (ns) of the tree function at the states ``X``; the 20 slowest
    re-timed longer.  Returns (times, confirmed worst time, its state)."""
    pts, out = Path(work) / "ps.bin", Path(work) / "ps_times.bin"
    X.astype(np.float64).tofile(pts)
    _run(exe, pts, 20, 3, "perstate", out)
    t = np.fromfile(out, dtype=np.float64)
    slow = np.argsort(t)[-20:]
    X[slow].astype(np.float64).tofile(pts)
    _run(exe, pts, 200, 5, "perstate", out)
    t[slow] = np.fromfile(out, dtype=np.float64)
    k = int(np.argmax(t))
    return t, float(t[k]), X[k]


#: Python calls timed per figure: the fastest counts (the first may compile a kernel, and
#: the shared machine's load varies one call by up to 2x).
PYTHON_CALLS = 3


def _best_call(f, *args):
    """``(result, wall s, CPU s)`` of the fastest of ``PYTHON_CALLS`` calls ``f(*args)``."""
    best = None
    for _ in range(PYTHON_CALLS):
        t0, c0 = time.perf_counter(), time.process_time()
        res = f(*args)
        t = (time.perf_counter() - t0, time.process_time() - c0)
        if best is None or t[0] < best[1]:
            best = (res, t[0], t[1])
    return best


def bench_phase(name, law, ctrl, spec_hash, n_points, reps, n_per_state, workdir, compiler,
                tree_options, problem=None):
    from pwactl.export import export_c
    from pwactl.export.c_build import C_FLAGS

    evaluate = _evaluator(ctrl, law)
    out = {"phase": name, "regions": len(law), "clipped": law.bounds is not None,
           "bound_rows": 0 if law.bounds is None else int(law.bounds.offsets[-1])}
    for f32 in (False, True):
        d = Path(workdir) / f"{name}_{'f32' if f32 else 'f64'}"
        t0 = time.perf_counter()
        res = export_c({name: law}, d, phase=name, float32=f32, spec_hash=spec_hash,
                       problem=problem, **tree_options)
        info = res.phases[name]
        key = "float32" if f32 else "float64"
        out[key] = {"table_bytes": info["table_bytes"], "table_parts": info["table_parts"],
                    "export_seconds": time.perf_counter() - t0,
                    "tree": info["tree"], "tree_build_seconds": info["build_seconds"],
                    "tree_lps": info["lps"]}
        if f32:
            continue
        drv = d / "driver.c"
        drv.write_text(DRIVER)
        exe = d / "driver"
        cmd = [compiler, *C_FLAGS, "-DPWACTL_EVAL=pwactl_eval", "-DPWACTL_SEQ=pwactl_eval_sequential",
               "-I", str(d), str(drv), str(res.source), "-o", str(exe)]
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        lo, hi = np.array(info["box_lo"]), np.array(info["box_hi"])
        n = lo.size
        rng = np.random.default_rng(0)
        X = rng.uniform(lo, hi, (n_points, n))
        evaluate(X[:1000], name)  # warm-up (tree construction, kernel compilation)
        pool = rng.uniform(lo, hi, (50 * n_points, n))
        r = evaluate(pool, name)
        inside = pool[r >= 0][:n_points]
        sets = {"box": X}
        if inside.shape[0]:
            sets["inside"] = inside
        out["c"] = {}
        for label, P in sets.items():
            pts = d / f"points_{label}.bin"
            P.astype(np.float64).tofile(pts)
            vals = _run(exe, pts, reps)
            c = {"tree_ns": float(vals["tree_ns"]), "sequential_ns": float(vals["sequential_ns"]),
                 "tree_vs_sequential_mismatches": int(vals["mismatch"]),
                 "inside_fraction": int(vals["inside"]) / P.shape[0], "points": int(P.shape[0]),
                 "reps": reps}
            c["speedup"] = c["sequential_ns"] / c["tree_ns"]
            Pb = np.resize(P, (10 ** 6, n))
            reg, c["python_batch_s"], c["python_batch_cpu_s"] = _best_call(evaluate, Pb, name)
            if label == "inside" and ctrl is not None:
                from pwactl.law.table import law_inputs

                ok = reg >= 0
                _, c["law_inputs_s"], c["law_inputs_cpu_s"] = _best_call(
                    law_inputs, law, reg[ok], Pb[ok])
            out["c"][label] = c
        if n_per_state and inside.shape[0]:
            Xs = np.vstack([inside[:n_per_state],
                            region_states(evaluate, name, law, ctrl, 10, rng)])
            t, worst, x_worst = per_state_times(exe, Xs, d)
            reg_w = int(evaluate(x_worst[None, :], name)[0])
            out["per_state"] = {"states": int(Xs.shape[0]), "median_ns": float(np.median(t)),
                                "p999_ns": float(np.quantile(t, 0.999)), "worst_ns": worst,
                                "worst_state": x_worst.tolist(), "worst_region": reg_w,
                                "worst_layer": int(law.layer[reg_w]) if reg_w >= 0 else -1}
    return out


def _print_phase(r):
    t = r["float64"]["tree"]
    kind = f"clipped, {r['bound_rows']} bound rows" if r["clipped"] else "region law"
    print(f"[{r['phase']}] {r['regions']} regions ({kind}); tree built in "
          f"{r['float64']['tree_build_seconds']:.1f} s: {t['groups']} groups, "
          f"{t['nodes']} nodes, depth {t['depth']}, hyperplane evaluations worst "
          f"{t['worst_evaluations']} (bound) / mean over leaves {t['mean_evaluations']:.1f}")
    for label, c in r["c"].items():
        extra = (f"; of which law_inputs {c['law_inputs_s']:.3f} s ({c['law_inputs_cpu_s']:.3f} s CPU)"
                 if "law_inputs_s" in c else "")
        print(f"  {label:6s}: C tree {c['tree_ns']:.1f} ns/eval, sequential "
              f"{c['sequential_ns']:.1f} ns/eval (x{c['speedup']:.1f}); "
              f"{100 * c['inside_fraction']:.0f}% inside; mismatches "
              f"{c['tree_vs_sequential_mismatches']}; ctrl.evaluate of 10^6: "
              f"{c['python_batch_s']:.3f} s ({c['python_batch_cpu_s']:.3f} s CPU){extra}")
    if "per_state" in r:
        p = r["per_state"]
        print(f"  per state inside K_N ({p['states']} states): C tree median {p['median_ns']:.0f} ns, "
              f"99.9% {p['p999_ns']:.0f} ns, worst {p['worst_ns']:.0f} ns (region "
              f"{p['worst_region']}, layer {p['worst_layer']})")
    for key in ("float64", "float32"):
        parts = ", ".join(f"{k} {v}" for k, v in r[key]["table_parts"].items())
        print(f"  tables {key}: {r[key]['table_bytes']} B ({parts})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="*")
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--per-state", type=int, default=4000,
                    help="inside states timed one by one (0: no per-state timing)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--leaf-rows", type=int, default=None, help="tree option (default: builder's)")
    ap.add_argument("--max-candidates", type=int, default=None, help="tree option")
    args = ap.parse_args(argv)
    from pwactl.export.c_build import find_c_compiler

    compiler = find_c_compiler()
    if compiler is None:
        sys.exit("bench/online.py: no C compiler (gcc or cc) on PATH")
    paths = args.results or [("out/powertrain.h5" if Path("out/powertrain.h5").exists() else None)]
    opts = {k: v for k, v in (("leaf_rows", args.leaf_rows),
                              ("max_candidates", args.max_candidates)) if v is not None}
    reports = []
    for path in paths:
        source, laws, ctrl, spec_hash, problem = load_law(path)
        report = {"law": source, "compiler": compiler, "phases": []}
        print(f"law: {source}")
        with tempfile.TemporaryDirectory() as work:
            for name, law in laws.items():
                r = bench_phase(name, law, ctrl, spec_hash, args.points, args.reps,
                                args.per_state, work, compiler, opts, problem)
                report["phases"].append(r)
                _print_phase(r)
        for key in ("float64", "float32"):
            total = sum(p[key]["table_bytes"] for p in report["phases"])
            print(f"all phases: tables {total} B ({key})")
        reports.append(report)
    if len(reports) > 1:
        print("\ncomparison (first file = baseline): tables f64 / f32 kB, C worst inside ns, "
              "C mean inside ns, ctrl.evaluate 10^6 inside s, per phase")
        for rep in reports:
            cells = []
            for p in rep["phases"]:
                c = p["c"].get("inside", {})
                w = p.get("per_state", {}).get("worst_ns", float("nan"))
                cells.append(f"{p['phase']}: {p['float64']['table_bytes'] / 1000:.0f} / "
                             f"{p['float32']['table_bytes'] / 1000:.0f} kB, {w:.0f} ns, "
                             f"{c.get('tree_ns', float('nan')):.0f} ns, "
                             f"{c.get('python_batch_s', float('nan')):.2f} s")
            print(f"  {rep['law']}: " + "; ".join(cells))
    if args.json:
        Path(args.json).write_text(json.dumps(reports if len(reports) > 1 else reports[0], indent=2))
    return reports


if __name__ == "__main__":
    main()
