"""How many bytes the location tables of a clipped law need at least, from its facets.

    python bench/facet_floor.py out/powertrain.h5 [--every 3]

Per phase, in the coordinates the tables live in (``ctrl.frame``: unit rows in ``z``):

- **irredundant rows**: a region's rows left after dropping, one at a time, each row that
  the others imply within ``REDUNDANT_TOL`` (HiGHS, one LP per row);
- **what a row cuts off**: for every ``--every``-th region, how far the region grows along a
  row when that row alone is dropped (the LP ``max a_i z`` over the other rows, in a box of
  half-width 2), counted above thresholds from 1e-9 to 1e-2;
- **the float32 floor**: distinct irredundant rows times ``4 n`` bytes, the least a row
  takes in ``float`` (``n - 1`` numbers fix a unit normal in ``n`` dimensions, one the
  offset; 16 bytes for the powertrain's 4 states), before any bound, index or tree byte.

This is an analysis, not a timed benchmark: it prints counts, not ratios.
"""

from __future__ import annotations

import argparse

import numpy as np

import pwactl
from pwactl.geometry.lp import solve_lp
from pwactl.geometry.tolerances import REDUNDANT_TOL

THRESHOLDS = (1e-9, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2)
BOX = 2.0  # the frame maps X into [-1, 1]; a box of half-width 2 keeps every LP bounded


def _max_along(c, A, b):
    """``max c z`` over ``{A z <= b, |z| <= BOX}`` (HiGHS, status checked)."""
    n = c.size
    A = np.vstack([A, np.eye(n), -np.eye(n)])
    b = np.concatenate([b, np.full(2 * n, BOX)])
    res = solve_lp(-c, A, b, backend="highs")
    if res.status != "optimal":
        raise RuntimeError(f"LP ended {res.status}")
    return -res.fun


def irredundant(A, b):
    """Rows kept by dropping, in order, every row the kept others imply."""
    keep = np.ones(A.shape[0], dtype=bool)
    for i in range(A.shape[0]):
        keep[i] = False
        if _max_along(A[i], A[keep], b[keep]) > b[i] + REDUNDANT_TOL:
            keep[i] = True
    return keep


def phase_figures(ctrl, name, every):
    law = ctrl.laws[name]
    rows, kept, cuts, normals = 0, 0, [], []
    for r in range(len(law.regions)):
        P = law.regions[r]
        A, b = ctrl.frame.rows(P.A, P.b)
        keep = irredundant(A, b)
        rows += A.shape[0]
        kept += int(keep.sum())
        normals.append(np.hstack([A[keep], b[keep, None]]))
        if r % every == 0:
            for i in range(A.shape[0]):
                others = np.arange(A.shape[0]) != i
                cuts.append(_max_along(A[i], A[others], b[others]) - b[i])
    distinct = np.unique(np.round(np.vstack(normals), 12), axis=0).shape[0]
    cuts = np.array(cuts)
    return {"regions": len(law.regions), "rows": rows, "irredundant": kept,
            "distinct": distinct, "floor_bytes": 4 * law.regions.dim * distinct,
            "sampled_rows": cuts.size,
            "cut_above": {t: int((cuts > t).sum()) for t in THRESHOLDS}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result")
    ap.add_argument("--every", type=int, default=3, help="regions sampled for the cut profile")
    args = ap.parse_args(argv)
    ctrl = pwactl.load(args.result)
    total = 0
    for name in ctrl.phase_names:
        f = phase_figures(ctrl, name, max(1, args.every))
        total += f["floor_bytes"]
        print(f"{name}: {f['regions']} regions, {f['rows']} rows, {f['irredundant']} irredundant, "
              f"{f['distinct']} distinct irredundant rows -> float32 floor "
              f"{f['floor_bytes'] / 1000:.1f} kB")
        cut = ", ".join(f"> {t:g}: {c}" for t, c in f["cut_above"].items())
        print(f"  of {f['sampled_rows']} rows (1 region in {args.every}), dropping one alone "
              f"grows the region by {cut}")
    print(f"all phases: float32 floor of the location rows {total / 1000:.1f} kB")


if __name__ == "__main__":
    main()
