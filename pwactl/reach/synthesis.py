"""The synthesis driver: a plain loop around :func:`pwactl.reach.step.next_layer`.

For each phase (a phase others hand over to first) the driver computes layer after layer,
checkpoints each into the run directory, applies the stop rules and polls for a stop
(SIGTERM/SIGINT or the time limit).  The law of a finished layer (``side_work``) is queued
on the same workers at low priority, so it fills their idle moments.  The hand-over checks
run when every phase is done.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from pwactl.errors import CheckpointError, Interrupted
from pwactl.geometry.operations import bounding_box
from pwactl.parallel import ClusterLost, StopFlag, StopRequested, make_executor, stop_reason
from pwactl.results import Piece, PhaseLayers, SynthesisResult
from pwactl.scaling import Scaling

from .checkpoint import RunDirectory
from .progress import Progress, VolumeEstimator
from .state import (PhaseState, StepWork, layer_from_arrays, layer_to_arrays, row_from_dict,
                    row_to_dict, work_from_arrays, work_to_arrays)
from .step import next_layer, step_geometry, target_layer
from .stop_rules import (cover_candidates, covered, covers_reached, phase_rules,
                         uncovered_witness)
from .tasks import run_covers_check

__all__ = ["synthesize", "resume", "phase_order"]


def phase_order(problem):
    """Computation order: a phase that others hand over to is computed before them."""
    names = [ph.name for ph in problem.phases]
    order, seen = [], set()

    def visit(name, stack=()):
        if name in seen or name in stack:
            return
        nxt = problem.phase(name).hands_over_to
        if nxt is not None and nxt in names:
            visit(nxt, stack + (name,))
        seen.add(name)
        order.append(name)

    for nm in names:
        visit(nm)
    return order


class _Driver:
    """One session of a run (a fresh start or a resume)."""

    def __init__(self, problem, settings, rundir, executor, progress, scaling, states, elapsed,
                 partials, side_work, stop):
        self.problem, self.settings, self.rundir = problem, settings, rundir
        self.executor, self.progress, self.sc = executor, progress, scaling
        self.states = states
        self.stop = stop
        self.elapsed0, self.t0 = elapsed, time.monotonic()
        self.final_elapsed = None
        #: phase -> (step, StepWork, seconds) of a partial step read from the checkpoint
        self.resumed = dict(partials)
        #: phase -> manifest entry of its partial-step file
        self.partials = {name: e for name, e in _partial_entries(rundir).items()
                         if name in self.resumed}
        self.side_work = side_work
        self.side_left = 0  # side batches queued and not collected
        self.last_ckpt = time.monotonic()
        self.unfinished = []  # completed steps whose bookkeeping waits (see _run_batches)
        self.layers_unscaled = {}  # (phase, j) -> tuple of Piece in state coordinates
        self.covers_known = {}  # (phase, layers) -> (cover set, covered?)
        self.volumes = {}

    # -- time ----------------------------------------------------------------------------
    def elapsed(self):
        """Seconds of synthesis across resumes (frozen once every phase stopped)."""
        if self.final_elapsed is not None:
            return self.final_elapsed
        return self.elapsed0 + time.monotonic() - self.t0

    def _time_up(self, rules, phase_elapsed):
        tl = self.settings.get("time_limit")
        return (tl is not None and self.elapsed() >= tl) or \
            (rules.time_limit is not None and phase_elapsed() >= rules.time_limit)

    # -- checkpoints ---------------------------------------------------------------------
    def _write_manifest(self):
        self._finish_steps()  # a manifest never names a layer whose file is not written
        if self.rundir is None:
            return
        m = self.rundir.manifest
        m["phases"] = {st.name: {"steps": len(st.layers) - 1 if st.layers else -1,
                                 "done": st.done, "stop_reason": st.stop_reason,
                                 "elapsed": st.elapsed,
                                 "diagnostics": [row_to_dict(r) for r in st.rows]}
                       for st in self.states.values()}
        m["elapsed"] = self.elapsed()
        m["partial"] = [self.partials[k] for k in sorted(self.partials)] or None
        named = {info["file"] for info in self.partials.values()}
        for fname in [f for f in m["files"] if f.startswith("partial-") and f not in named]:
            self.rundir.forget(fname)
        self.rundir.write_manifest()
        self.rundir.remove_unreferenced()
        self.last_ckpt = time.monotonic()

    def _write_layer(self, k, st, j):
        if self.rundir is not None:
            self.rundir.write_arrays(f"p{k}_layer{j:05d}.npz",
                                     layer_to_arrays(st.layers[j], self.problem.n))
        self.partials.pop(st.name, None)

    def _finish_steps(self):
        """The bookkeeping of completed steps: volume estimate, layer file, manifest,
        progress line.  Deferred until the next batches are queued, so that the workers
        do not wait for it (a checkpoint's fsyncs may be slow on a batch server's disk)."""
        if not self.unfinished:
            return
        done, self.unfinished = self.unfinished, []
        for k, st, j in done:
            vol = self.volumes[st.name]
            vol.add(st.layers[j])
            st.rows[j - 1] = dataclasses.replace(st.rows[j - 1], volume_fraction=vol.fraction)
            self._write_layer(k, st, j)
        self._write_manifest()
        for _, st, j in done:
            self.progress.step_done(st.name, st.rows[j - 1])

    def _save_partial(self, k, name, j, work, seconds):
        self._finish_steps()
        if self.rundir is None:
            return
        fname = self.rundir.write_arrays(f"partial-p{k}-{{digest}}.npz",
                                         work_to_arrays(work, self.problem.n))
        self.partials[name] = {"phase": name, "step": j, "seconds": seconds, "file": fname}
        self._write_manifest()

    # -- running batches -----------------------------------------------------------------
    def _run_batches(self, q, fn, payloads, into, should_stop, save):
        """Run a round of batches on the queue; results into ``into``.  Side results
        met meanwhile are collected; a long round checkpoints every ``checkpoint_every``
        seconds (``save``)."""
        keys = set()
        for i, payload in enumerate(payloads):
            keys.add(("round", i))
            q.submit(("round", i), fn, payload)
        self._finish_steps()  # the workers are busy now
        every = self.settings.get("checkpoint_every")
        while keys:
            try:
                key, out = q.next_done(should_stop)
            except StopRequested:
                q.discard(keys)
                raise
            if key[0] == "side":
                self._collect_side(key[1], out)
                continue
            keys.discard(key)
            for item_key, value, lps in out:
                into[item_key] = (value, lps)
            if every is not None and keys and time.monotonic() - self.last_ckpt >= every:
                save()

    def _collect_side(self, phase, out):
        self.side_left -= 1
        self.side_work.collect(phase, out)

    def _queue_side(self, q, name, j):
        if self.side_work is None:
            return
        for i, (fn, payload) in enumerate(self.side_work.layer_done(
                self.problem, name, j, self._layer(name, j), self._layer(name, j - 1))):
            q.submit(("side", name, j, i), fn, payload, low=True)
            self.side_left += 1

    # -- a phase -------------------------------------------------------------------------
    def _phase(self, q, k, phase):
        st = self.states[phase.name]
        if st.done:
            return
        rules = phase_rules(self.problem, phase, self.sc, self.settings.get("max_steps"),
                            self.settings.get("max_regions"))
        geom = step_geometry(self.problem, phase, self.sc)
        if not st.layers:
            st.layers.append(target_layer(self.problem, phase, self.sc))
            self._write_layer(k, st, 0)
            self._write_manifest()
        self.progress.phase_start(phase.name, len(st.layers) - 1, rules.max_steps)
        t0, e0 = time.monotonic(), st.elapsed

        def phase_elapsed():
            return e0 + time.monotonic() - t0

        def should_stop():
            return self.stop.signalled is not None or self._time_up(rules, phase_elapsed)

        reason = self._first_rule(q, st, rules, None, should_stop)
        while reason is None:
            j = len(st.layers)
            work, seconds0 = StepWork(), 0.0
            resumed = self.resumed.pop(phase.name, None)
            if resumed is not None and resumed[0] == j:
                _, work, seconds0 = resumed
            t_step = time.monotonic()

            def seconds():
                return seconds0 + time.monotonic() - t_step

            def save():
                self._save_partial(k, st.name, j, work, seconds())

            def run(fn, payloads, into):
                self._run_batches(q, fn, payloads, into, should_stop, save)

            try:
                layer, row = next_layer(geom, st.layers, rules, run, work, self.executor.workers)
            except StopRequested as stopped:
                st.elapsed = phase_elapsed()
                if self.stop.signalled is not None or isinstance(stopped, ClusterLost):
                    save()  # the finished tasks of this step
                    raise
                reason = "time_limit"  # the step's unfinished work is dropped
                break
            st.layers.append(layer)
            st.rows.append(dataclasses.replace(row, seconds=float(seconds()),
                                               volume_method=self.volumes[st.name].method))
            st.elapsed = phase_elapsed()
            self.unfinished.append((k, st, j))
            self._queue_side(q, phase.name, j)
            reason = self._first_rule(q, st, rules, st.rows[-1], should_stop)
        st.done, st.stop_reason = True, reason
        self.partials.pop(phase.name, None)
        self._write_manifest()
        self.progress.phase_end(phase.name, reason)

    def _first_rule(self, q, st, rules, row, should_stop):
        """The first stop rule that fires after a step (or before the first), or None."""
        if row is not None and row.pieces == 0:
            return "converged"
        try:
            if self._covers(q, st, rules, should_stop):
                return "covers"
        except StopRequested as stopped:
            if self.stop.signalled is not None or isinstance(stopped, ClusterLost):
                raise  # the layers are complete; a resume repeats the check
            return "time_limit"
        if rules.max_regions is not None and st.n_pieces >= rules.max_regions:
            return "max_regions"
        if rules.max_steps is not None and len(st.layers) - 1 >= rules.max_steps:
            return "max_steps"
        tl = self.settings.get("time_limit")
        if (tl is not None and self.elapsed() >= tl) or \
                (rules.time_limit is not None and st.elapsed >= rules.time_limit):
            return "time_limit"
        return None

    def _covers(self, q, st, rules, should_stop):
        """``until_covers``: points are tested here; a set's covering test runs as a task
        (on a worker, while the others go on with the law)."""
        if rules.cover_points is not None:
            return covers_reached(rules, st.all_pieces())
        if rules.cover_set is None:
            return False
        P = rules.cover_set
        check = (0, np.array(P.A), np.array(P.b),
                 [(p.A, p.b) for p in cover_candidates(P, st.all_pieces())])
        res = {}
        self._run_batches(q, run_covers_check, [check], res, should_stop, lambda: None)
        self.covers_known[(st.name, len(st.layers))] = (P, bool(res[0][0]))
        return bool(res[0][0])

    def _covered(self, T, name):
        """``T ⊆ K_N`` of phase ``name``; the last ``until_covers`` answer when it was
        about the same set (a hand-over to a phase that covers this one's target)."""
        known = self.covers_known.get((name, len(self.states[name].layers)))
        if known is not None and known[0].A.shape == T.A.shape \
                and np.array_equal(known[0].A, T.A) and np.array_equal(known[0].b, T.b):
            return known[1]
        return covered(T, self.states[name].all_pieces())

    def _layer(self, name, j):
        """Layer j of a phase in state coordinates (unscaled once, then kept)."""
        if (name, j) not in self.layers_unscaled:
            self.layers_unscaled[(name, j)] = tuple(
                Piece(self.sc.unscale_set(p.polytope), j, p.mode, p.successor)
                for p in self.states[name].layers[j])
        return self.layers_unscaled[(name, j)]

    # -- the run -------------------------------------------------------------------------
    def run(self):
        for ph in self.problem.phases:
            Xz = self.sc.state_set(ph.X)
            lo, hi = bounding_box(Xz)
            self.volumes[ph.name] = VolumeEstimator(Xz, lo, hi)
            self.volumes[ph.name].add(self.states[ph.name].all_pieces()[1:])
        index = {ph.name: k for k, ph in enumerate(self.problem.phases)}
        try:
            with self.executor.queue() as q:
                for name in phase_order(self.problem):
                    self._phase(q, index[name], self.problem.phase(name))
                self.final_elapsed = self.elapsed()
                t_side = None
                if self.side_left:
                    label = getattr(self.side_work, "label", "side tasks")
                    how = "left to solve" if self.executor.in_process else "still running"
                    self.progress.note(f"synthesis done; {self.side_left} {label} {how}")
                    t_side = time.monotonic()
                while self.side_left:
                    key, out = q.next_done(lambda: self.stop.signalled is not None)
                    self._collect_side(key[1], out)
                if t_side is not None:
                    self.progress.note(f"{label}: the last ones done in "
                                       f"{time.monotonic() - t_side:.1f} s")
            if self.stop.signalled is not None:
                raise StopRequested
            return self._result()
        except StopRequested as stopped:
            where = self.rundir.path if self.rundir is not None else None
            msg = f"interrupted by {stop_reason(self.stop, stopped)}"
            if where is not None:
                msg += f"; checkpoint in {where}; resume with: pwactl resume {where}"
            exc = Interrupted(msg)
            exc.run_dir = where
            raise exc from None

    def _result(self):
        phases = []
        for ph in self.problem.phases:
            st = self.states[ph.name]
            handover = None
            nxt = ph.hands_over_to
            if nxt is not None and nxt in self.states:
                T = self.sc.state_set(ph.target)
                holds = self._covered(T, nxt)
                wit = None
                if not holds:
                    w = uncovered_witness(T, self.states[nxt].all_pieces())
                    wit = None if w is None else self.sc.unscale_points(w)[0].tolist()
                handover = {"next": nxt, "holds": bool(holds), "witness": wit}
            layers = tuple(self._layer(ph.name, j) for j in range(len(st.layers)))
            phases.append(PhaseLayers(ph.name, layers, tuple(st.rows), st.stop_reason, handover))
        if self.rundir is not None:
            self.rundir.manifest["finished"] = True
            self.rundir.manifest["handover"] = {p.phase: p.handover for p in phases}
            self._write_manifest()
        return SynthesisResult(self.problem, tuple(phases))


def _settings(max_steps, max_regions, time_limit, checkpoint_every, out):
    # the result path absolute: `pwactl resume` may run from another directory
    return {"max_steps": max_steps, "max_regions": max_regions, "time_limit": time_limit,
            "checkpoint_every": checkpoint_every,
            "out": None if out is None else str(Path(out).absolute())}


def _source_path(source):
    """The spec's path as the manifest records it: absolute where it names a file."""
    return str(Path(source).absolute()) if source and Path(source).is_file() else str(source)


def synthesize(problem, *, max_steps=None, max_regions=None, time_limit=None, workers=None,
               scheduler=None, run_dir=None, checkpoint_every=300.0, progress=False, out=None,
               side_work=None, executor=None):
    """Minimum-time layers of every phase of ``problem``.

    Parameters
    ----------
    problem : pwactl.model.Problem
    max_steps, max_regions : int, optional
        Override the spec's stop rules of every phase.
    time_limit : float, optional
        Wall-time budget of the whole run [s] (counted across resumes).
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``; 1 = in-process).
    scheduler : str or distributed.Client, optional
        A dask.distributed scheduler address; overrides ``workers``.
    run_dir : path, optional
        Checkpoint into this run directory (resumable with :func:`resume`).
    checkpoint_every : float
        Seconds between checkpoints inside a long step (default 300).
    progress : bool or Progress
        Report progress on stderr (tqdm bar on a terminal, lines otherwise).
    out : path, optional
        The result file the run is for (recorded in the manifest for resume).
    side_work : optional
        Work run on the same workers as each layer is completed (the law, see
        :class:`pwactl.law.region_law.LawDuringSynthesis`): an object with
        ``layer_done(problem, phase, j, layer, below) -> [(fn, payload)]`` (layers j
        and j-1 as tuples of :class:`~pwactl.results.Piece`) and
        ``collect(phase, result)`` for each ``fn(payload)``.  Its batches start only
        when no batch of the synthesis waits; they are finished before this returns
        (and lost on an interruption).
    executor : optional
        An executor of :func:`pwactl.parallel.make_executor` (``workers`` and
        ``scheduler`` are then not used; the caller closes it).

    Returns
    -------
    SynthesisResult

    Raises
    ------
    pwactl.errors.Interrupted
        On SIGTERM/SIGINT, after a valid checkpoint was written.
    pwactl.errors.CheckpointError
        When ``run_dir`` holds an unfinished run.
    """
    from pwactl.version import __version__

    settings = _settings(max_steps, max_regions, time_limit, checkpoint_every, out)
    sc = Scaling.from_problem(problem)
    rundir = None
    if run_dir is not None:
        rundir = RunDirectory.create(run_dir, problem, {
            "pwactl_version": __version__, "source": _source_path(problem.source),
            "source_given": str(problem.source),
            "settings": settings,
            "scaling": sc.to_dict(), "phases": {}, "elapsed": 0.0, "partial": None,
            "phase_order": phase_order(problem), "finished": False})
    states = {ph.name: PhaseState(ph.name) for ph in problem.phases}
    return _run(problem, settings, rundir, sc, states, 0.0, {}, workers, scheduler, progress,
                side_work, executor)


def _run(problem, settings, rundir, sc, states, elapsed, partials, workers, scheduler, progress,
         side_work=None, executor=None):
    from threadpoolctl import threadpool_limits

    prog = progress if isinstance(progress, Progress) else Progress(bool(progress))
    own = executor is None
    if own:
        executor = make_executor(workers, scheduler)
    ok = False
    try:
        with threadpool_limits(1), StopFlag() as stop:  # small matrices: BLAS threads only spin
            prog.note(f"synthesis of {problem.name}: executor {executor.description}")
            result = _Driver(problem, settings, rundir, executor, prog, sc, states, elapsed,
                             partials, side_work, stop).run()
        ok = True
        return result
    finally:
        if own:
            executor.close(kill=not ok)


def _partial_entries(rundir):
    """The manifest's partial steps by phase (a list; one dict in older run directories)."""
    entries = (rundir.manifest.get("partial") if rundir is not None else None) or []
    return {e["phase"]: e for e in ([entries] if isinstance(entries, dict) else entries)}


def resume(run_dir, *, workers=None, scheduler=None, progress=False, side_work=None,
           executor=None):
    """Continue the run in ``run_dir``; returns ``(SynthesisResult, manifest)``.

    Refuses (:class:`~pwactl.errors.CheckpointError`) a run directory whose spec copy or
    original spec changed, that another pwactl major version wrote, or whose files are
    damaged.  ``side_work`` and ``executor`` as for :func:`synthesize` (``side_work`` for
    the layers computed in this session).
    """
    from pwactl.version import __version__
    from pwactl.spec import load_spec

    rd = RunDirectory.open(run_dir, __version__)
    m = rd.manifest
    problem = load_spec(rd.spec_path)
    if m.get("source"):  # the original spec path as synth was given it, not the run's copy
        problem = dataclasses.replace(problem, source=m.get("source_given") or m["source"])
    try:
        sc = Scaling.from_dict(m["scaling"])
        states = {}
        for k, ph in enumerate(problem.phases):
            info = m["phases"].get(ph.name)
            st = PhaseState(ph.name)
            if info is not None:
                st.layers = [layer_from_arrays(rd.read_arrays(f"p{k}_layer{j:05d}.npz"))
                             for j in range(info["steps"] + 1)]
                st.rows = [row_from_dict(r) for r in info["diagnostics"]]
                st.done, st.stop_reason = bool(info["done"]), info["stop_reason"]
                st.elapsed = float(info["elapsed"])
            states[ph.name] = st
        partials = {name: (int(p["step"]), work_from_arrays(rd.read_arrays(p["file"])),
                           float(p["seconds"]))
                    for name, p in _partial_entries(rd).items()}
        settings, elapsed = dict(m["settings"]), float(m.get("elapsed", 0.0))
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        # the files' hashes matched, so this is a manifest or file edited by hand
        raise CheckpointError(f"{rd.path}: damaged checkpoint ({type(exc).__name__}: {exc}); "
                              "start a new run with `pwactl synth`") from None
    result = _run(problem, settings, rd, sc, states, elapsed, partials,
                  workers, scheduler, progress, side_work, executor)
    return result, rd.manifest
