"""Where batches of work run: in this process, on local worker processes (loky), or on dask.

A :class:`TaskQueue` takes keyed batches, ``submit(key, fn, payload)``, and returns
``(key, fn(payload))`` from ``next_done(should_stop)`` as they finish.  Results are keyed,
so the order in which batches finish never changes what the caller computes.  Stopping is
the caller's decision: ``next_done`` polls ``should_stop`` and raises
:class:`StopRequested`; nothing is ever raised into running code.  Leaving a queue's
``with`` block by an exception abandons its batches, killing local workers still running
one (they are replaced on the next use).
"""

from __future__ import annotations

import json
import logging
import math
import os
import queue
import signal
import threading
import time
from collections import deque
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool

from pwactl.errors import ClusterError, Interrupted, WorkerDied

__all__ = ["StopRequested", "ClusterLost", "stop_reason", "StopFlag", "TaskQueue", "Executor", "InProcess", "LocalProcesses", "DaskCluster",
           "make_executor", "batches", "POLL_SECONDS"]

#: How often a wait looks at ``should_stop`` [s].
POLL_SECONDS = 0.2
#: Largest number of tasks in one batch (bounds the granularity of time-based checkpoints).
MAX_BATCH = 16
#: Batches per worker aimed at in a round (load balance against per-batch overhead).
BATCHES_PER_WORKER = 4
#: How often a local worker checks that its parent is alive [s].
PARENT_CHECK_SECONDS = 0.5
#: How long a scheduler file may take to appear, and then a first dask worker to connect
#: (a job script starts the scheduler and its workers just before pwactl) [s].
SCHEDULER_FILE_WAIT = 120.0
#: After the first worker, seconds without another one connecting before the run starts
#: (workers of one ``srun`` connect within a second or so; the batch size counts them).
WORKERS_SETTLE = 2.0


class StopRequested(Exception):
    """Raised by :meth:`TaskQueue.next_done` when ``should_stop()`` became true."""


class ClusterLost(StopRequested):
    """The dask cluster went away under a run (its scheduler closed, or no worker was left
    for :data:`SCHEDULER_FILE_WAIT` seconds): the run stops as on a signal, with a valid
    checkpoint and exit 75, so a batch job requeues and a new cluster continues it.
    ``reason`` says what happened."""

    def __init__(self, reason):
        reason = " ".join(str(reason).split())  # dask's messages span lines: one line
        super().__init__(reason)
        self.reason = reason


def stop_reason(flag, exc):
    """What stopped a run: the signal's name, else the lost cluster's reason."""
    return flag.signalled or getattr(exc, "reason", None) or "a stop request"


def _signalled():
    """The signal the outermost :class:`StopFlag` caught, or None (no flag, no signal)."""
    flag = StopFlag._outermost
    return None if flag is None else flag.signalled


_STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class StopFlag:
    """While the block runs, SIGTERM and SIGINT only set :attr:`signalled` (the signal's
    name), which the running code polls.  Blocks nest: an inner one shares the outermost
    flag, so a signal that came before it (say while a command loaded its spec) is seen by
    the synthesis, and one that comes after it (while the command exits 75) kills nothing.
    In a thread other than the main one it is never set (Python delivers signals there)."""

    _outermost = None

    def __init__(self):
        self.signalled = None
        self._old = {}
        self._shared = None

    def _handler(self, signum, frame):
        self.signalled = signal.Signals(signum).name

    def __enter__(self):
        if StopFlag._outermost is not None:
            self._shared = StopFlag._outermost
            return self._shared
        if threading.current_thread() is threading.main_thread():
            for sig in _STOP_SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
            StopFlag._outermost = self
        return self

    def __exit__(self, *exc):
        if self._shared is None and StopFlag._outermost is self:
            StopFlag._outermost = None
            for sig, handler in self._old.items():
                signal.signal(sig, handler)
        return False


def batches(items, workers):
    """Split ``items`` into consecutive batches: about BATCHES_PER_WORKER per worker,
    at most MAX_BATCH tasks each."""
    items = list(items)
    if not items:
        return []
    size = max(1, min(MAX_BATCH, math.ceil(len(items) / (BATCHES_PER_WORKER * max(1, workers)))))
    return [items[i:i + size] for i in range(0, len(items), size)]


class TaskQueue:
    """Keyed batches on an executor.  A ``low`` batch starts only when no other waits.

    The pool is given at most two batches per worker at a time (one running, one ready
    behind it, so that a worker does not wait for this process) and low ones only into
    idle slots, so a batch submitted later is not stuck behind a row of low ones.
    """

    def __init__(self, executor):
        self._ex = executor
        self._waiting, self._low = deque(), deque()  # (key, fn, payload), not handed out
        self._running = {}  # future -> key
        self._finished = queue.SimpleQueue()  # futures, put by their done-callbacks

    def __len__(self):
        return len(self._waiting) + len(self._low) + len(self._running)

    def submit(self, key, fn, payload, low=False):
        (self._low if low else self._waiting).append((key, fn, payload))
        self._hand_out()

    def discard(self, keys):
        """Withdraw the batches with these keys (a running one's result is dropped)."""
        keys = set(keys)
        self._waiting = deque(t for t in self._waiting if t[0] not in keys)
        self._low = deque(t for t in self._low if t[0] not in keys)
        for fut in [f for f, k in self._running.items() if k in keys]:
            del self._running[fut]  # it runs on, unused (abandon() kills or cancels)
        self._hand_out()  # low batches held back behind the withdrawn ones

    def _hand_out(self):
        ex = self._ex
        if ex.in_process:
            return
        while self._waiting and len(self._running) < 2 * ex.workers \
                or self._low and not self._waiting and len(self._running) < ex.workers:
            low = not self._waiting
            key, fn, payload = (self._low if low else self._waiting).popleft()
            fut = ex.start(fn, payload, low)
            self._running[fut] = key
            fut.add_done_callback(self._finished.put)

    def next_done(self, should_stop):
        """Block until a batch has finished; ``(key, result)``.  A batch's exception is
        raised here.  Raises :class:`StopRequested` when ``should_stop()`` turns true."""
        while True:
            if should_stop():
                raise StopRequested
            if self._ex.in_process:
                if not (self._waiting or self._low):
                    raise LookupError("next_done on an empty task queue")
                key, fn, payload = (self._waiting or self._low).popleft()
                return key, fn(payload)
            if not self._running:
                self._hand_out()
                if not self._running:
                    raise LookupError("next_done on an empty task queue")
            try:
                fut = self._finished.get(timeout=POLL_SECONDS)
            except queue.Empty:
                self._ex.check_alive()
                continue
            key = self._running.pop(fut, None)
            if key is None:
                continue  # discarded
            try:
                out = self._ex.result(fut)
            except (WorkerDied, ClusterLost):
                if _stop_follows(should_stop):
                    raise StopRequested from None  # the same signal reached the workers
                raise
            self._hand_out()
            return key, out

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None and self._running:
            self._ex.abandon(list(self._running))
        self._waiting.clear()
        self._low.clear()
        self._running.clear()
        return False


def _stop_follows(should_stop, wait=1.0):
    """Does ``should_stop()`` turn true within ``wait`` seconds?  A worker that died while
    starting, before it could ignore SIGTERM, was most often hit by the SIGTERM a batch
    system sends every process of the job; this process's handler may run a moment later."""
    end = time.monotonic() + wait
    while not should_stop() and time.monotonic() < end:
        time.sleep(0.05)
    return should_stop()


class Executor:
    """What every executor has: ``workers``, ``description``, ``queue()``, ``close()``."""

    workers, in_process, description = 1, False, ""

    def queue(self):
        return TaskQueue(self)

    def check_alive(self):
        """Called while a queue waits: raises :class:`ClusterLost` when the executor can no
        longer finish its batches."""

    def close(self, kill=False):
        pass


class InProcess(Executor):
    """Runs batches in this process, one per :meth:`TaskQueue.next_done`."""

    in_process, description = True, "in-process"


def _worker_start(parent_pid):
    """Initializer of a local worker: the parent alone decides when to stop (a Ctrl-C or a
    batch system's SIGTERM to the process group must not break a batch), one BLAS thread,
    and exit when the parent is gone (killed outright, nothing else would end us)."""
    for sig in _STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(PARENT_CHECK_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="pwactl-parent-watch", daemon=True).start()


class LocalProcesses(Executor):
    """A pool of local worker processes (loky: fresh interpreters, crash detection)."""

    def __init__(self, workers):
        self.workers = int(workers)
        self.description = f"{self.workers} local processes"
        self._pool = None
        self._start_pool()

    def _start_pool(self):
        from loky import ProcessPoolExecutor

        # each worker runs one BLAS thread; set before numpy loads there
        env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        self._pool = ProcessPoolExecutor(self.workers, initializer=_worker_start,
                                         initargs=(os.getpid(),), env=env)
        self._pool.submit(os.getpid)  # start the processes now, while the caller goes on

    def queue(self):
        if self._pool is None:
            self._start_pool()
        return TaskQueue(self)

    def start(self, fn, payload, low):
        try:
            return self._pool.submit(fn, payload)
        except BrokenProcessPool as exc:  # a worker died: the batch's result says so
            fut = Future()
            fut.set_exception(exc)
            return fut

    def result(self, fut):
        try:
            return fut.result()
        except BrokenProcessPool as exc:
            self.abandon([])
            raise WorkerDied(f"a pwactl worker process ended unexpectedly ({exc})") from None

    def abandon(self, futures):
        """Batches still running are not wanted: kill the workers (never wait for a task)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, kill_workers=True)
            self._pool = None

    def close(self, kill=False):
        if self._pool is not None:
            self._pool.shutdown(wait=not kill, kill_workers=kill)
            self._pool = None


class DaskCluster(Executor):
    """Batches on a dask.distributed cluster: a scheduler address, a scheduler file
    (``scheduler_file``), or an existing ``distributed.Client``.  On a stop the unfinished
    futures are cancelled (a batch running in a dask worker finishes there, unused)."""

    def __init__(self, scheduler=None, scheduler_file=None):
        self._checked = 0.0  # when check_alive last asked the scheduler (monotonic s)
        self._no_worker_since = None  # since when it has seen no worker
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise RuntimeError("dask needs dask.distributed: pip install 'pwactl[dist]'") \
                from exc
        # distributed logs a lost connection with tracebacks; pwactl reports it in one line
        # (ClusterLost, exit 75)
        logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
        if isinstance(scheduler, Client):
            self._client, self._own = scheduler, False
        elif scheduler_file is not None:
            self._client, self._own = _client_from_file(Client, str(scheduler_file)), True
        else:
            try:
                self._client, self._own = Client(scheduler), True
            except (ValueError, TypeError) as exc:  # distributed's parse of the address
                raise ClusterError(f"--scheduler {scheduler!r}: not a scheduler address "
                                   f"({exc}); expected e.g. tcp://HOST:8786") from None
            except OSError as exc:  # refused, unreachable, timed out
                raise ClusterError(f"--scheduler {scheduler!r}: the scheduler does not answer "
                                   f"({exc})") from None
        info = self._client.scheduler_info()
        self.workers = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))
        self.description = f"dask at {self._client.scheduler.address} ({self.workers} threads)"

    def start(self, fn, payload, low):
        return self._client.submit(fn, payload, pure=False, priority=-1 if low else 0)

    def result(self, fut):
        from concurrent.futures import CancelledError

        try:
            return fut.result()
        except CancelledError as exc:  # pwactl cancels only futures it no longer waits for
            raise ClusterLost(f"the dask scheduler was lost ({exc})") from None

    def check_alive(self):
        """No worker for :data:`SCHEDULER_FILE_WAIT` seconds, or a scheduler that stopped
        answering: :class:`ClusterLost` (dask itself would wait forever)."""
        now = time.monotonic()
        if now - self._checked < 1.0:
            return
        self._checked = now
        if not _connected(self._client):  # a reconnecting client would block on the call
            raise ClusterLost("the dask scheduler was lost (its connection closed)")
        try:
            # one worker listed is enough to know there is one (a cheap call on big clusters)
            workers = len(self._client.scheduler_info(n_workers=1).get("workers", {}))
        except Exception as exc:  # noqa: BLE001 - closed comm, timeout: the scheduler is gone
            raise ClusterLost(f"the dask scheduler does not answer ({exc})") from None
        if workers:
            self._no_worker_since = None
            return
        if self._no_worker_since is None:
            self._no_worker_since = now
        if now - self._no_worker_since > SCHEDULER_FILE_WAIT:
            raise ClusterLost(f"no dask worker for {SCHEDULER_FILE_WAIT:.0f} s")

    def abandon(self, futures):
        try:
            self._client.cancel(futures, asynchronous=False)
        except Exception:  # noqa: BLE001 - a lost scheduler must not mask the stop
            pass

    def close(self, kill=False):
        if self._own:
            self._client.close(**({"timeout": 5} if kill else {}))


def _connected(client):
    """Whether ``client`` still holds its connection to the scheduler (distributed drops the
    comm at once when the scheduler goes, and keeps answering from cached state)."""
    comm = getattr(getattr(client, "scheduler_comm", None), "comm", None)
    return client.status in ("running", "newly-created") and comm is not None \
        and not comm.closed()


def _client_from_file(Client, path):
    """A client of the scheduler a scheduler file names, once the file is complete and a
    worker has connected (dask itself would wait for the file forever)."""

    seen = {"file": False}

    def names_a_scheduler():
        try:
            with open(path) as fh:
                seen["file"] = True
                return "address" in json.load(fh)
        except (OSError, ValueError, TypeError):
            return False

    def stop_if_signalled(client=None):
        # a preemption while waiting: exit 75 at once (nothing computed, the job requeues)
        if _signalled() is not None:
            if client is not None:
                client.close(timeout=5)
            raise Interrupted(f"interrupted by {_signalled()} while waiting for the dask "
                              f"scheduler of {path}; nothing was computed")

    deadline = time.monotonic() + SCHEDULER_FILE_WAIT
    while not names_a_scheduler():
        stop_if_signalled()
        if time.monotonic() > deadline:
            if seen["file"]:
                raise ClusterError(f"{path}: not a dask scheduler file (no JSON with an "
                                   f"'address' after {SCHEDULER_FILE_WAIT:.0f} s)")
            raise ClusterError(f"{path}: no dask scheduler file after {SCHEDULER_FILE_WAIT:.0f} "
                               f"s (start `dask scheduler --scheduler-file {path}` first)")
        time.sleep(0.1)
    try:
        client = Client(scheduler_file=path, timeout=max(1.0, deadline - time.monotonic()))
    except (ValueError, TypeError) as exc:  # distributed's parse of the file's address
        raise ClusterError(f"{path}: its address is not a scheduler address "
                           f"({' '.join(str(exc).split())})") from None
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"{path}: the scheduler it names does not answer "
                           f"({' '.join(str(exc).split())})") from None
    while True:
        stop_if_signalled(client)
        if not _connected(client):  # before asking: a reconnecting client blocks on it
            # the scheduler went away before any worker came: a lost cluster (exit 75, the
            # job requeues), not a missing worker
            client.close(timeout=5)
            raise Interrupted(f"the dask scheduler of {path} was lost while waiting for a "
                              "worker; nothing was computed")
        if client.scheduler_info().get("workers"):
            break
        if time.monotonic() > deadline:
            client.close()
            raise ClusterError(f"{path}: no dask worker connected to the scheduler within "
                               f"{SCHEDULER_FILE_WAIT:.0f} s")
        time.sleep(0.2)
    count, since = 0, time.monotonic()
    while time.monotonic() - since < WORKERS_SETTLE and time.monotonic() < deadline:
        now = len(client.scheduler_info().get("workers", {}))
        if now != count:
            count, since = now, time.monotonic()
        time.sleep(0.2)
    return client


def make_executor(workers=None, scheduler=None, scheduler_file=None):
    """The executor for ``--workers N`` / ``--scheduler ADDRESS`` / ``--scheduler-file``
    (a scheduler wins).  ``workers=None`` means ``os.cpu_count()``; one runs in-process."""
    if scheduler is not None and scheduler_file is not None:
        raise ClusterError("give --scheduler or --scheduler-file, not both")
    if scheduler is not None or scheduler_file is not None:
        return DaskCluster(scheduler, scheduler_file)
    if workers is None:
        workers = os.cpu_count() or 1
    if int(workers) < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    return InProcess() if int(workers) == 1 else LocalProcesses(int(workers))
