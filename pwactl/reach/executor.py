"""Executors for the batches of a synthesis: in-process, local processes, dask.

Each executor hands out a *task queue* (:meth:`queue`): ``submit(key, fn,
payload)`` adds a batch, ``next_done(should_stop)`` blocks until some batch
has finished and returns ``(key, result)``, polling ``should_stop`` at least
every ``POLL_SECONDS`` (when it returns true, :class:`StopRequested` is
raised and nothing is lost: the unfinished batches stay queued).  Batches may
be submitted while others run, so several phases of a synthesis keep the
workers busy together; ``discard(keys)`` withdraws batches no longer wanted.
Results are keyed, so completion order never affects the synthesis result.
:meth:`map_unordered` is the one-round form, yielding ``(batch_index, result)``.

Stopping is decided by the parent only (a SIGTERM/SIGINT or the time limit):

- local worker processes ignore SIGINT/SIGTERM (a Ctrl-C or a batch
  scheduler's SIGTERM to the whole process group does not break them); when a
  queue is left with batches running, the parent SIGKILLs their workers and
  reaps them (no waiting for running tasks, no pool shutdown that can block);
  a worker whose parent was killed outright exits within a second;
- an in-process batch is interrupted from an interval timer (``SIGALRM``,
  main thread only) that polls ``should_stop``;
- dask futures not finished are cancelled.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections import deque

from .local_workers import POLL_SECONDS, LocalWorker, WorkerDied

__all__ = ["StopRequested", "WorkerDied", "SerialExecutor", "ProcessExecutor", "DaskExecutor",
           "make_executor", "batches", "POLL_SECONDS", "MAX_BATCH"]

#: Modules the local workers' forkserver imports before it forks them, before a side
#: work's own (the law's warm-up): the synthesis' tasks and the parts of scipy they import
#: lazily, then BLAS limited to one thread (see :mod:`pwactl.reach.worker_preload`).
WORKER_PRELOAD = ("pwactl.reach.worker_preload",)

#: Largest number of tasks in one batch (bounds the granularity of time-based checkpoints).
MAX_BATCH = 16
#: Batches per worker aimed at in a round (load balance vs. per-batch overhead).
BATCHES_PER_WORKER = 4
#: While the workers start and this process runs a batch itself, how often it looks for a
#: worker that has become ready or finished a batch, to hand it the next one at once [s].
#: (Before, a ready worker waited for the rest of this process's batch: about 0.1 s each
#: in the powertrain run.)
START_POLL_SECONDS = 0.01
#: Seconds a worker gets to exit after the end-of-work message before it is killed.
EXIT_GRACE = 2.0


class StopRequested(Exception):
    """Raised by an executor when ``should_stop()`` became true while waiting."""


def batches(items, workers):
    """Split ``items`` into consecutive batches: about BATCHES_PER_WORKER per worker,
    at most MAX_BATCH tasks each."""
    items = list(items)
    if not items:
        return []
    size = max(1, min(MAX_BATCH, math.ceil(len(items) / (BATCHES_PER_WORKER * max(1, workers)))))
    return [items[i:i + size] for i in range(0, len(items), size)]


class _Queue:
    """What the three task queues share: the pending batches, FIFO, and the context
    manager that abandons whatever is left when the block is left by an exception."""

    def __init__(self):
        self.todo = deque()  # (key, fn, payload), not started
        self.low = deque()  # the same, started only when ``todo`` is empty

    def submit(self, key, fn, payload, low=False):
        """Queue ``fn(payload)``; its result comes back from :meth:`next_done` with ``key``.
        A ``low`` priority batch starts only when no other batch waits."""
        (self.low if low else self.todo).append((key, fn, payload))

    def discard(self, keys):
        """Withdraw the batches with these keys (running ones: their results are dropped)."""
        keys = set(keys)
        self.todo = deque(t for t in self.todo if t[0] not in keys)
        self.low = deque(t for t in self.low if t[0] not in keys)

    def _waiting(self):
        return len(self.todo) + len(self.low)

    def _pop(self):
        """The next batch to start, and a function that puts it back."""
        q = self.todo if self.todo else self.low
        return q.popleft(), q.appendleft

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.abort()
        return False


def map_unordered(executor, fn, payloads, should_stop):
    """Run one round of batches; yields ``(batch_index, result)`` as they finish."""
    with executor.queue() as q:
        for i, p in enumerate(payloads):
            q.submit(i, fn, p)
        while len(q):
            yield q.next_done(should_stop)


def _run_here(queue, should_stop, interval=POLL_SECONDS, on_tick=None):
    """Run the queue's first batch in this process (SIGALRM polling ``should_stop``
    every ``interval`` seconds, after calling ``on_tick()`` if given); on any exception
    the batch stays queued."""
    task, put_back = queue._pop()
    key, fn, p = task
    try:
        with _polling_timer(should_stop, interval, on_tick):
            queue.ex.running = True
            try:
                out = fn(p)
            finally:
                queue.ex.running = False
    except BaseException:
        put_back(task)
        raise
    return key, out


class _SerialQueue(_Queue):
    def __init__(self, executor):
        super().__init__()
        self.ex = executor

    def __len__(self):
        return self._waiting()

    def next_done(self, should_stop):
        if should_stop():
            raise StopRequested
        return _run_here(self, should_stop)

    def abort(self):
        self.todo.clear()
        self.low.clear()


class SerialExecutor:
    """Runs batches in this process, in submission order.

    While a batch runs in the main thread, an interval timer polls
    ``should_stop`` every POLL_SECONDS and raises :class:`StopRequested` inside
    the batch (its results are not stored), so neither a signal nor the time
    limit waits for a long batch.
    """

    workers = 1
    description = "serial"
    #: True while a batch runs: a signal handler may then raise StopRequested at once.
    running = False

    def queue(self):
        return _SerialQueue(self)

    def map_unordered(self, fn, payloads, should_stop):
        return map_unordered(self, fn, payloads, should_stop)

    def close(self, kill=False):
        pass


class _polling_timer:
    """SIGALRM every ``interval`` seconds calling ``on_tick()`` (if given), then
    ``should_stop`` (main thread only; else a no-op)."""

    def __init__(self, should_stop, interval=POLL_SECONDS, on_tick=None):
        self.should_stop = should_stop
        self.interval = interval
        self.on_tick = on_tick
        self.ticking = False
        self.active = threading.current_thread() is threading.main_thread() \
            and hasattr(signal, "setitimer")

    def _tick(self, signum, frame):
        if self.on_tick is not None and not self.ticking:
            self.ticking = True  # a tick during a slow on_tick (a pipe read) does not nest it
            try:
                self.on_tick()
            finally:
                self.ticking = False
        if self.should_stop():
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            raise StopRequested

    def __enter__(self):
        if self.active:
            self.old = signal.signal(signal.SIGALRM, self._tick)
            signal.setitimer(signal.ITIMER_REAL, self.interval, self.interval)
        return self

    def __exit__(self, *exc):
        if self.active:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self.old)
        return False


class _ProcessQueue(_Queue):
    def __init__(self, executor):
        super().__init__()
        self.ex = executor
        self.busy = {}  # conn -> deque of (worker, key) sent to it, in order (oldest runs)
        self.done = deque()  # (key, result) received, not yet returned
        self.dropped = set()  # keys of running batches whose results are not wanted
        self.failed = []  # errors met while this process ran a batch, raised by next_done

    def __len__(self):
        return self._waiting() + self._in_flight() - len(self.dropped) + len(self.done)

    def _in_flight(self):
        return sum(len(sent) for sent in self.busy.values())

    def discard(self, keys):
        keys = set(keys)
        super().discard(keys)
        self.done = deque(d for d in self.done if d[0] not in keys)
        self.dropped |= {k for sent in self.busy.values() for _, k in sent if k in keys}

    def submit(self, key, fn, payload, low=False):
        """Queue a batch; a normal one goes to an idle worker at once (not at the next
        :meth:`next_done`: this process may have other work before that).  Low ones wait
        for :meth:`next_done`, so that the normal batches submitted after them start
        first."""
        super().submit(key, fn, payload, low)
        if not low:
            self._dispatch()

    def _send(self, w):
        (key, fn, p), _ = self._pop()
        # recorded before sending: a stop during the send kills this worker too
        self.busy.setdefault(w.conn, deque()).append((w, key))
        w.conn.send((fn, p))

    def _dispatch(self):
        """Idle workers get the next batch; then, while no normal batch waits, a worker
        running one batch gets a low-priority one queued behind it on its pipe, so that it
        does not idle while this process is busy with a phase's own work (between two
        calls of :meth:`next_done`)."""
        ready = [w for w in self.ex._pool if w.ready]
        for w in ready:
            if not self._waiting():
                return
            if not self.busy.get(w.conn):
                self._send(w)
        for w in ready:
            if self.todo or not self.low:
                return
            if len(self.busy.get(w.conn, ())) == 1:
                self._send(w)

    def _hand_out_while_here(self):
        """While this process runs a batch (the workers starting; called from the interval
        timer): read the hellos and the results that arrived, and give the ready workers
        their next batches (a worker that died starting is left to :meth:`_check_starting`).

        Nothing is raised into the batch running here, where a task's own ``except`` could
        take a worker's error for its own: an error (a task's, a dead worker, a batch that
        does not pickle) is kept for :meth:`next_done` to raise, and the ticks stop."""
        if self.failed:
            return
        try:
            for w in self.ex._pool:
                if not w.ready and w.started.is_set():
                    try:
                        w.check_ready()
                    except WorkerDied:
                        pass
            for conn, sent in list(self.busy.items()):
                if sent and conn.poll(0):
                    self._receive(conn)
            self._dispatch()
        except Exception as exc:  # noqa: BLE001 - raised by next_done
            self.failed.append(exc)

    def _receive(self, conn):
        """Read the reply to the oldest batch sent on ``conn``; the worker gets its next
        batch before the result is used (kept in ``done``, or dropped if discarded)."""
        w, key = self.busy[conn][0]
        try:
            reply = conn.recv()
        except (EOFError, OSError):
            raise WorkerDied(f"a pwactl worker process (pid {w.proc.pid}) ended "
                             f"unexpectedly") from None
        self.busy[conn].popleft()
        self._dispatch()
        if key in self.dropped:
            self.dropped.discard(key)
            return
        if not reply[0]:
            raise reply[1]
        self.done.append((key, reply[1]))

    def _check_starting(self, should_stop):
        for w in self.ex._pool:
            if w.ready or not w.started.is_set():
                continue
            try:
                if w.check_ready() or (w.sentinel is not None and w.proc.exitcode is None):
                    continue
            except WorkerDied:
                pass
            if should_stop():  # e.g. a SIGTERM to the process group ended it while starting
                raise StopRequested
            raise WorkerDied(f"a pwactl worker process (pid {w.proc.pid}) did not start")

    def next_done(self, should_stop):
        from multiprocessing.connection import wait

        while not self.done:
            if self.failed:
                raise self.failed[0]
            if not (self._waiting() or self._in_flight() > len(self.dropped)):
                raise LookupError("next_done on an empty task queue")
            if should_stop():
                raise StopRequested
            self.ex._fill()
            self._check_starting(should_stop)
            self._dispatch()
            if self.todo and not self._in_flight() and not any(w.ready for w in self.ex._pool):
                # workers still starting: this process runs a batch; a worker that becomes
                # ready, or finishes a batch, meanwhile gets its next one at once
                self.done.append(_run_here(self, should_stop, START_POLL_SECONDS,
                                           self._hand_out_while_here))
                if self.failed:
                    raise self.failed[0]
                continue
            waitables, owner = [c for c, sent in self.busy.items() if sent], {}
            for w in self.ex._pool:
                sen = w.sentinel
                if sen is not None and (self.busy.get(w.conn) or not w.ready):
                    owner[sen] = w
                    waitables += [sen] if w.ready else [sen, w.conn]
            for obj in wait(waitables, timeout=POLL_SECONDS):
                if self.busy.get(obj):
                    self._receive(obj)
                elif obj in owner and self.busy.get(owner[obj].conn):
                    w = owner[obj]
                    raise WorkerDied(f"a pwactl worker process (pid {w.proc.pid}) ended "
                                     f"unexpectedly (exit code {w.proc.exitcode})")
        return self.done.popleft()

    def abort(self):
        # abandoned batches: kill their workers at once (never wait for a running task)
        self.ex._discard([sent[0][0] for sent in self.busy.values() if sent])
        self.busy.clear()
        self.dropped.clear()
        self.failed.clear()
        self.todo.clear()
        self.low.clear()
        self.done.clear()


class ProcessExecutor:
    """Local worker processes (forkserver start method), one pipe each.

    Not a ``concurrent.futures`` pool: its shutdown waits for running tasks
    and, after a worker was killed, could block on its internal queues. Here
    the parent sends a batch to an idle worker (and, while no normal batch
    waits, one low-priority batch behind a running one), waits on the pipes and
    the process sentinels with a timeout, and on a stop kills the busy workers.
    """

    #: True while a batch runs in this process (while the workers start)
    running = False

    def __init__(self, workers, preload=()):
        import multiprocessing as mp

        self.workers = int(workers)
        self.description = f"{self.workers} local processes"
        self._ctx = mp.get_context("forkserver")
        # imported once by the forkserver (when this process starts it), inherited by
        # every worker forked from it
        self._ctx.set_forkserver_preload([*WORKER_PRELOAD, *preload])
        # launched here, not by the first worker start in the background thread: that thread
        # waits for the interpreter lock while this one imports (~0.1 s later in `pwactl synth`)
        from multiprocessing import forkserver

        from .forked_forkserver import start as start_forked

        if not start_forked():  # a fork of this process when that is safe, else a fresh one
            forkserver.ensure_running()
        self._pool = []
        self._starter = None
        self._closed = False
        self._fill()

    def _fill(self):
        """Top the pool up to ``workers``; the new processes start in a background thread
        (the first start of the forkserver waits for its imports), and until one of them
        is ready the queue runs batches in this process."""
        self._pool = [w for w in self._pool if w.proc is not None]
        new = [LocalWorker(self._ctx) for _ in range(self.workers - len(self._pool))]
        if not new:
            return
        self._pool.extend(new)
        previous = self._starter

        def start():
            if previous is not None:
                previous.join()
            for w in new:
                w.start()

        self._starter = threading.Thread(target=start, name="pwactl-worker-start", daemon=True)
        self._starter.start()

    def wait_ready(self, timeout=60.0):
        """Block until every worker has started and ignores SIGINT/SIGTERM."""
        t_end = time.monotonic() + timeout
        for w in self._pool:
            w.started.wait(max(0.0, t_end - time.monotonic()))
            while not w.check_ready():
                if w.proc.exitcode is not None or time.monotonic() > t_end:
                    self._discard([w])
                    raise WorkerDied("a pwactl worker process did not start")
                w.conn.poll(POLL_SECONDS)

    def pids(self):
        """Process ids of the live workers, once they are ready (for tests and diagnostics)."""
        self.wait_ready()
        return [w.proc.pid for w in self._pool]

    def _discard(self, workers):
        for w in workers:
            w.kill()
        for w in workers:
            w.reap()
            w.proc = None
        self._pool = [w for w in self._pool if w.proc is not None]

    def queue(self):
        """A task queue on these workers (one queue at a time)."""
        if self._closed:
            raise RuntimeError("executor is closed")
        return _ProcessQueue(self)

    def map_unordered(self, fn, payloads, should_stop):
        return map_unordered(self, fn, payloads, should_stop)

    def close(self, kill=False):
        """End the workers: idle ones are told to exit, any still running is killed."""
        if self._closed:
            return
        self._closed = True
        if self._starter is not None:
            self._starter.join()
        if not kill:
            for w in self._pool:
                try:
                    w.conn.send(None)
                except (OSError, ValueError):
                    pass
            t_end = time.monotonic() + EXIT_GRACE
            for w in self._pool:
                w.proc.join(max(0.0, t_end - time.monotonic()))
        self._discard(list(self._pool))


class _DaskQueue(_Queue):
    """Batches go to the cluster at once (low ones with a lower dask priority); ``todo``
    and ``low`` stay empty."""

    def __init__(self, client):
        super().__init__()
        self.client = client
        self.pending = {}  # future -> (submission number, key)
        self.count = 0

    def __len__(self):
        return len(self.pending)

    def submit(self, key, fn, payload, low=False):
        fut = self.client.submit(fn, payload, pure=False, priority=-1 if low else 0)
        self.pending[fut] = (self.count, key)
        self.count += 1

    def discard(self, keys):
        keys = set(keys)
        self._cancel([f for f, (_, k) in self.pending.items() if k in keys])

    def _cancel(self, futures):
        for f in futures:
            self.pending.pop(f, None)
        try:
            self.client.cancel(futures, asynchronous=False)
        except Exception:  # noqa: BLE001 - a lost scheduler must not mask the stop
            pass

    def next_done(self, should_stop):
        from distributed import wait

        if not self.pending:
            raise LookupError("next_done on an empty task queue")
        while True:
            if should_stop():
                raise StopRequested
            try:
                res = wait(list(self.pending), timeout=POLL_SECONDS, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            if res.done:
                fut = min(res.done, key=lambda f: self.pending[f][0])
                key = self.pending.pop(fut)[1]
                return key, fut.result()

    def abort(self):
        if self.pending:
            self._cancel(list(self.pending))


class DaskExecutor:
    """Batches on a dask.distributed cluster given by its scheduler address
    (or an existing ``distributed.Client``).  On a stop the unfinished futures are
    cancelled (a batch already running in a dask worker thread finishes there and
    its result is discarded)."""

    def __init__(self, scheduler):
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise RuntimeError("--scheduler needs dask.distributed: pip install 'pwactl[dist]'") \
                from exc
        if isinstance(scheduler, Client):
            self._client, self._own = scheduler, False
        else:
            self._client, self._own = Client(scheduler), True
        info = self._client.scheduler_info()
        self.workers = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))
        self.description = f"dask at {self._client.scheduler.address} ({self.workers} threads)"

    def queue(self):
        return _DaskQueue(self._client)

    def map_unordered(self, fn, payloads, should_stop):
        return map_unordered(self, fn, payloads, should_stop)

    def close(self, kill=False):
        if self._own:
            if kill:
                self._client.close(timeout=5)
            else:
                self._client.close()


def make_executor(workers=None, scheduler=None, preload=()):
    """The executor for ``--workers N`` / ``--scheduler ADDRESS`` (scheduler wins).

    ``workers=None`` means ``os.cpu_count()``; one worker runs in-process.
    ``preload``: modules the local workers' forkserver imports before it forks them
    (effective for the first local executor of a process, which starts the forkserver).
    """
    if scheduler is not None:
        return DaskExecutor(scheduler)
    if workers is None:
        workers = os.cpu_count() or 1
    if int(workers) < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    return SerialExecutor() if int(workers) == 1 else ProcessExecutor(int(workers), preload)
