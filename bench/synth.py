"""Benchmark of the synthesis (``python bench/synth.py [--quick]``).

- ``specs/pwa_sincos.toml``: to convergence (or 20 steps), 1 worker.
- ``specs/powertrain.toml``: both phases with the spec's stop rules (approach until x0 of
  the scenario is in K_N, contact until it covers approach's target), under
  ``--time-limit`` seconds; per phase steps, pieces per layer, LPs, seconds, regions,
  the stop reason and the hand-over check.
- 1 vs 2 workers on the whole powertrain run (synthesis + law).
- the baseline of the same run: the powertrain with *exact* pieces (``sliver_ratio = 0``,
  the default row budget), synthesis + law; printed as ratios (regions, seconds) against the
  spec's settings (``--skip-exact`` to leave it out; it takes a few minutes).

Prints a plain report; a cProfile of the powertrain run goes to ``--profile FILE``.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import pstats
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
    args = ap.parse_args()

    sincos = pwactl.load_spec(ROOT / "specs" / "pwa_sincos.toml")
    t = time.perf_counter()
    res = synthesize(sincos, max_steps=20, workers=1)
    _report("pwa_sincos (1 worker)", res, time.perf_counter() - t)

    pt = pwactl.load_spec(ROOT / "specs" / "powertrain.toml")
    times = {}
    for w in (1, 2):
        t = time.perf_counter()
        res_w = synthesize(pt, workers=w, time_limit=args.time_limit)
        _law_regions(pt, res_w, workers=w)
        times[w] = time.perf_counter() - t
    print(f"== powertrain synthesis + law: 1 worker {times[1]:.1f} s, 2 workers "
          f"{times[2]:.1f} s, speed-up {times[1] / times[2]:.2f}x")

    if not args.skip_full:
        prof = cProfile.Profile() if args.profile else None
        t = time.perf_counter()
        if prof:
            prof.enable()
        res = synthesize(pt, workers=args.workers, time_limit=args.time_limit, progress=True)
        if prof:
            prof.disable()
            prof.dump_stats(args.profile)
            pstats.Stats(args.profile).sort_stats("cumulative").print_stats(15)
        secs = time.perf_counter() - t
        _report(f"powertrain ({args.workers} workers, time limit {args.time_limit:.0f} s)", res,
                secs)
        t = time.perf_counter()
        regions = _law_regions(pt, res, workers=args.workers)
        secs_law = time.perf_counter() - t
        print(f"  law: {regions} regions in {secs_law:.1f} s; total {secs + secs_law:.1f} s")
        if not args.skip_exact:
            exact = dataclasses.replace(pt, phases=tuple(
                dataclasses.replace(ph, synthesis=SynthesisOptions()) for ph in pt.phases))
            t = time.perf_counter()
            res_x = synthesize(exact, workers=args.workers, time_limit=args.time_limit)
            regions_x = _law_regions(exact, res_x, workers=args.workers)
            secs_x = time.perf_counter() - t
            _report("baseline: exact pieces (sliver_ratio = 0, default rows)", res_x, secs_x)
            print(f"  law: {regions_x} regions; total {secs_x:.1f} s")
            print(f"== spec settings vs exact pieces: regions {regions} vs {regions_x} "
                  f"({regions_x / max(regions, 1):.1f}x fewer), wall {secs + secs_law:.1f} s vs "
                  f"{secs_x:.1f} s ({secs_x / (secs + secs_law):.1f}x faster)")


def _law_regions(problem, res, workers=1):
    from pwactl.law.region_law import explicit_laws
    from pwactl.reach.executor import make_executor

    ex = make_executor(workers)
    try:
        return sum(len(law.F) for law in explicit_laws(problem, res, executor=ex).values())
    finally:
        ex.close()


if __name__ == "__main__":
    main()
