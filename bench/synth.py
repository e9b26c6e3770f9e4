"""Benchmark of the synthesis (``python bench/synth.py [--quick]``).

- ``specs/pwa_sincos.toml``: to convergence (or 20 steps), 1 worker.
- ``specs/powertrain.toml``: both phases with the spec's stop rules (approach until x0 of
  the scenario is in K_N, contact until it covers approach's target), under
  ``--time-limit`` seconds; per phase steps, pieces per layer, LPs, seconds, regions,
  the stop reason and the hand-over check.
- 1 vs 2 workers on the whole powertrain run (synthesis + law, the law solved on the
  synthesis' workers as a ``pwactl synth`` does), each run in a fresh process with one
  OpenBLAS thread as ``pwactl synth`` has (so the 2-worker runs include starting their
  worker processes), ``--repeat`` times alternating;
  best and median.  Alternating with them, the machine's own 2-process ceiling: two
  independent 1-worker runs started together (on a 2-core virtual machine two busy
  processes each run slower than one alone; the ratio is what perfect parallelism would
  give here).  The runs alternate in ABBA order (1, 2, pair, then pair, 2, 1), so that a
  drift of the machine's speed does not favour either.  Then the same comparison for the
  whole ``pwactl synth`` command (start-up,
  spec, synthesis, law, result file), ``--skip-cli`` to leave it out.
- the baseline of the same run: the powertrain with *exact* pieces (``sliver_ratio = 0``,
  the default row budget), synthesis + law; printed as ratios (regions, seconds) against the
  spec's settings (``--skip-exact`` to leave it out; it takes a few minutes).

Prints a plain report; a cProfile of the powertrain run goes to ``--profile FILE``.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pwactl
from pwactl.model import SynthesisOptions
from pwactl.reach import format_table, synthesize

ROOT = Path(__file__).resolve().parent.parent


def _report(label, res, seconds):
    print(f"== {label}: {seconds:.1f} s wall")
    for ph in res.phases:
        lps = sum(r.lps for r in ph.diagnostics)
        print(f"  phase {ph.phase}: steps {len(ph.layers) - 1}, regions {ph.n_regions}, "
              f"LPs {lps}, seconds {sum(r.seconds for r in ph.diagnostics):.1f}, "
              f"stop {ph.stop_reason}, pieces/layer {[len(L) for L in ph.layers[1:]]}")
        if ph.handover is not None:
            print(f"    hand-over to {ph.handover['next']}: holds={ph.handover['holds']}")
    print(format_table(res))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--time-limit", type=float, default=600.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--profile", default=None)
    ap.add_argument("--skip-full", action="store_true")
    ap.add_argument("--skip-exact", action="store_true")
    ap.add_argument("--skip-cli", action="store_true", help="no timed `pwactl synth` runs")
    ap.add_argument("--repeat", type=int, default=3, help="1 vs 2 worker runs of each")
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:  # one timed whole run in this (fresh) process
        pt = pwactl.load_spec(ROOT / "specs" / "powertrain.toml")
        _, regions, secs = _whole_run(pt, args.one, args.time_limit)
        print(json.dumps({"seconds": secs, "regions": regions}))
        return

    sincos = pwactl.load_spec(ROOT / "specs" / "pwa_sincos.toml")
    t = time.perf_counter()
    res = synthesize(sincos, max_steps=20, workers=1)
    _report("pwa_sincos (1 worker)", res, time.perf_counter() - t)

    pt = pwactl.load_spec(ROOT / "specs" / "powertrain.toml")
    times = {1: [], 2: [], "pair": []}
    for k in range(args.repeat):  # ABBA order: a drift of the machine's speed cancels out
        for w in ((1, 2, "pair") if k % 2 == 0 else ("pair", 2, 1)):
            times[w].append(_fresh_runs(w, args.time_limit))
    for w in (1, 2):
        print(f"   {w} worker(s): " + ", ".join(f"{t:.2f}" for t in times[w]) + " s")
    print("   two 1-worker runs at once (slower of the two): "
          + ", ".join(f"{t:.2f}" for t in times["pair"]) + " s")
    b1, b2 = min(times[1]), min(times[2])
    m1, m2 = statistics.median(times[1]), statistics.median(times[2])
    mp_ = statistics.median(times["pair"])
    print(f"== powertrain synthesis + law, fresh processes: best 1 worker {b1:.2f} s, 2 workers "
          f"{b2:.2f} s, speed-up {b1 / b2:.2f}x; median {m1:.2f} vs {m2:.2f} s, "
          f"{m1 / m2:.2f}x")
    if not args.skip_cli:
        cli = {1: [], 2: []}
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(args.repeat):
                for w in ((1, 2) if k % 2 == 0 else (2, 1)):
                    cmd = [sys.executable, "-c", "from pwactl.cli import main; main()", "synth",
                           str(ROOT / "specs" / "powertrain.toml"), "-o", f"{tmp}/pt{w}.h5",
                           "--workers", str(w), "--time-limit", str(args.time_limit)]
                    t = time.perf_counter()
                    subprocess.run(cmd, check=True, capture_output=True)
                    cli[w].append(time.perf_counter() - t)
        c1, c2 = statistics.median(cli[1]), statistics.median(cli[2])
        for w in (1, 2):
            print(f"   pwactl synth --workers {w}: " + ", ".join(f"{t:.2f}" for t in cli[w]) + " s")
        print(f"== pwactl synth (the whole command: start-up, spec, synthesis, law, file): "
              f"median 1 worker {c1:.2f} s, 2 workers {c2:.2f} s, {c1 / c2:.2f}x; best "
              f"{min(cli[1]) / min(cli[2]):.2f}x")
    print(f"== this machine's 2-process throughput (two independent 1-worker runs at once, "
          f"median {mp_:.2f} s against {m1:.2f} s alone): {2 * m1 / mp_:.2f}x; the 2-worker "
          f"median speed-up is {100 * (m1 / m2) / (2 * m1 / mp_):.0f} % of it")
    # per repetition, against the ceiling measured next to it (the machine's speed drifts
    # between repetitions; within one, the three measurements are adjacent in time)
    eff = [pair / (2 * t2) for t2, pair in zip(times[2], times["pair"])]
    print("   per repetition, 2-worker speed-up / that repetition's ceiling: "
          + ", ".join(f"{100 * e:.0f} %" for e in eff)
          + f"; median {100 * statistics.median(eff):.0f} %")

    if not args.skip_full:
        prof = cProfile.Profile() if args.profile else None
        t = time.perf_counter()
        if prof:
            prof.enable()
        res, regions, secs = _whole_run(pt, args.workers, args.time_limit, progress=True)
        if prof:
            prof.disable()
            prof.dump_stats(args.profile)
            pstats.Stats(args.profile).sort_stats("cumulative").print_stats(15)
        _report(f"powertrain ({args.workers} workers, time limit {args.time_limit:.0f} s)", res,
                secs)
        print(f"  law: {regions} regions; synthesis + law {secs:.1f} s")
        if not args.skip_exact:
            exact = dataclasses.replace(pt, phases=tuple(
                dataclasses.replace(ph, synthesis=SynthesisOptions()) for ph in pt.phases))
            res_x, regions_x, secs_x = _whole_run(exact, args.workers, args.time_limit)
            _report("baseline: exact pieces (sliver_ratio = 0, default rows)", res_x, secs_x)
            print(f"  law: {regions_x} regions; total {secs_x:.1f} s")
            print(f"== spec settings vs exact pieces: regions {regions} vs {regions_x} "
                  f"({regions_x / max(regions, 1):.1f}x fewer), wall {secs:.1f} s vs "
                  f"{secs_x:.1f} s ({secs_x / secs:.1f}x faster)")


#: The fresh runs' environment: one OpenBLAS thread, as ``pwactl synth`` sets it (unless the
#: environment says otherwise), for the 1-worker, 2-worker and paired runs alike.
_RUN_ENV = {**os.environ, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}


def _fresh_runs(workers, time_limit):
    """Seconds of one whole run in a fresh process (``workers`` 1 or 2), or, for
    ``"pair"``, of the slower of two 1-worker runs started at the same time (what the
    machine's two cores give two independent processes: the ceiling of a 2-worker run)."""
    cmd = [sys.executable, __file__, "--one", "1" if workers == "pair" else str(workers),
           "--time-limit", str(time_limit)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=_RUN_ENV)
             for _ in range(2 if workers == "pair" else 1)]
    secs = []
    for p in procs:
        out, _ = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"bench run {cmd} failed (exit {p.returncode})")
        secs.append(json.loads(out.strip().splitlines()[-1])["seconds"])
    return max(secs)


def _whole_run(problem, workers, time_limit, progress=False):
    """Synthesis with the law solved on its workers, then the law assembled (as the CLI):
    ``(result, law regions, seconds)``."""
    from pwactl.law.region_law import LawDuringSynthesis, explicit_laws, unsolved_pieces
    from pwactl.reach.executor import make_executor

    t = time.perf_counter()
    work = LawDuringSynthesis()
    res = synthesize(problem, workers=workers, time_limit=time_limit, progress=progress,
                     side_work=work)
    ex = make_executor(workers) if unsolved_pieces(res, work.solved) else None
    try:
        laws = explicit_laws(problem, res, executor=ex, solved=work.solved)
    finally:
        if ex is not None:
            ex.close()
    return res, sum(len(law.F) for law in laws.values()), time.perf_counter() - t


if __name__ == "__main__":
    main()
