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

__all__ = ["Progress", "VolumeEstimator", "format_table", "unreachable_text", "VOLUME_SAMPLES", "VOLUME_SEED"]

#: Monte Carlo samples for the volume fraction of K_j (seeded: deterministic).
VOLUME_SAMPLES = 20000
VOLUME_SEED = 0
#: Candidate samples of a piece at or below which its rows are tested all at once.
VOLUME_FINAL_TEST = 64


class VolumeEstimator:
    """Fraction of the constraint set X covered by the pieces of layers 1..j (the target
    counts only where a layer covers it), by seeded Monte Carlo.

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
            self.points = pts[X.contains_points(pts)]
        # per coordinate, the samples in increasing order of it: a piece's candidates are
        # the samples in the slab of its box along the coordinate where that slab holds fewest
        self._order = np.argsort(self.points, axis=0, kind="stable").T
        self._sorted = np.take_along_axis(self.points, self._order.T, axis=0).T
        self.inside = np.zeros(self.points.shape[0], dtype=bool)

    def add(self, pieces):
        """Count the samples in ``pieces`` (each with ``polytope`` and its bounding box
        ``lo``, ``hi``).  Only the samples not yet inside and in the slab of a piece's box
        (widened by ``VOLUME_BOX_MARGIN``) along one coordinate are candidates; its rows,
        those that cut most of its box first, drop most of them one row at a time (the
        pieces are thin: their boxes hold many samples, they few), and the rest is decided
        by :meth:`~pwactl.geometry.polytope.Polytope.contains_points`."""
        from pwactl.geometry.tolerances import CONTAIN_TOL, VOLUME_BOX_MARGIN

        if self.points.shape[0] == 0 or self.points.shape[1] == 0:
            return
        for p in pieces:
            lo, hi = p.lo - VOLUME_BOX_MARGIN, p.hi + VOLUME_BOX_MARGIN
            slabs = [np.searchsorted(col, (a, b)) for col, a, b in zip(self._sorted, lo, hi)]
            d = min(range(len(slabs)), key=lambda k: slabs[k][1] - slabs[k][0])
            idx = self._order[d][slabs[d][0]:slabs[d][1]]
            idx = idx[~self.inside[idx]]
            A, b = p.polytope.A, p.polytope.b
            pts = self.points[idx]
            # a looser test than contains_points' (by VOLUME_BOX_MARGIN): no sample that
            # test accepts is dropped here
            for r in _cutting_order(A, b, lo, hi):
                if idx.size <= VOLUME_FINAL_TEST:
                    break
                keep = pts @ A[r] <= b[r] + (CONTAIN_TOL + VOLUME_BOX_MARGIN)
                if not keep.all():
                    idx, pts = idx[keep], pts[keep]
            if idx.size:
                self.inside[idx] = p.polytope.contains_points(pts)

    @property
    def fraction(self) -> float:
        if self.points.shape[0] == 0:
            return float("nan")
        return float(self.inside.mean())


def _cutting_order(A, b, lo, hi):
    """Rows of ``A x <= b`` ordered by the part of the box ``[lo, hi]``'s range of
    ``a_i x`` they keep, smallest first (the rows that cut most of the box)."""
    c, r = 0.5 * (lo + hi), 0.5 * (hi - lo)
    span = np.abs(A) @ r
    kept = (b - A @ c + span) / np.maximum(2.0 * span, np.finfo(float).tiny)
    return np.argsort(kept, kind="stable")


def _stamp():
    return time.strftime("%Y-%m-%d %H:%M:%S")


def _row_text(row):
    return (f"step {row.step}: generated {row.generated}, pruned {row.pruned}, "
            f"merged {row.merged}, pieces {row.pieces} (total {row.total_pieces}), "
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

    def say(self, message):
        """A line of the command's own (``pwactl: ...``), e.g. what ``--resume`` decided."""
        if self.enabled:
            self._print(f"pwactl: {message}")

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
            bar.set_postfix(pieces=row.total_pieces,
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


def unreachable_text(phase):
    return (f"phase {phase}: the target is unreachable from outside it: no state of the "
            "phase's X outside the target reaches it in one step under U (every mode's pre-set "
            "of the target is empty or lies in the target); the phase has no piece and its law "
            "is empty")


def format_table(result, laws=None) -> str:
    """The per-step diagnostics of every phase as a plain-text table; with ``laws``
    (``{phase: law}``) the summary line also counts each phase's law regions.  Columns:
    ``pieces`` new in the step, ``total`` pieces in layers 1..j."""
    head = ("step", "generated", "pruned", "merged", "pieces", "total", "volume", "loss", "LPs",
            "seconds")
    lines = []
    for ph in result.phases:
        method = ph.diagnostics[0].volume_method if ph.diagnostics else ""
        law = (laws or {}).get(ph.phase)
        lines.append(f"phase {ph.phase}: {len(ph.layers) - 1} steps, {ph.n_pieces} pieces"
                     + (f", {len(law)} law regions" if law is not None else "")
                     + f", stopped: {ph.stop_reason}"
                     + (f"; volume = fraction of X covered by the pieces of layers 1..j ({method})"
                        if method else ""))
        if ph.unreachable:
            lines.append(f"  WARNING: {unreachable_text(ph.phase)}")
        if ph.handover is not None:
            h = ph.handover
            lines.append(f"  hand-over to {h['next']}: "
                         + ("holds" if h["holds"] else f"FAILS (witness {h['witness']})"))
        lines.append("  " + " ".join(f"{h:>9}" for h in head))
        for r in ph.diagnostics:
            vals = (r.step, r.generated, r.pruned, r.merged, r.pieces, r.total_pieces,
                    f"{r.volume_fraction:.4f}", f"{r.approx_loss:.3f}", r.lps, f"{r.seconds:.2f}")
            lines.append("  " + " ".join(f"{v:>9}" for v in vals))
    return "\n".join(lines)
