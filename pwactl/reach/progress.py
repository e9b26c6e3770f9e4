"""Progress output of a synthesis and the volume estimate of ``K_j``.

On a terminal a tqdm bar per phase (one tick per step; phases running at
the same time get a line each); otherwise (batch logs) one plain timestamped
line per step, naming its phase.  Both go to stderr.  The
per-step table (:func:`format_table`) is printed by the CLI at the end.
"""

from __future__ import annotations

import sys
import time

import numpy as np

__all__ = ["Progress", "VolumeEstimator", "format_table", "VOLUME_SAMPLES", "VOLUME_SEED"]

#: Monte Carlo samples for the volume fraction of K_j (seeded: deterministic).
VOLUME_SAMPLES = 20000
VOLUME_SEED = 0


class VolumeEstimator:
    """Fraction of the constraint set X covered by ``K_j``, by seeded Monte Carlo.

    Samples are drawn uniformly in the bounding box of X (in scaled
    coordinates; the fraction is invariant under the affine scaling), and
    those inside X are kept.  Exact volumes of a union of overlapping 4-D
    polytopes are not cheap, so the estimate is always Monte Carlo; its
    standard error is about ``sqrt(p (1-p) / N_X)``.
    """

    def __init__(self, X, lo, hi, samples=VOLUME_SAMPLES, seed=VOLUME_SEED):
        self.method = f"mc:{samples}:seed={seed}"
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            self.points = np.zeros((0, X.dim))
            self.method = "unavailable (unbounded X)"
        else:
            rng = np.random.default_rng(seed)
            pts = lo + (hi - lo) * rng.random((samples, X.dim))
            pts = pts[X.contains_points(pts)]
            # sorted by the first coordinate: a piece's samples are searched in a slice
            self.points = pts[np.argsort(pts[:, 0], kind="stable")] if X.dim else pts
        self.inside = np.zeros(self.points.shape[0], dtype=bool)

    def add(self, pieces):
        """Count the samples in ``pieces`` (each with ``polytope`` and its bounding box
        ``lo``, ``hi``); only the samples not yet inside and in a piece's box (widened by
        ``VOLUME_BOX_MARGIN``) are tested against its rows."""
        from pwactl.geometry.tolerances import VOLUME_BOX_MARGIN

        if self.points.shape[0] == 0 or self.points.shape[1] == 0:
            return
        first = self.points[:, 0]
        for p in pieces:
            i0, i1 = np.searchsorted(first, [p.lo[0] - VOLUME_BOX_MARGIN,
                                             p.hi[0] + VOLUME_BOX_MARGIN])
            if i1 <= i0:
                continue
            pts = self.points[i0:i1]
            near = ~self.inside[i0:i1] & np.all((pts >= p.lo - VOLUME_BOX_MARGIN)
                                                & (pts <= p.hi + VOLUME_BOX_MARGIN), axis=1)
            idx = i0 + np.flatnonzero(near)
            if idx.size:
                self.inside[idx] = p.polytope.contains_points(self.points[idx])

    @property
    def fraction(self) -> float:
        if self.points.shape[0] == 0:
            return float("nan")
        return float(self.inside.mean())


def _stamp():
    return time.strftime("%Y-%m-%d %H:%M:%S")


def _row_text(row):
    return (f"step {row.step}: generated {row.generated}, pruned {row.pruned}, "
            f"merged {row.merged}, pieces {row.pieces}, regions {row.total_regions}, "
            f"volume {row.volume_fraction:.4f}, approx. loss {row.approx_loss:.3f}, "
            f"LPs {row.lps}, {row.seconds:.2f} s")


class Progress:
    """Reports phases and steps.

    Parameters
    ----------
    enabled : bool
        False: silent (the library default).
    stream : file, optional
        Default ``sys.stderr``.
    tty : bool or None
        Force the tqdm bar (True) or plain lines (False); None: bar when the
        stream is a terminal.
    """

    def __init__(self, enabled=True, stream=None, tty=None):
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.tty = (hasattr(self.stream, "isatty") and self.stream.isatty()) if tty is None else tty
        self._bars = {}  # phase -> tqdm bar (phases may run at the same time)

    def _print(self, text):
        if self._bars:
            next(iter(self._bars.values())).write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def note(self, message):
        if self.enabled:
            self._print(f"{_stamp()} {message}")

    def phase_start(self, name, done_steps, max_steps):
        if not self.enabled:
            return
        if self.tty:
            from tqdm import tqdm

            used = {bar.pwactl_line for bar in self._bars.values()}
            pos = min(set(range(len(used) + 1)) - used)
            self._bars[name] = tqdm(total=max_steps, initial=done_steps, desc=f"phase {name}",
                                    unit="step", file=self.stream, dynamic_ncols=True,
                                    position=pos, leave=True)
            self._bars[name].pwactl_line = pos
        else:
            self._print(f"{_stamp()} phase {name}: starting at step {done_steps + 1}")

    def step_done(self, name, row):
        if not self.enabled:
            return
        bar = self._bars.get(name)
        if bar is not None:
            bar.set_postfix(pieces=row.pieces, regions=row.total_regions,
                            vol=f"{row.volume_fraction:.3f}")
            bar.update(1)
        else:
            self._print(f"{_stamp()} phase {name} {_row_text(row)}")

    def phase_end(self, name, reason):
        if not self.enabled:
            return
        bar = self._bars.pop(name, None)
        if bar is not None:
            bar.close()
        self._print(f"{_stamp()} phase {name}: stopped ({reason})")


def format_table(result) -> str:
    """The per-step diagnostics of every phase as a plain-text table."""
    head = ("step", "generated", "pruned", "merged", "pieces", "regions", "volume", "loss", "LPs",
            "seconds")
    lines = []
    for ph in result.phases:
        method = ph.diagnostics[0].volume_method if ph.diagnostics else ""
        lines.append(f"phase {ph.phase}: {len(ph.layers) - 1} steps, {ph.n_regions} regions, "
                     f"stopped: {ph.stop_reason}"
                     + (f"; volume = fraction of X covered by K_j ({method})" if method else ""))
        if ph.handover is not None:
            h = ph.handover
            lines.append(f"  hand-over to {h['next']}: "
                         + ("holds" if h["holds"] else f"FAILS (witness {h['witness']})"))
        lines.append("  " + " ".join(f"{h:>9}" for h in head))
        for r in ph.diagnostics:
            vals = (r.step, r.generated, r.pruned, r.merged, r.pieces, r.total_regions,
                    f"{r.volume_fraction:.4f}", f"{r.approx_loss:.3f}", r.lps, f"{r.seconds:.2f}")
            lines.append("  " + " ".join(f"{v:>9}" for v in vals))
    return "\n".join(lines)
