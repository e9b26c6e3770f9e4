"""Benchmark: ``ctrl.evaluate`` on 10^6 states.

Uses the powertrain result file when one is given (``python bench/evaluate.py OUT.h5``);
otherwise a synthetic law: 4 layers of random BSP partitions of overlapping boxes in 4-D,
~2000 regions in minimal form.  Per phase: the search tree's build time and size,
``ctrl.evaluate`` on 10^6 states uniform in the law's box and on 10^6 states inside the
controllable set, the sequential numpy search as the baseline (same run), and a check of
2 x 20000 states against it.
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


def bench_phase(ctrl, name, lo, hi, label):
    law = ctrl.laws[name]
    print(f"{label}: {len(law)} regions, max {np.diff(law.regions.offsets).max()} rows")
    t = time.perf_counter()
    tree = ctrl.locator(name)
    build = time.perf_counter() - t
    st = tree.stats()
    print(f"  search tree: built in {build:.1f} s; {st.groups} groups, {st.nodes} nodes, "
          f"{st.leaves} region leaves, depth {st.depth}, {st.entries} candidate entries")
    rng = np.random.default_rng(1)
    X = rng.uniform(lo, hi, (10 ** 6, len(lo)))
    ctrl.evaluate(X[:10000], phase=name)  # compiles the kernel on a first run (cached after)
    t = time.perf_counter()
    res = ctrl.evaluate(X, phase=name)
    box_s = time.perf_counter() - t
    inside = X[res.region >= 0]
    Xin = np.resize(inside, (10 ** 6, len(lo))) if inside.size else inside
    t = time.perf_counter()
    res_in = ctrl.evaluate(Xin, phase=name) if inside.size else None
    in_s = time.perf_counter() - t
    print(f"  evaluate 10^6 states uniform in the law's box: {box_s:.3f} s = "
          f"{1e6 / box_s:,.0f} states/s ({(res.region >= 0).mean():.1%} inside)")
    if res_in is not None:
        print(f"  evaluate 10^6 states inside the controllable set ({inside.shape[0]} distinct, "
              f"repeated): {in_s:.3f} s = {1e6 / in_s:,.0f} states/s")
    # the reference: the sequential first-hit search on the regions in the controller's
    # scaled coordinates (where ctrl.evaluate tests containment)
    tables = ctrl.phase_tables(name)
    Z = ctrl.frame.to_z(X[:20000])
    t = time.perf_counter()
    ref = locate_sequential(tables.scaled_regions, Z)
    seq_s = (time.perf_counter() - t) * 50
    print(f"  sequential search (numpy, the reference), extrapolated to 10^6: {seq_s:.1f} s "
          f"-> tree x{seq_s / box_s:.0f}")
    ok = np.array_equal(ref, res.region[:20000])
    if inside.size:
        Zin = ctrl.frame.to_z(Xin[:20000])
        ok &= np.array_equal(locate_sequential(tables.scaled_regions, Zin), res_in.region[:20000])
    print("  agrees with the sequential search on 2 x 20000 states:", bool(ok))


def main():
    if len(sys.argv) > 1:
        import pwactl
        ctrl = pwactl.load(sys.argv[1])
        for name in ctrl.phase_names:
            if len(ctrl.laws[name]) == 0:
                continue
            geo = ctrl.law_geometry[name]
            finite = np.all(np.isfinite(geo["bbox_lo"]) & np.isfinite(geo["bbox_hi"]), axis=1)
            lo = geo["bbox_lo"][finite].min(axis=0)
            hi = geo["bbox_hi"][finite].max(axis=0)
            bench_phase(ctrl, name, lo, hi, f"{sys.argv[1]} phase {name}")
    else:
        t = time.perf_counter()
        ctrl, lo, hi = synthetic_controller()
        name = ctrl.phase_names[0]
        bench_phase(ctrl, name, lo, hi, f"synthetic 4-D law (built in {time.perf_counter() - t:.1f} s)")


if __name__ == "__main__":
    main()
