"""Benchmark of the synthesis: 1 against 2 workers on a run that matters.

``python bench/synth.py [--repeat N] [--spec-settings]``

The run is the powertrain (``specs/powertrain.toml``) with *exact* pieces
(``sliver_ratio = 0``, the default row budget, no margin): synthesis, the law solved on
the synthesis' workers, and the result file, as ``pwactl synth`` does them
(:func:`pwactl.build`), each run in a fresh process with one OpenBLAS thread as the command
has; about a minute or more with one worker.  Runs alternate in ABBA order (1, 2, 2, 1, ...)
so that a drift of the machine's speed favours neither; the report gives every time, the
medians, their ratio, and whether the 1- and 2-worker result files hold the same arrays.
``--spec-settings`` runs the spec as it is instead (a few seconds: start-up dominates).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "powertrain.toml"
#: datasets and attributes that hold timings or dates, not results
VOLATILE = ("created", "seconds", "updated")


def _problem(spec_settings):
    import pwactl
    from pwactl.model import SynthesisOptions

    pt = pwactl.load_spec(SPEC)
    if spec_settings:
        return pt
    return dataclasses.replace(pt, phases=tuple(
        dataclasses.replace(ph, synthesis=SynthesisOptions()) for ph in pt.phases))


def _digest(path):
    """SHA-256 over every dataset and attribute of a result file but the timings."""
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if any(v in name for v in VOLATILE):
                return
            if isinstance(obj, h5py.Dataset):
                value = obj[()]
                if obj.dtype.names:  # the diagnostics table: drop its seconds column
                    value = [value[c] for c in obj.dtype.names if c not in VOLATILE]
                h.update(name.encode() + repr(np.asarray(value, dtype=object).tolist()).encode())
            for key in sorted(obj.attrs):
                if key not in VOLATILE:
                    h.update(f"{name}@{key}={obj.attrs[key]!r}".encode())
        f.visititems(visit)
    return h.hexdigest()


def _one(workers, out, spec_settings):
    """One timed build in this (fresh) process; prints a JSON line."""
    import pwactl

    problem = _problem(spec_settings)
    t = time.perf_counter()
    built = pwactl.build(problem, out, workers=workers, run_dir=f"{out}.run")
    seconds = time.perf_counter() - t
    regions = sum(len(law) for law in built.laws.values())
    print(json.dumps({"seconds": seconds, "law_regions": regions,
                      "pieces": sum(ph.n_pieces for ph in built.result.phases),
                      "steps": {ph.phase: len(ph.layers) - 1 for ph in built.result.phases},
                      "digest": _digest(out)}))


def _fresh(workers, out, spec_settings):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}
    cmd = [sys.executable, __file__, "--one", str(workers), "--out", str(out)]
    if spec_settings:
        cmd.append("--spec-settings")
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise SystemExit(f"bench run failed (exit {r.returncode}):\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2, help="runs of each worker count")
    ap.add_argument("--spec-settings", action="store_true",
                    help="the spec's own settings instead of exact pieces")
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        _one(args.one, args.out, args.spec_settings)
        return
    label = "spec settings" if args.spec_settings else "exact pieces"
    runs = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            for w in ((1, 2) if k % 2 == 0 else (2, 1)):
                got = _fresh(w, Path(tmp) / f"pt{w}-{k}.h5", args.spec_settings)
                runs[w].append(got)
                print(f"  {w} worker(s): {got['seconds']:.1f} s, steps {got['steps']}, "
                      f"{got['pieces']} pieces, {got['law_regions']} law regions", flush=True)
    t1 = statistics.median(r["seconds"] for r in runs[1])
    t2 = statistics.median(r["seconds"] for r in runs[2])
    same = len({r["digest"] for rs in runs.values() for r in rs}) == 1
    print(f"== powertrain, {label}, synthesis + law + file in fresh processes: median "
          f"1 worker {t1:.1f} s, 2 workers {t2:.1f} s: speed-up {t1 / t2:.2f}x "
          f"(baseline: the 1-worker run of this bench); result arrays "
          f"{'identical' if same else 'DIFFER'} across all runs")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
