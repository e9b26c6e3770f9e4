"""Run the checks: in a fixed order, serially or on a process pool over items.

Every check is a pair of functions ``items(ctx, phase)`` and
``evaluate(ctx, phase, item) -> (margin, failure[, notes])``.  Items are
split into chunks and mapped over worker processes; results come back in
item order, so the report does not depend on ``workers``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from . import coverage, decrease, model_check, region_checks, robust, sampled
from pwactl.errors import GeometryError, SolverError

from .context import VerifyContext
from .report import CheckResult, Failure, VerifyReport
from .volume_check import volume_evaluate, volume_items

__all__ = ["EXACT_CHECKS", "SAMPLED_CHECKS", "verify_objects", "Progress"]

#: (name, items, evaluate) in report order.
EXACT_CHECKS = (
    ("model", model_check.model_items, model_check.model_evaluate),
    ("regions", region_checks.regions_items, region_checks.regions_evaluate),
    ("containment", region_checks.regions_items, region_checks.containment_evaluate),
    ("inputs", region_checks.regions_items, region_checks.inputs_evaluate),
    ("decrease", decrease.decrease_items, decrease.decrease_evaluate),
    ("robust_decrease", robust.robust_decrease_items, robust.robust_decrease_evaluate),
    ("coverage", coverage.coverage_items, coverage.coverage_evaluate),
    ("overlaps", coverage.overlaps_items, coverage.overlaps_evaluate),
    ("handover", coverage.handover_items, coverage.handover_evaluate),
    ("volume", volume_items, volume_evaluate),
)
SAMPLED_CHECKS = (
    ("closed_loop", sampled.closed_loop_items, sampled.closed_loop_evaluate),
    ("qp", sampled.qp_items, sampled.qp_evaluate),
)
_ALL = {name: (items, ev) for name, items, ev in EXACT_CHECKS + SAMPLED_CHECKS}

_WORKER_CTX = None


def _init_worker(ctx):
    global _WORKER_CTX
    _WORKER_CTX = ctx


def _run_chunk(name, phase, chunk):
    return [_evaluate_one(_WORKER_CTX, name, phase, it) for it in chunk]


def _item_failure(name, phase, item, exc):
    """A solver failure on one item, reported as that check's failure (never a traceback)."""
    if isinstance(item, tuple) and len(item) == 2:
        idx, what, other, label = int(item[1]), "piece", int(item[0]), \
            f"piece {item[1]} of layer {item[0]}"
    elif isinstance(item, (int, np.integer)):
        idx, what, other, label = int(item), "region", -1, f"region {item}"
    else:
        idx, what, other, label = -1, "set", -1, str(item)
    msg = (f"solver failure in check {name!r} (phase {phase!r}, {label}): "
           f"{type(exc).__name__}: {exc}")
    return Failure(idx, msg, None, what=what, other=other)


def _evaluate_one(ctx, name, phase, item):
    try:
        out = _ALL[name][1](ctx, phase, item)
    except (SolverError, GeometryError) as exc:
        return float("nan"), _item_failure(name, phase, item, exc), {"solver_errors": 1}
    margin, failure = out[0], out[1]
    notes = out[2] if len(out) > 2 else None
    return float(margin), failure, notes


class Progress:
    """A tqdm bar on a terminal, plain timestamped lines otherwise (batch logs).

    Parameters
    ----------
    enabled : bool
    stream : file
        Where to write (default ``sys.stderr``).
    every : float
        Seconds between plain lines.
    """

    def __init__(self, enabled=True, stream=None, every=5.0):
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.every = every
        self._bar = None

    def start(self, label, total):
        if not self.enabled:
            return
        self.label, self.total, self.done = label, total, 0
        self._t0 = self._last = time.monotonic()
        if hasattr(self.stream, "isatty") and self.stream.isatty():
            from tqdm import tqdm
            self._bar = tqdm(total=total, desc=label, file=self.stream, leave=False)
        else:
            self._bar = None

    def update(self, k):
        if not self.enabled:
            return
        self.done += k
        if self._bar is not None:
            self._bar.update(k)
            return
        now = time.monotonic()
        if now - self._last >= self.every:
            self._last = now
            stamp = time.strftime("%H:%M:%S")
            print(f"{stamp} verify {self.label}: {self.done}/{self.total}", file=self.stream,
                  flush=True)

    def close(self):
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _unscaled(ctx, f):
    """The failure with its witness mapped back from scaled to original coordinates."""
    if f.witness is None or len(f.witness) != ctx.raw_problem.n:
        return f
    x = ctx.scaling.to_x(np.asarray(f.witness, dtype=np.float64))
    return replace(f, witness=[float(v) for v in x])


def _chunks(items, size):
    return [items[i:i + size] for i in range(0, len(items), size)]


def _merge_notes(into, notes):
    for k, v in (notes or {}).items():
        if not isinstance(v, (int, float)):
            into[k] = v
        elif k.endswith("_max"):
            into[k] = max(into.get(k, v), v)
        else:
            into[k] = into.get(k, 0) + v


def _cut(outs, max_failures):
    """``outs`` up to and including the item of the ``max_failures``-th failure (all of
    them when there are fewer failures, or ``max_failures`` is None)."""
    if max_failures is None:
        return outs, False
    seen = 0
    for i, (_m, f, _n) in enumerate(outs):
        if f is not None:
            seen += 1
            if seen >= max_failures:
                return outs[:i + 1], True
    return outs, False


def _run_check(ctx, name, phase, pool, workers, progress, max_failures=None):
    items = _ALL[name][0](ctx, phase)
    res = CheckResult(name, phase, checked=len(items), items=len(items))
    t0 = time.perf_counter()
    if items:
        progress.start(f"{name} [{phase}]", len(items))
        outs = []
        if pool is None or len(items) < 2 * workers:
            failed = 0
            for it in items:
                outs.append(_evaluate_one(ctx, name, phase, it))
                progress.update(1)
                failed += outs[-1][1] is not None
                if max_failures is not None and failed >= max_failures:
                    break
        else:
            # small chunks: item costs vary a lot (a piece needing the full covering test
            # costs 100x a facet-tested one), so keep the workers balanced to the end
            size = max(1, min(64, len(items) // (16 * workers)))
            chunks = _chunks(items, size)
            futs = [pool.submit(_run_chunk, name, phase, ch) for ch in chunks]
            for i, (f, ch) in enumerate(zip(futs, chunks)):
                outs.extend(f.result())
                progress.update(len(ch))
                outs, stopped = _cut(outs, max_failures)
                if stopped:  # results come in item order: the same cut as a serial run
                    for g in futs[i + 1:]:
                        g.cancel()
                    break
        progress.close()
        res.checked = len(outs)
        margins = [m for m, _f, _n in outs if not np.isnan(m)]
        res.worst_margin = float(min(margins)) if margins else float("nan")
        res.failures = [_unscaled(ctx, f) for _m, f, _n in outs if f is not None]
        for _m, _f, notes in outs:
            _merge_notes(res.notes, notes)
    res.seconds = time.perf_counter() - t0
    return res


def _applies(ctx, name, phase):
    """Whether check ``name`` makes a claim about ``phase``: ``decrease`` for a nominal
    phase, ``robust_decrease`` for a robust one (each phase gets exactly one of them)."""
    if name in ("decrease", "robust_decrease"):
        return (name == "robust_decrease") == robust.is_robust(ctx.phases[phase])
    return True


def verify_objects(problem, laws, layers, samples=0, seed=0, workers=1, progress=None,
                   checks=None, source="<memory>", max_failures=None):
    """Verify in-memory result objects.

    Parameters
    ----------
    problem : pwactl.model.Problem
    laws : dict of str to PiecewiseAffineLaw
    layers : dict of str to PhaseLayers
    samples : int
        States per phase for the sampled cross-checks (0: skip them).
    seed : int
        Seed of the sample generator.
    workers : int
        Worker processes (1: in this process).
    progress : Progress or None
    checks : iterable of str, optional
        Run only these checks (default: all exact ones, plus the sampled ones
        when ``samples > 0``).
    max_failures : int or None
        Stop each check at its ``max_failures``-th certified failure (items in a
        fixed order, so the cut does not depend on ``workers``); None (the
        default here): evaluate every item.  :func:`pwactl.verify` and the CLI
        stop at the first.

    Returns
    -------
    VerifyReport
    """
    if max_failures is not None and max_failures < 0:
        raise ValueError(f"max_failures must be None or >= 0, got {max_failures}")
    if max_failures == 0:  # as the CLI's --max-failures 0: every item
        max_failures = None
    t0 = time.perf_counter()
    progress = progress or Progress(enabled=False)
    ctx = VerifyContext.build(problem, laws, layers, source)
    total = sum(len(pd.polys) for pd in ctx.phases.values())
    progress.start("bounding boxes", total)
    ctx.compute_boxes(progress.update)
    progress.close()
    sampled.draw_samples(ctx, samples, seed)
    names = [n for n, _i, _e in EXACT_CHECKS]
    if samples > 0:
        names += [n for n, _i, _e in SAMPLED_CHECKS]
    if checks is not None:
        wanted = set(checks)
        unknown = wanted - set(_ALL)
        if unknown:
            raise ValueError(f"unknown checks {sorted(unknown)}; known: {sorted(_ALL)}")
        names = [n for n in names if n in wanted] + \
            [n for n in _ALL if n in wanted and n not in names]
    results = []
    pool = ProcessPoolExecutor(workers, initializer=_init_worker, initargs=(ctx,)) \
        if workers > 1 else None
    try:
        if not ctx.phase_names:
            results.append(CheckResult("laws", "-", failures=[
                Failure(-1, "the result holds no law for any phase", what="set")]))
        for name in names:
            for phase in ctx.phase_names:
                if not _applies(ctx, name, phase):
                    continue
                r = _run_check(ctx, name, phase, pool, workers, progress, max_failures)
                if r.checked or name not in ("model", "handover"):
                    results.append(r)
    finally:
        if pool is not None:
            pool.shutdown()
    return VerifyReport(results, source=source, seconds=time.perf_counter() - t0)
