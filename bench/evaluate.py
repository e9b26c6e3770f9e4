"""Benchmark: ``ctrl.evaluate`` on 10^6 states.

Uses the powertrain result file when one is given (``python bench/evaluate.py OUT.h5``);
otherwise a synthetic law: 4 layers of random BSP partitions of overlapping boxes in 4-D,
~2000 regions in minimal form.  Prints build (point-location tree) and evaluation seconds
and states/s; checks 5000 states against the sequential reference search.
"""

import sys
import time

import numpy as np

from pwactl.controller import Controller
from pwactl.geometry.operations import chebyshev_ball, minimal
from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.law.point_location import locate_sequential
from pwactl.law.table import PiecewiseAffineLaw


def bsp_partition(lo, hi, count, rng):
    """Random BSP partition of a box into ``count`` convex cells."""
    box = Polytope.from_box(lo, hi)
    leaves = [(box.A, box.b, np.asarray(hi, float) - np.asarray(lo, float))]
    while len(leaves) < count:
        i = max(range(len(leaves)), key=lambda j: np.prod(leaves[j][2]))
        A, b, ext = leaves.pop(i)
        c, _ = chebyshev_ball(Polytope(A, b, normalise=False))
        a = rng.normal(size=len(lo))
        d = int(np.argmax(ext))
        a[d] += 3.0
        a /= np.linalg.norm(a)
        e = ext.copy()
        e[d] /= 2
        for s in (1.0, -1.0):
            leaves.append((np.vstack([A, s * a]), np.append(b, s * (a @ c)), e))
    return [minimal(Polytope(A, b)) for A, b, _ in leaves]


def synthetic_controller(R=2000, n=4, layers=4, seed=0):
    from pwactl.model import Problem
    rng = np.random.default_rng(seed)
    polys, layer = [], []
    for j in range(layers):
        s = 0.3 + 0.7 * (j + 1) / layers
        lo = -s + 0.1 * rng.normal(size=n)
        hi = s + 0.1 * rng.normal(size=n)
        ps = bsp_partition(lo, hi, R // layers, rng)
        polys += ps
        layer += [j + 1] * len(ps)
    Rn = len(polys)
    law = PiecewiseAffineLaw("synthetic", PolytopeStack.from_list(polys), rng.normal(size=(Rn, 1, n)),
                             rng.normal(size=(Rn, 1)), np.array(layer, dtype=np.int64),
                             np.zeros(Rn, np.int64), np.zeros(Rn, np.int64), np.zeros(Rn, np.int64))
    prob = Problem("synthetic", tuple(f"x{i}" for i in range(n)), ("u",), {}, 1.0, (), (), {}, None,
                   "", "", "")
    return Controller(prob, {"synthetic": law}), np.full(n, -1.2), np.full(n, 1.2)


def main():
    if len(sys.argv) > 1:
        import pwactl
        ctrl = pwactl.load(sys.argv[1])
        name = max(ctrl.phase_names, key=lambda p: len(ctrl.laws[p]))  # the largest law
        if len(ctrl.laws[name]) == 0:
            sys.exit(f"{sys.argv[1]}: no phase has a law to evaluate")
        geo = ctrl.law_geometry[name]
        finite = np.all(np.isfinite(geo["bbox_lo"]) & np.isfinite(geo["bbox_hi"]), axis=1)
        lo = geo["bbox_lo"][finite].min(axis=0)
        hi = geo["bbox_hi"][finite].max(axis=0)
        label = f"{sys.argv[1]} phase {name}"
    else:
        t = time.perf_counter()
        ctrl, lo, hi = synthetic_controller()
        name = ctrl.phase_names[0]
        label = f"synthetic 4-D law (built in {time.perf_counter() - t:.1f} s)"
    law = ctrl.laws[name]
    print(f"{label}: {len(law)} regions, max {np.diff(law.regions.offsets).max()} rows")
    t = time.perf_counter()
    loc = ctrl.locator(name)
    print(f"point-location tree: {time.perf_counter() - t:.2f} s, {loc.leaves} leaves, depth {loc.depth}, "
          f"{loc.entries} candidate entries")
    X = np.random.default_rng(1).uniform(lo, hi, (10 ** 6, len(lo)))
    t = time.perf_counter()
    res = ctrl.evaluate(X, phase=name)
    sec = time.perf_counter() - t
    print(f"evaluate 10^6 states: {sec:.3f} s = {1e6 / sec:,.0f} states/s "
          f"({(res.region >= 0).mean():.1%} inside)")
    ref = locate_sequential(law.regions, X[:5000])
    print("agrees with sequential search on 5000 states:", bool(np.all(ref == res.region[:5000])))


if __name__ == "__main__":
    main()
