"""In-memory state of a phase during synthesis, and its (de)serialisation to arrays.

Pieces are kept in scaled coordinates (:mod:`pwactl.scaling`) together
with their bounding box and Chebyshev radius (used for the box filters of
the covering tests and for the deterministic ordering of a layer).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pwactl.geometry.polytope import Polytope

from pwactl.results import StepRow

from .tasks import PresetOutcome

__all__ = ["ZPiece", "PhaseState", "StepWork", "layer_to_arrays", "layer_from_arrays",
           "row_to_dict", "row_from_dict", "work_to_arrays", "work_from_arrays"]


@dataclass(frozen=True, eq=False)
class ZPiece:
    """A piece in scaled coordinates with its box and Chebyshev radius."""

    polytope: Polytope
    mode: int
    successor: int
    lo: np.ndarray
    hi: np.ndarray
    radius: float


@dataclass(eq=False)
class PhaseState:
    """Progress of one phase: its layers so far, diagnostics, stop reason, time used."""

    name: str
    layers: list = field(default_factory=list)
    rows: list = field(default_factory=list)
    done: bool = False
    stop_reason: str | None = None
    elapsed: float = 0.0

    @property
    def n_pieces(self):
        return sum(len(L) for L in self.layers[1:])

    def all_pieces(self):
        return [p for L in self.layers for p in L]


@dataclass(eq=False)
class StepWork:
    """The finished tasks of one step, each with its LP count: ``presets[task] =
    (PresetOutcome, lps)`` and ``covers[candidate] = (status, lps)``.  A checkpoint of
    a partial step stores it; the resumed step runs only the other tasks."""

    presets: dict = field(default_factory=dict)
    covers: dict = field(default_factory=dict)


def _stack(polys, n):
    counts = [p.n_rows for p in polys]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    rows = np.vstack([p.A for p in polys]) if polys else np.zeros((0, n))
    b = np.concatenate([p.b for p in polys]) if polys else np.zeros(0)
    return rows.reshape(-1, n), b, offsets


def _unstack(rows, b, offsets):
    return [Polytope(rows[s:e], b[s:e], normalise=False) for s, e in zip(offsets[:-1], offsets[1:])]


def layer_to_arrays(pieces, n) -> dict:
    rows, b, offsets = _stack([p.polytope for p in pieces], n)
    return {"rows": rows, "b": b, "offsets": offsets,
            "mode": np.array([p.mode for p in pieces], dtype=np.int64),
            "successor": np.array([p.successor for p in pieces], dtype=np.int64),
            "lo": np.array([p.lo for p in pieces]).reshape(-1, n),
            "hi": np.array([p.hi for p in pieces]).reshape(-1, n),
            "radius": np.array([p.radius for p in pieces], dtype=np.float64)}


def layer_from_arrays(d) -> list:
    polys = _unstack(d["rows"], d["b"], d["offsets"])
    return [ZPiece(P, int(m), int(s), lo.copy(), hi.copy(), float(r))
            for P, m, s, lo, hi, r in zip(polys, d["mode"], d["successor"], d["lo"], d["hi"],
                                          d["radius"])]


def row_to_dict(row: StepRow) -> dict:
    return dict(row.__dict__)


def row_from_dict(d) -> StepRow:
    d = dict(d)
    if "total_regions" in d:  # the key of run directories written before it was renamed
        d["total_pieces"] = d.pop("total_regions")
    return StepRow(**d)


def work_to_arrays(work: StepWork, n) -> dict:
    """The finished tasks of a partial step, as arrays (keys ``r1_*`` for the pre-sets,
    ``r2_*`` for the covers, the layout of earlier run directories)."""
    ids = sorted(work.presets)
    res = [work.presets[t][0] for t in ids]
    rows, b, offsets = _stack([Polytope(r.A, r.b, normalise=False) for r in res], n)
    ids2 = sorted(work.covers)
    return {"r1_ids": np.array(ids, dtype=np.int64),
            "r1_status": np.array([r.status for r in res], dtype=np.int64),
            "r1_rows": rows, "r1_b": b, "r1_offsets": offsets,
            "r1_radius": np.array([r.radius for r in res], dtype=np.float64),
            "r1_lo": np.array([r.lo for r in res]).reshape(-1, n),
            "r1_hi": np.array([r.hi for r in res]).reshape(-1, n),
            "r1_lps": np.array([work.presets[t][1] for t in ids], dtype=np.int64),
            "r1_loss": np.array([r.loss for r in res], dtype=np.float64),
            "r2_ids": np.array(ids2, dtype=np.int64),
            "r2_status": np.array([work.covers[c][0] for c in ids2], dtype=np.int64),
            "r2_lps": np.array([work.covers[c][1] for c in ids2], dtype=np.int64)}


def work_from_arrays(d) -> StepWork:
    work = StepWork()
    polys = _unstack(d["r1_rows"], d["r1_b"], d["r1_offsets"])
    loss = d["r1_loss"] if "r1_loss" in d else np.zeros(len(d["r1_ids"]))
    for k, t in enumerate(d["r1_ids"]):
        out = PresetOutcome(int(d["r1_status"][k]), np.array(polys[k].A), np.array(polys[k].b),
                            float(d["r1_radius"][k]), d["r1_lo"][k].copy(), d["r1_hi"][k].copy(),
                            float(loss[k]))
        work.presets[int(t)] = (out, int(d["r1_lps"][k]))
    work.covers = {int(c): (int(s), int(lp))
                   for c, s, lp in zip(d["r2_ids"], d["r2_status"], d["r2_lps"])}
    return work
