"""On-line evaluation benchmark: exported C (search tree vs. sequential) and ctrl.evaluate.

Usage::

    python bench/online.py [RESULT.h5] [--points 20000] [--reps 20] [--json FILE]

Law: RESULT.h5, else ``out/powertrain.h5`` if it exists, else a synthetic 4-D
law (``pwactl.export.synthetic.triangulated_law(n=4, cells=3)``: 2217
regions, a perturbed Kuhn triangulation in five overlapping layers with
holes).  The output says which.

C timings come from a small C driver (``-O2``) that loops over the states
``reps`` times with ``clock_gettime`` around the loop, so no Python or ctypes
overhead is included; states are uniform in the law's bounding box (the share
inside the controllable set is printed).  The Python figure is the batch
evaluation of the same states: ``ctrl.evaluate(X, phase=...)`` for a result
file, the same search tree (``pwactl.locate.build_search_tree``) plus ``F x + G``
for the synthetic law.  A result file's problem gives the export its scaled
coordinates, admissible inputs and targets (as ``pwactl export`` does).  Every timing is done twice: on states uniform in the
law's box (mostly outside the controllable set, as a batch sweep would be) and
on states inside it (those of a running controller).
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

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "pwactl_controller.h"

#define MAXP 1000000
static double X[MAXP][PWACTL_N];

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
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
    """(name, {phase: law}, evaluate(X, phase) callable, spec_hash, problem or None)."""
    import pwactl

    if path is not None and Path(path).exists():
        ctrl = pwactl.load(path)
        laws = {k: ctrl.laws[k] for k in ctrl.phase_names}

        def evaluate(X, phase):
            return ctrl.evaluate(X, phase=phase).region

        return (f"result file {path}", laws, evaluate, str(ctrl.attrs.get("spec_hash", "")),
                ctrl.problem)
    from pwactl.export.synthetic import triangulated_law
    from pwactl.locate import build_search_tree

    law = triangulated_law(n=4, cells=3, m=1, rng=np.random.default_rng(0))
    loc = build_search_tree(law)

    def evaluate(X, phase):
        r = loc.locate(X)
        ok = r >= 0
        np.einsum("kij,kj->ki", law.F[r[ok]], X[ok])
        return r

    return ("synthetic 4-D law (triangulated_law(n=4, cells=3))", {"synthetic": law}, evaluate,
            "", None)


def bench_phase(name, law, evaluate, spec_hash, n_points, reps, workdir, compiler, tree_options,
                problem=None):
    from pwactl.export import export_c
    from pwactl.export.c_build import C_FLAGS

    out = {"phase": name, "regions": len(law)}
    for f32 in (False, True):
        d = Path(workdir) / f"{name}_{'f32' if f32 else 'f64'}"
        t0 = time.perf_counter()
        res = export_c({name: law}, d, phase=name, float32=f32, spec_hash=spec_hash,
                       problem=problem, **tree_options)
        info = res.phases[name]
        key = "float32" if f32 else "float64"
        out[key] = {"table_bytes": info["table_bytes"], "export_seconds": time.perf_counter() - t0,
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
            run = subprocess.run([str(exe), str(pts), str(reps)], check=True, capture_output=True,
                                 text=True)
            vals = dict(line.split(" ", 1) for line in run.stdout.strip().splitlines())
            c = {"tree_ns": float(vals["tree_ns"]), "sequential_ns": float(vals["sequential_ns"]),
                 "tree_vs_sequential_mismatches": int(vals["mismatch"]),
                 "inside_fraction": int(vals["inside"]) / P.shape[0], "points": int(P.shape[0]),
                 "reps": reps}
            c["speedup"] = c["sequential_ns"] / c["tree_ns"]
            Pb = np.resize(P, (10 ** 6, n))
            t0 = time.perf_counter()
            evaluate(Pb, name)
            c["python_batch_ns"] = 1e9 * (time.perf_counter() - t0) / Pb.shape[0]
            out["c"][label] = c
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result", nargs="?", default=None)
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--json", default=None)
    ap.add_argument("--leaf-rows", type=int, default=None, help="tree option (default: builder's)")
    ap.add_argument("--max-candidates", type=int, default=None, help="tree option")
    args = ap.parse_args(argv)
    from pwactl.export.c_build import find_c_compiler

    compiler = find_c_compiler()
    if compiler is None:
        sys.exit("bench/online.py: no C compiler (gcc or cc) on PATH")
    path = args.result or ("out/powertrain.h5" if Path("out/powertrain.h5").exists() else None)
    source, laws, evaluate, spec_hash, problem = load_law(path)
    report = {"law": source, "compiler": compiler, "phases": []}
    print(f"law: {source}")
    with tempfile.TemporaryDirectory() as work:
        for name, law in laws.items():
            opts = {k: v for k, v in (("leaf_rows", args.leaf_rows),
                                      ("max_candidates", args.max_candidates)) if v is not None}
            r = bench_phase(name, law, evaluate, spec_hash, args.points, args.reps, work, compiler,
                            opts, problem)
            report["phases"].append(r)
            t = r["float64"]["tree"]
            print(f"[{name}] {r['regions']} regions; tree built in "
                  f"{r['float64']['tree_build_seconds']:.1f} s: {t['groups']} groups, "
                  f"{t['nodes']} nodes, depth {t['depth']}, hyperplane evaluations worst "
                  f"{t['worst_evaluations']} (bound) / mean over leaves {t['mean_evaluations']:.1f}")
            for label, c in r["c"].items():
                print(f"  {label:6s}: C tree {c['tree_ns']:.1f} ns/eval, sequential "
                      f"{c['sequential_ns']:.1f} ns/eval (x{c['speedup']:.1f}); "
                      f"{100 * c['inside_fraction']:.0f}% inside; mismatches "
                      f"{c['tree_vs_sequential_mismatches']}; Python batch of 10^6: "
                      f"{c['python_batch_ns']:.0f} ns/state")
            print(f"  tables: {r['float64']['table_bytes']} B (float64), "
                  f"{r['float32']['table_bytes']} B (float32)")
        total = sum(p["float64"]["table_bytes"] for p in report["phases"])
        print(f"all phases: tables {total} B (float64)")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
