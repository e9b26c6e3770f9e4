"""Layers against the true minimum time on the powertrain (issue 24, item 2).

Synthesizes ``specs/powertrain.toml`` (optionally with other ``[phases.*.synthesis]``
settings), then compares the layer of sampled states with the minimum number of steps of
an independent MILP on the discrete PWA model (``tests/milp_oracle.py``):

* envelope states (approach phase): seeded uniform samples of the tip-in envelope of the
  spec's ``until_covers`` hull (omega_l, T_m, extra twist, relative speed), plus x0;
* approach-target states (contact phase): seeded uniform samples of X_set,approach.

The MILP minimum is computed at depth 0 (the true minimum) and at depth = the phase's
``margin`` (what a synthesis that steers ``margin`` inside each successor can reach at best).
Prints the synthesis' wall time (``pwactl.synthesize`` alone, no law), pieces per phase,
and per phase the agreement table and ratio.

    PYTHONPATH=. python bench/min_time.py [--samples 30] [--workers 2] \
        [--sliver-ratio R] [--max-rows N] [--margin M] [--approx-depth D] \
        [--row-growth G] [--exact-steps E] [--spec FILE] [--phases approach,contact] \
        [--seed 0] [--verbose] [--save RESULT.pkl | --load RESULT.pkl]

The setting flags replace ``[phases.*.synthesis]`` keys in both phases (docs/spec.md);
a per-phase experiment is a copy of the spec with its own sections (``--spec``).
Figures and their reading: docs/min-time-layers.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import pwactl  # noqa: E402
from milp_oracle import (all_phases_box, approach_target_samples, envelope_samples,  # noqa: E402
                         first_layer, min_steps_checked, phase_model)


def with_settings(problem, **settings):
    """The problem with other synthesis settings (``SynthesisOptions`` fields; None: the
    spec's) in its approach and contact phases."""
    phases = []
    for ph in problem.phases:
        opt = ph.synthesis
        kw = {k: v for k, v in settings.items() if v is not None}
        phases.append(dataclasses.replace(ph, synthesis=dataclasses.replace(opt, **kw)))
    return dataclasses.replace(problem, phases=tuple(phases))


def compare(result, phase, states, horizon, verbose=False):
    """Rows ``(layer, min at depth 0, min at depth margin, oracle agreed)`` for the states."""
    pb = result.problem
    model = phase_model(pb, phase, all_phases_box(pb))  # the synthesis' scaling: depth = margin
    margin = pb.phase(phase).synthesis.margin
    layers = result.phase(phase).layers
    rows = []
    for x in states:
        j = first_layer(layers, x)
        # the minimum is at most the layer: a shorter horizon is a smaller MILP
        r0, ok0 = min_steps_checked(model, x, horizon if j is None else j)
        m0 = r0.steps
        mm, okm = m0, True
        if margin > 0 and j != m0:  # the margin's depth only matters where the layer misses
            rm, okm = min_steps_checked(model, x, horizon if j is None else j, depth=margin)
            mm = rm.steps
        rows.append((j, m0, mm, ok0 and okm))
        if verbose:
            print(f"  {phase}: x = {np.array2string(np.asarray(x), precision=5)}  layer {j}  "
                  f"min {m0}  min(depth {margin:g}) {mm}" + ("" if ok0 and okm else
                                                            "  (formulations disagreed)"),
                  flush=True)
    return rows


def report(name, rows):
    n = len(rows)
    eq = sum(1 for j, m0, _, _ in rows if j is not None and j == m0)
    eqm = sum(1 for j, _, mm, _ in rows if j is not None and j == mm)
    out = sum(1 for j, _, _, _ in rows if j is None)
    bad = sum(1 for *_, ok in rows if not ok)
    excess = Counter("outside" if j is None else (j - m0 if m0 is not None else "no min")
                     for j, m0, _, _ in rows)
    print(f"{name}: {n} states, layer == MILP min on {eq} ({100.0 * eq / n:.0f} %), "
          f"== min at margin depth on {eqm}, outside K_N {out}, oracle formulations "
          f"disagreed on {bad}; layer - min: "
          + ", ".join(f"{k}: {v}" for k, v in sorted(excess.items(), key=str)))
    return eq, n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "powertrain.toml"))
    ap.add_argument("--samples", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sliver-ratio", type=float)
    ap.add_argument("--max-rows", type=int)
    ap.add_argument("--margin", type=float)
    ap.add_argument("--approx-depth", type=float)
    ap.add_argument("--row-growth", type=float)
    ap.add_argument("--exact-steps", type=int)
    ap.add_argument("--horizon", type=int, default=30, help="MILP horizon (steps)")
    ap.add_argument("--phases", default="approach,contact", help="phases to measure")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--save", help="pickle the SynthesisResult here (to re-measure with --load)")
    ap.add_argument("--load", help="measure this pickled SynthesisResult instead of synthesizing")
    a = ap.parse_args(argv)
    pb = with_settings(pwactl.load_spec(a.spec), sliver_ratio=a.sliver_ratio,
                       max_rows=a.max_rows, margin=a.margin, approx_depth=a.approx_depth,
                       row_growth=a.row_growth, exact_steps=a.exact_steps)
    for ph in pb.phases:
        s = ph.synthesis
        print(f"{ph.name}: sliver_ratio {s.sliver_ratio:g}, max_rows {s.max_rows}, "
              f"margin {s.margin:g}, approx_depth {s.approx_depth}, row_growth "
              f"{s.row_growth:g}, exact_steps {s.exact_steps}")
    if a.load:
        with open(a.load, "rb") as fh:
            res = pickle.load(fh)
        pb = res.problem
        print(f"loaded {a.load}")
    else:
        t0 = time.monotonic()
        res = pwactl.synthesize(pb, workers=a.workers)
        wall = time.monotonic() - t0
        print(f"pwactl.synthesize ({a.workers} workers): {wall:.1f} s")
        if a.save:
            with open(a.save, "wb") as fh:
                pickle.dump(res, fh)
    for ph in res.phases:
        print(f"  {ph.phase}: {len(ph.layers) - 1} steps, {ph.n_pieces} pieces, stop "
              f"{ph.stop_reason}" + (f", hand-over holds {ph.handover['holds']}"
                                     if ph.handover else ""))
    x0 = np.asarray(pb.simulation.x0, dtype=np.float64)
    which = a.phases.split(",")
    t1 = time.monotonic()
    total = [0, 0]
    if "approach" in which:
        env = np.vstack([x0[None, :], envelope_samples(pb, a.samples, seed=a.seed)])
        rows = compare(res, "approach", env, a.horizon, a.verbose)
        print(f"x0: approach layer {rows[0][0]}, MILP minimum {rows[0][1]}")
        e, n = report("envelope (approach, x0 first)", rows)
        total = [total[0] + e, total[1] + n]
    if "contact" in which:
        tgt = approach_target_samples(pb, a.samples, seed=a.seed)
        e, n = report("approach target (contact)", compare(res, "contact", tgt, a.horizon,
                                                           a.verbose))
        total = [total[0] + e, total[1] + n]
    print(f"agreement: {total[0]}/{total[1]} = {total[0] / max(total[1], 1):.3f}  "
          f"(MILPs {time.monotonic() - t1:.0f} s)")

if __name__ == "__main__":
    main()
