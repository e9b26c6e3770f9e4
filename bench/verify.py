"""``pwactl verify`` benchmark on a real result file, optionally cut to its first layers.

    python bench/verify.py RESULT.h5 [--layers K] [--workers N] [--checks a,b]

With ``--layers K`` a copy keeping layers 0..K of every phase (pieces, law
regions, diagnostics up to step K; same file format, written by the store's
writer) is verified instead, so the cost can be measured on a cut-down file.
Prints the region counts, the check table, wall and CPU seconds (the process
and its workers), and the LP counts of this process.  Timings are whatever
the shared machine gives: compare CPU seconds between runs.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from dataclasses import replace

import numpy as np


def cut_layers(src, dst, K):
    """Write ``dst``: ``src`` with only layers 0..K of every phase."""
    from pwactl.geometry.polytope import PolytopeStack
    from pwactl.law.table import PiecewiseAffineLaw
    from pwactl.results import SynthesisResult
    from pwactl.store.reader import read_result
    from pwactl.store.writer import write_result

    st = read_result(src)
    phases, laws = [], {}
    for name, pl in st.layers.items():
        phases.append(replace(pl, layers=pl.layers[:K + 1],
                              diagnostics=tuple(d for d in pl.diagnostics if d.step <= K)))
        if name in st.laws:
            law = st.laws[name]
            keep = np.flatnonzero(np.asarray(law.layer) <= K)
            regions = PolytopeStack.from_list([law.regions[i] for i in keep], dim=st.problem.n)
            laws[name] = PiecewiseAffineLaw(
                law.phase, regions, law.F[keep], law.G[keep], law.layer[keep], law.mode[keep],
                law.piece[keep], law.successor[keep])
    write_result(dst, SynthesisResult(st.problem, tuple(phases)), laws)
    return {k: len(v) for k, v in laws.items()}


def _cpu():
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def main():
    import pwactl.verify as verify
    from pwactl.geometry.lp import lp_counts

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("path")
    ap.add_argument("--layers", type=int, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--checks", default=None)
    args = ap.parse_args()
    path = args.path
    tmp = None
    if args.layers is not None:
        tmp = tempfile.NamedTemporaryFile(suffix=".h5", delete=False)
        tmp.close()
        counts = cut_layers(path, tmp.name, args.layers)
        print(f"cut to layers 0..{args.layers}: regions {counts}")
        path = tmp.name
    checks = args.checks.split(",") if args.checks else None
    t0, c0 = time.perf_counter(), _cpu()
    rep = verify.verify(path, workers=args.workers, checks=checks)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    print(rep.table())
    print(f"verify: wall {wall:.1f} s, cpu {cpu:.1f} s (workers {args.workers}); "
          f"LPs in this process {lp_counts()}")
    for c in rep.checks:
        if c.notes:
            print(f"  {c.name} [{c.phase}] notes {c.notes}")
    if tmp is not None:
        os.unlink(tmp.name)


if __name__ == "__main__":
    main()
