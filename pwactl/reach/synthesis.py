"""The synthesis driver: minimum-time layers of every phase, checkpointed and resumable.

One step j of a phase (see ``docs/reach.md``):

1. pre-set tasks for every (piece of L_{j-1}, mode of the phase) — only the
   newest layer: pre-sets of older pieces already lie in K_{j-1};
2. the full-dimensional results (*candidates*) are ordered by decreasing
   Chebyshev radius (ties: task index) — an order that depends only on the
   results, never on completion order or worker count;
3. cover tasks drop a candidate covered by K_{j-1} (*pruned*) or by K_{j-1}
   together with the candidates before it (*absorbed*, counted as
   ``merged``); by induction the union of the kept pieces still equals the
   union of all candidates, so K_j is exact (up to lower-dimensional sets).

With local processes or dask all phases run at once, their rounds sharing one
task queue: the main-process work of one phase (ordering, stop rules, volume
estimate, checkpoints) overlaps the batches of the others, and a phase's
small last round no longer leaves workers idle.  Each phase's computation is
unchanged by that, so the arrays equal those of a serial run.  In-process
(one worker) the phases run one after the other, a phase others hand over to
first.  The hand-over checks run when all phases are done.
"""

from __future__ import annotations

import dataclasses
import signal
import threading
import time
from itertools import product

import numpy as np

from pwactl.errors import Interrupted
from pwactl.geometry.operations import bounding_box, chebyshev_ball, intersect, minimal
from pwactl.geometry.polytope import Polytope

from .checkpoint import RunDirectory
from .executor import StopRequested, batches, make_executor
from .local_workers import single_threaded_blas
from .layers import Piece, PhaseLayers, StepRow, SynthesisResult
from .preset import decouple
from .progress import Progress, VolumeEstimator
from .scaling import Scaling
from .simplify import default_max_rows
from .state import (PhaseState, ZPiece, layer_from_arrays, layer_to_arrays, partial_from_arrays,
                    partial_to_arrays, row_from_dict, row_to_dict)
from .stop_rules import (boxes_meet, cover_candidates, covered, covers_reached, drop_slivers,
                         phase_rules, uncovered_witness)
from .tasks import (COVER_ABSORBED, COVER_KEPT, COVER_PRUNED, PRESET_OK, ModeData, StepGeometry,
                    run_cover_batch, run_covers_check, run_preset_batch)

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


def _step_geometry(problem, phase, sc, fast_preset=True):
    n = problem.n
    Xz = sc.state_set(phase.X)
    Cz = sc.joint_set(phase.constraints)
    Uz = Polytope(phase.U.A * sc.su, phase.U.b - phase.U.A @ sc.cu)
    ulo, uhi = bounding_box(Uz)
    modes = []
    for name in phase.modes:
        i = next(k for k, md in enumerate(problem.modes) if md.name == name)
        md = problem.modes[i]
        Az, Bz, fz = sc.dynamics(md.A, md.B, md.f)
        dom = minimal(intersect(sc.state_set(md.domain), Xz))
        if chebyshev_ball(dom)[1] <= 0:
            continue  # the mode cannot act inside X
        lo, hi = bounding_box(dom)
        # interval image of box(dom) x box(U) under z+ = Az z + Bz w + fz
        c_z, r_z = 0.5 * (lo + hi), 0.5 * (hi - lo)
        c_u, r_u = 0.5 * (ulo + uhi), 0.5 * (uhi - ulo)
        mid = Az @ c_z + Bz @ c_u + fz
        rad = np.abs(Az) @ r_z + np.abs(Bz) @ r_u
        dec = decouple(dom, Cz, n, problem.m) if fast_preset else None
        modes.append(ModeData(i, Az, Bz, fz, dom, mid - rad, mid + rad, dec))
    rows = phase.synthesis.max_rows
    return StepGeometry(n, tuple(modes), Cz, default_max_rows(n) if rows is None else rows,
                        phase.synthesis.sliver_ratio, phase.synthesis.margin)


def _zpiece(P, mode, succ, radius=None):
    r = chebyshev_ball(P)[1] if radius is None else radius
    lo, hi = bounding_box(P)
    return ZPiece(P, mode, succ, lo, hi, float(r))


@dataclasses.dataclass
class _Round:
    """A round of batches a phase hands to the driver: ``fn`` over ``payloads``; every
    result item goes into ``results`` via ``unpack``; ``save`` checkpoints the phase's
    partial step; ``should_stop`` says when the phase is to stop."""

    fn: object
    payloads: list
    results: dict
    unpack: object
    should_stop: object
    save: object
    left: int = 0
    #: one function per payload instead of ``fn`` (a round of mixed tasks)
    fns: list | None = None
    #: true once the rest of the round is not wanted (its batches are withdrawn)
    enough: object = None


class _CoversReached(Exception):
    """The ``until_covers`` test of the last layer, run beside the next step's first
    batches, found the set covered: that step is abandoned and the phase stops."""


#: key of the ``until_covers`` test's result among a step's pre-set results
_COVERS_KEY = -1


@dataclasses.dataclass
class _SideTasks:
    """Batches of the caller's side work (e.g. the law of a finished layer): queued behind
    the synthesis' own, not waited for."""

    phase: str
    tasks: list  # (fn, payload)


class _Synthesis:
    """One session of a run (a fresh start or a resume)."""

    def __init__(self, problem, settings, rundir, executor, progress, scaling, states, elapsed,
                 partials, side_work=None):
        self.problem = problem
        self.settings = settings
        self.rundir = rundir
        self.executor = executor
        self.progress = progress
        self.sc = scaling
        self.states = states
        self.elapsed0 = elapsed
        self.t0 = time.monotonic()
        self.resumed = dict(partials)  # phase -> (step, r1, r2, seconds) of a resumed step
        #: phase -> manifest entry of its partial-step file (a resumed run's stay named
        #: until the phase's step completes or is saved anew)
        self.partials = {name: e for name, e in _partial_entries(rundir).items()
                         if name in self.resumed}
        self.signalled = None
        #: > 0 while main-process work may be abandoned at once by a signal (no checkpoint
        #: write in progress, nothing half-updated that a later checkpoint would record)
        self.interruptible = 0
        self.last_ckpt = time.monotonic()
        self.side_work = side_work
        self.final_elapsed = None
        self._layers = {}  # (phase, j) -> the layer in state coordinates (tuple of Piece)
        #: (phase, layers) -> (cover set, covered?) of the phase's until_covers tests
        self._covers_known = {}
        #: the bookkeeping of completed steps (volume, checkpoint, progress line), run by
        #: the driver once the phase's next round is queued (:meth:`_finish_steps`)
        self._unfinished = []

    # -- time and stop --------------------------------------------------------------------
    def elapsed(self):
        """Seconds of synthesis (across resumes); frozen once every phase has stopped
        (the side work still finishing after that is not synthesis)."""
        if self.final_elapsed is not None:
            return self.final_elapsed
        return self.elapsed0 + time.monotonic() - self.t0

    def _time_up(self, st, rules, phase_t0, phase_e0):
        tl = self.settings.get("time_limit")
        if tl is not None and self.elapsed() >= tl:
            return True
        return rules.time_limit is not None and phase_e0 + time.monotonic() - phase_t0 \
            >= rules.time_limit

    # -- checkpoints ------------------------------------------------------------------------
    def _manifest_phases(self):
        return {st.name: {"steps": len(st.layers) - 1 if st.layers else -1, "done": st.done,
                          "stop_reason": st.stop_reason, "elapsed": st.elapsed,
                          "diagnostics": [row_to_dict(r) for r in st.rows]}
                for st in self.states.values()}

    def _write_manifest(self):
        self._finish_steps()  # the manifest never names a layer whose file is not written
        if self.rundir is None:
            return
        m = self.rundir.manifest
        m["phases"] = self._manifest_phases()
        m["elapsed"] = self.elapsed()
        m["partial"] = [self.partials[k] for k in sorted(self.partials)] or None
        named = {info["file"] for info in self.partials.values()}
        for fname in [f for f in m["files"] if f.startswith("partial-") and f not in named]:
            self.rundir.forget(fname)
        self.rundir.write_manifest()
        self.rundir.remove_unreferenced()
        self.last_ckpt = time.monotonic()

    def _save_layer(self, k, st, j):
        self._write_layer(k, st, j)
        self._write_manifest()

    def _write_layer(self, k, st, j):
        if self.rundir is None:
            return
        self.rundir.write_arrays(f"p{k}_layer{j:05d}.npz", layer_to_arrays(st.layers[j], self.problem.n))
        self.partials.pop(st.name, None)

    def _finish_steps(self):
        """Finish the completed steps: the volume estimate into their rows, their layer
        checkpoint, their progress line.  The driver calls this once the phase's next
        round is queued, so that the workers do not wait for this process's bookkeeping
        (a checkpoint's fsyncs may take long on a batch server's disk); any manifest write
        calls it first."""
        if not self._unfinished:
            return
        done, self._unfinished = self._unfinished, []
        for k, st, j, i in done:
            vol = self.volumes[st.name]
            vol.add(st.layers[j])
            st.rows[i] = dataclasses.replace(st.rows[i], volume_fraction=vol.fraction)
            self._write_layer(k, st, j)
        self._write_manifest()
        for _, st, _, i in done:
            self.progress.step_done(st.name, st.rows[i])

    def _save_partial(self, k, name, j, r1, r2, seconds):
        self._finish_steps()
        if self.rundir is None:
            return
        r1 = {t: v for t, v in r1.items() if t != _COVERS_KEY}
        fname = self.rundir.write_arrays(f"partial-p{k}-{{digest}}.npz",
                                         partial_to_arrays(r1, r2, self.problem.n))
        self.partials[name] = {"phase": name, "step": j, "seconds": seconds, "file": fname}
        self._write_manifest()

    # -- one step ---------------------------------------------------------------------------
    @staticmethod
    def _run_round(fn, payloads, results, unpack, should_stop, save, fns=None, enough=None):
        """Hand a round of batches to the driver (:meth:`_drive`); resumes when all are in
        (or ``enough()`` turns true)."""
        if payloads:
            yield _Round(fn, payloads, results, unpack, should_stop, save, fns=fns,
                         enough=enough)

    def _step(self, k, st, geom, j, should_stop, r1, r2, seconds0, rules, check=None):
        n = self.problem.n
        t0 = time.monotonic()
        seconds = lambda: seconds0 + time.monotonic() - t0  # noqa: E731
        save = lambda: self._save_partial(k, st.name, j, r1, r2, seconds())  # noqa: E731
        prev = st.layers[j - 1]
        slots = range(len(geom.modes))
        tasks = [(t, s, slot) for t, (s, slot) in enumerate(product(range(len(prev)), slots))]
        todo = [(t, slot, np.array(prev[s].polytope.A), np.array(prev[s].polytope.b), prev[s].lo,
                 prev[s].hi) for t, s, slot in tasks if t not in r1]
        try:
            payloads = [(geom, b) for b in batches(todo, self.executor.workers)]
            fns = enough = None
            if check is not None:  # the last layer's until_covers test goes first
                payloads = [check] + payloads
                fns = [run_covers_check] + [run_preset_batch] * (len(payloads) - 1)
                enough = lambda: r1.get(_COVERS_KEY, (False,))[0]  # noqa: E731
            yield from self._run_round(run_preset_batch, payloads, r1,
                                       lambda it: (it[1], it[2]), should_stop, save, fns,
                                       enough)
            if check is not None:
                covered_now = bool(r1.pop(_COVERS_KEY)[0])
                self._covers_known[(st.name, len(st.layers))] = (rules.cover_set, covered_now)
                if covered_now:
                    raise _CoversReached
            self.interruptible += 1  # main-process work between the rounds
            cands = [t for t, _, _ in tasks if r1[t][0][0] == PRESET_OK]
            order = sorted(cands, key=lambda t: (-r1[t][0][3], t))
            order, slivers = drop_slivers(order, r1, rules, geom.sliver_ratio)
            old = st.all_pieces()
            old_lo = np.array([p.lo for p in old]).reshape(-1, n)
            old_hi = np.array([p.hi for p in old]).reshape(-1, n)
            c_lo = np.array([r1[t][0][4] for t in order]).reshape(-1, n)
            c_hi = np.array([r1[t][0][5] for t in order]).reshape(-1, n)
            ctasks = []
            for pos, t in enumerate(order):
                if t in r2:
                    continue
                res = r1[t][0]
                mo = np.flatnonzero(boxes_meet(res[4], res[5], old_lo, old_hi))
                me = np.flatnonzero(boxes_meet(res[4], res[5], c_lo[:pos], c_hi[:pos]))
                ctasks.append((t, res[1], res[2],
                               [(old[i].polytope.A, old[i].polytope.b) for i in mo],
                               [(r1[order[i]][0][1], r1[order[i]][0][2]) for i in me]))
            self.interruptible -= 1
            yield from self._run_round(run_cover_batch, batches(ctasks, self.executor.workers),
                                       r2, lambda it: (it[1], it[2]), should_stop, save)
        except StopRequested:
            self.interruptible = 0
            if self.signalled is not None:
                save()  # the finished tasks of this step
            raise
        layer = []
        for t in order:
            if r2[t][0] == COVER_KEPT:
                res = r1[t][0]
                md = geom.modes[tasks[t][2]]
                layer.append(ZPiece(Polytope(res[1], res[2], normalise=False), md.index,
                                    tasks[t][1], res[4], res[5], res[3]))
        st.layers.append(layer)
        lps = sum(v[1] for v in r1.values()) + sum(v[1] for v in r2.values())
        row = StepRow(step=j, generated=len(cands),
                      pruned=slivers + sum(1 for t in order if r2[t][0] == COVER_PRUNED),
                      merged=sum(1 for t in order if r2[t][0] == COVER_ABSORBED),
                      pieces=len(layer), total_regions=st.n_regions,
                      volume_fraction=float("nan"),
                      volume_method=self.volumes[st.name].method, lps=int(lps),
                      seconds=float(seconds()),
                      approx_loss=max((float(r1[t][0][6]) for t in order
                                       if r2[t][0] == COVER_KEPT), default=0.0))
        st.rows.append(row)
        return row

    # -- a phase ----------------------------------------------------------------------------
    def _phase(self, k, phase):
        """One phase, as a generator of rounds (:class:`_Round`) for :meth:`_drive`."""
        st = self.states[phase.name]
        if st.done:
            return
        rules = phase_rules(self.problem, phase, self.sc, self.settings.get("max_steps"),
                            self.settings.get("max_regions"))
        geom = _step_geometry(self.problem, phase, self.sc)
        if not st.layers:
            T = minimal(self.sc.state_set(phase.target))
            st.layers.append([_zpiece(T, -1, -1)])
            self._save_layer(k, st, 0)
        self.progress.phase_start(phase.name, len(st.layers) - 1, rules.max_steps)
        phase_t0, phase_e0 = time.monotonic(), st.elapsed

        def should_stop():
            return self.signalled is not None or self._time_up(st, rules, phase_t0, phase_e0)

        reason = self._check_rules(st, rules, None)
        check = None  # an until_covers test to run with the next step's first batches
        while reason is None:
            j = len(st.layers)
            r1, r2, sec0 = {}, {}, 0.0
            resumed = self.resumed.pop(phase.name, None)
            if resumed is not None and resumed[0] == j:
                _, r1, r2, sec0 = resumed
            try:
                row = yield from self._step(k, st, geom, j, should_stop, r1, r2, sec0, rules,
                                            check)
            except _CoversReached:
                st.elapsed = phase_e0 + time.monotonic() - phase_t0
                reason = "covers"
                break
            except StopRequested:
                st.elapsed = phase_e0 + time.monotonic() - phase_t0
                if self.signalled is not None:
                    raise
                reason = "covers" if r1.get(_COVERS_KEY, (False,))[0] else "time_limit"
                break
            st.elapsed = phase_e0 + time.monotonic() - phase_t0
            self._unfinished.append((k, st, j, len(st.rows) - 1))
            if self.side_work is not None:
                tasks = self.side_work.layer_done(self.problem, phase.name, j,
                                                  self._layer(phase.name, j),
                                                  self._layer(phase.name, j - 1))
                if tasks:
                    yield _SideTasks(phase.name, list(tasks))
            try:
                reason, check = yield from self._rules_after_step(st, rules, row, should_stop)
            except StopRequested:
                if self.signalled is not None:
                    raise  # layer j is checkpointed; a resume repeats the check
                reason = "time_limit"
        st.done, st.stop_reason = True, reason
        self.partials.pop(phase.name, None)  # e.g. of a step abandoned when it was covered
        self._write_manifest()
        self.progress.phase_end(phase.name, reason)

    def _rules_after_step(self, st, rules, row, should_stop):
        """Generator: ``(stop reason, None)`` after a completed step, or ``(None, check)``:
        go on, and run ``check``, the covering test of an ``until_covers`` *set*, as the
        first task of the next step's pre-set round (the step is abandoned if it finds
        the set covered).  The test can take a while: as a task, it runs beside the next
        step's batches and this process keeps feeding the workers.  When another rule
        fires too, the test runs alone first (``covers`` is the reason named first)."""
        if row.pieces == 0 or rules.cover_points is not None or rules.cover_set is None:
            return self._check_rules(st, rules, row), None
        P = rules.cover_set
        polys = cover_candidates(P, st.all_pieces())
        check = (_COVERS_KEY, np.array(P.A), np.array(P.b), [(q.A, q.b) for q in polys])
        other = self._check_rules(st, rules, row, covers=False)
        if other is None:
            return None, check
        res = {}
        yield from self._run_round(run_covers_check, [check], res, lambda it: it[1],
                                   should_stop, lambda: None)
        self._covers_known[(st.name, len(st.layers))] = (P, bool(res[_COVERS_KEY]))
        return ("covers" if res[_COVERS_KEY] else other), None

    def _covered(self, T, name):
        """``T ⊆ K_N`` of phase ``name``; the answer of its last ``until_covers`` test when
        that was about the same set (a hand-over to a phase that covers this one's target)."""
        known = self._covers_known.get((name, len(self.states[name].layers)))
        if known is not None and known[0].A.shape == T.A.shape \
                and np.array_equal(known[0].A, T.A) and np.array_equal(known[0].b, T.b):
            return known[1]
        return covered(T, self.states[name].all_pieces())

    def _check_rules(self, st, rules, row, covers=True):
        # the covering test runs in this process and may take a while: a signal stops it at
        # once (the step's layer is already checkpointed; a resume repeats the check)
        self.interruptible += 1
        try:
            return self._first_rule(st, rules, row, covers)
        finally:
            self.interruptible -= 1

    def _first_rule(self, st, rules, row, covers=True):
        if row is not None and row.pieces == 0:
            return "converged"
        if covers and (rules.cover_points is not None or rules.cover_set is not None) \
                and covers_reached(rules, st.all_pieces()):
            return "covers"
        if rules.max_regions is not None and st.n_regions >= rules.max_regions:
            return "max_regions"
        if rules.max_steps is not None and len(st.layers) - 1 >= rules.max_steps:
            return "max_steps"
        tl = self.settings.get("time_limit")
        if (tl is not None and self.elapsed() >= tl) or \
                (rules.time_limit is not None and st.elapsed >= rules.time_limit):
            return "time_limit"
        return None

    def _layer(self, name, j):
        """Layer j of a phase in state coordinates (unscaled once, then kept)."""
        if (name, j) not in self._layers:
            self._layers[(name, j)] = tuple(
                Piece(self.sc.unscale_set(p.polytope), j, p.mode, p.successor)
                for p in self.states[name].layers[j])
        return self._layers[(name, j)]

    # -- the driver -------------------------------------------------------------------------
    def _drive(self, names, index, together):
        """Run the phases ``names``, all at once (``together``) or one after the other:
        their rounds share one task queue of the executor, and a phase resumes when its
        round is complete.  Side tasks (:class:`_SideTasks`) wait behind the rounds;
        they are finished after the last phase stopped.  A phase whose ``should_stop``
        turns true gets :class:`StopRequested` thrown into it: it ends on its time
        limit, or, on a signal, checkpoints its step and re-raises (then every phase
        still in flight does the same and the run stops)."""
        gens, rounds, count, side = {}, {}, [0], [0]  # rounds: phase -> (_Round, number)
        waiting = list(names)  # phases not started yet

        def start_next():
            while waiting and (together or not rounds):
                name = waiting.pop(0)
                gens[name] = self._phase(index[name], self.problem.phase(name))
                advance(name)
            if not rounds and not waiting and self.final_elapsed is None:
                self.final_elapsed = self.elapsed()
                if side[0]:
                    label = getattr(self.side_work, "label", "side tasks")
                    self.progress.note(f"synthesis done; {side[0]} {label} still running")

        def advance(name, exc=None):
            try:
                resume_phase(name, exc)
            finally:
                self._finish_steps()  # the phase's next round is queued: the workers are busy

        def resume_phase(name, exc):
            rounds.pop(name, None)
            while True:
                try:
                    rnd = gens[name].throw(exc) if exc is not None else next(gens[name])
                except StopIteration:
                    start_next()
                    return
                exc = None
                count[0] += 1
                if isinstance(rnd, _SideTasks):
                    for i, (fn, payload) in enumerate(rnd.tasks):
                        q.submit(("side", name, count[0], i), fn, payload, low=True)
                    side[0] += len(rnd.tasks)
                    continue
                rnd.left = len(rnd.payloads)
                rounds[name] = (rnd, count[0])
                for i, payload in enumerate(rnd.payloads):
                    q.submit(("round", name, count[0], i),
                             rnd.fn if rnd.fns is None else rnd.fns[i], payload)
                return

        def any_stop():
            return self.signalled is not None \
                or any(rnd.should_stop() for rnd, _ in rounds.values())

        with self.executor.queue() as q:
            try:
                start_next()
                while rounds or side[0]:
                    try:
                        (kind, name, num, _), out = q.next_done(any_stop)
                    except StopRequested:
                        if self.signalled is not None:
                            raise
                        for nm in [nm for nm, (r, _) in rounds.items() if r.should_stop()]:
                            r, num = rounds[nm]
                            q.discard([("round", nm, num, i) for i in range(len(r.payloads))])
                            advance(nm, StopRequested())  # the phase ends on its time limit
                        continue
                    if kind == "side":
                        side[0] -= 1
                        self.side_work.collect(name, out)
                        continue
                    rnd = rounds[name][0]
                    for item in out:
                        rnd.results[item[0]] = rnd.unpack(item)
                    rnd.left -= 1
                    ck = self.settings.get("checkpoint_every")
                    if ck is not None and time.monotonic() - self.last_ckpt >= ck:
                        for r, _ in rounds.values():
                            r.save()
                    if rnd.left and rnd.enough is not None and rnd.enough():
                        q.discard([("round", name, num, i) for i in range(len(rnd.payloads))])
                        rnd.left = 0
                    if rnd.left == 0:
                        advance(name)
            except StopRequested:
                if self.signalled is None:
                    raise
                for name in list(rounds):
                    try:
                        advance(name, StopRequested())  # checkpoints the phase's step
                    except StopRequested:
                        pass
                raise

    # -- the run ----------------------------------------------------------------------------
    def run(self):
        self.volumes = {}
        for ph in self.problem.phases:
            Xz = self.sc.state_set(ph.X)
            lo, hi = bounding_box(Xz)
            self.volumes[ph.name] = VolumeEstimator(Xz, lo, hi)
            self.volumes[ph.name].add(self.states[ph.name].all_pieces()[1:])
        index = {ph.name: k for k, ph in enumerate(self.problem.phases)}
        order = phase_order(self.problem)
        with _signals(self):
            try:
                self._drive(order, index, together=self.executor.workers > 1)
                if self.signalled is not None:
                    raise StopRequested
                return self._result()
            except StopRequested:
                where = self.rundir.path if self.rundir is not None else None
                msg = f"interrupted by {self.signalled}"
                if where is not None:
                    msg += f"; checkpoint in {where}; resume with: pwactl resume {where}"
                exc = Interrupted(msg)
                exc.run_dir = where
                raise exc from None

    def _result(self):
        problem, sc = self.problem, self.sc
        phases = []
        for ph in problem.phases:
            st = self.states[ph.name]
            handover = None
            nxt = ph.hands_over_to
            if nxt is not None and nxt in self.states:
                self.interruptible += 1
                T = sc.state_set(ph.target)
                pieces = self.states[nxt].all_pieces()
                holds = self._covered(T, nxt)
                wit = None
                if not holds:
                    w = uncovered_witness(T, pieces)
                    wit = None if w is None else sc.unscale_points(w)[0].tolist()
                handover = {"next": nxt, "holds": bool(holds), "witness": wit}
                self.interruptible -= 1
            layers = tuple(self._layer(ph.name, j) for j in range(len(st.layers)))
            phases.append(PhaseLayers(ph.name, layers, tuple(st.rows), st.stop_reason, handover))
        if self.rundir is not None:
            self.rundir.manifest["finished"] = True
            self.rundir.manifest["handover"] = {p.phase: p.handover for p in phases}
            self._write_manifest()
        return SynthesisResult(problem, tuple(phases))


class _signals:
    """SIGTERM/SIGINT set a flag (the run stops at the next poll, within seconds)."""

    def __init__(self, run):
        self.run = run
        self.old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self.old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        first = self.run.signalled is None
        self.run.signalled = signal.Signals(signum).name
        if first and (getattr(self.run.executor, "running", False) or self.run.interruptible > 0):
            # an in-process batch or a main-process check may run long: abandon it (its
            # results are not stored yet); otherwise the next poll (<= POLL_SECONDS) stops
            raise StopRequested

    def __exit__(self, *exc):
        for sig, h in self.old.items():
            signal.signal(sig, h)
        return False


def _settings(max_steps, max_regions, time_limit, checkpoint_every, out):
    return {"max_steps": max_steps, "max_regions": max_regions, "time_limit": time_limit,
            "checkpoint_every": checkpoint_every, "out": None if out is None else str(out)}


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
        Work to run on the same workers as each layer is completed (the law, see
        :class:`pwactl.law.region_law.LawDuringSynthesis`): an object with
        ``layer_done(problem, phase, j, layer, below) -> [(fn, payload)]`` (``layer`` and
        ``below`` are layers j and j-1 as tuples of :class:`Piece`) and
        ``collect(phase, result)`` for each ``fn(payload)``, and optionally ``preload``,
        modules the local workers import once, before they start.  Its batches start only
        when no batch of the synthesis waits; they are finished before this returns
        (and lost on an interruption).
    executor : optional
        An executor of :func:`pwactl.reach.executor.make_executor` to run the batches on
        (``workers`` and ``scheduler`` are then not used; the caller closes it).  Made
        before the problem is loaded, its worker processes start while that happens; its
        ``preload`` should name ``side_work.preload``.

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
    from pwactl import __version__

    settings = _settings(max_steps, max_regions, time_limit, checkpoint_every, out)
    sc = Scaling.from_problem(problem)
    rundir = None
    if run_dir is not None:
        rundir = RunDirectory.create(run_dir, problem, {
            "pwactl_version": __version__, "source": str(problem.source), "settings": settings,
            "scaling": sc.to_dict(), "phases": {}, "elapsed": 0.0, "partial": None,
            "phase_order": phase_order(problem), "finished": False})
    states = {ph.name: PhaseState(ph.name) for ph in problem.phases}
    return _run(problem, settings, rundir, sc, states, 0.0, {}, workers, scheduler, progress,
                side_work, executor)


def _run(problem, settings, rundir, sc, states, elapsed, partials, workers, scheduler, progress,
         side_work=None, executor=None):
    prog = progress if isinstance(progress, Progress) else Progress(bool(progress))
    own = executor is None
    if own:
        executor = make_executor(workers, scheduler, getattr(side_work, "preload", ()))
    killed = False
    try:
        blas = single_threaded_blas()
        prog.note(f"synthesis of {problem.name}: executor {executor.description}")
        try:
            return _Synthesis(problem, settings, rundir, executor, prog, sc, states, elapsed,
                              partials, side_work).run()
        finally:
            blas.restore_original_limits()
    except BaseException:
        killed = True
        raise
    finally:
        if own:
            executor.close(kill=killed)


def _partial_entries(rundir):
    """The manifest's partial steps by phase (a list; one dict in older run directories)."""
    entries = (rundir.manifest.get("partial") if rundir is not None else None) or []
    return {e["phase"]: e for e in ([entries] if isinstance(entries, dict) else entries)}


def resume(run_dir, *, workers=None, scheduler=None, progress=False, side_work=None,
           executor=None):
    """Continue the run in ``run_dir``; returns ``(SynthesisResult, manifest)``.

    Refuses (:class:`~pwactl.errors.CheckpointError`) a run directory whose
    spec copy or original spec changed, that another pwactl major version
    wrote, or whose files are damaged.  ``side_work`` and ``executor`` as for
    :func:`synthesize` (``side_work`` for the layers computed in this session).
    """
    from pwactl import __version__, load_spec

    rd = RunDirectory.open(run_dir, __version__)
    m = rd.manifest
    problem = load_spec(rd.spec_path)
    if m.get("source"):  # report the original spec path, not the run directory's copy
        problem = dataclasses.replace(problem, source=m["source"])
    sc = Scaling.from_dict(m["scaling"])
    states = {}
    for k, ph in enumerate(problem.phases):
        info = m["phases"].get(ph.name)
        st = PhaseState(ph.name)
        if info is not None:
            st.layers = [layer_from_arrays(rd.read_arrays(f"p{k}_layer{j:05d}.npz"))
                         for j in range(info["steps"] + 1)]
            st.rows = [row_from_dict(r) for r in info["diagnostics"]]
            st.done, st.stop_reason, st.elapsed = info["done"], info["stop_reason"], info["elapsed"]
        states[ph.name] = st
    partials = {}
    for name, p in _partial_entries(rd).items():
        r1, r2 = partial_from_arrays(rd.read_arrays(p["file"]))
        partials[name] = (int(p["step"]), r1, r2, float(p["seconds"]))
    result = _run(problem, m["settings"], rd, sc, states, float(m.get("elapsed", 0.0)), partials,
                  workers, scheduler, progress, side_work, executor)
    return result, rd.manifest
