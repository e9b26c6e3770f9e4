"""Executors for the batches of a synthesis step: in-process, local processes, dask.

All three expose :meth:`map_unordered`, which yields ``(batch_index, result)``
as batches finish and polls ``should_stop`` at least every
``POLL_SECONDS``; when it returns true the remaining work is abandoned and
:class:`StopRequested` is raised.  Results are keyed by batch index, so
completion order never affects the synthesis result.

Stopping is decided by the parent only (a SIGTERM/SIGINT or the time limit):

- local worker processes ignore SIGINT/SIGTERM (a Ctrl-C or a batch
  scheduler's SIGTERM to the whole process group does not break them); on a
  stop the parent SIGKILLs the workers still running abandoned batches and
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
import traceback
from collections import deque

__all__ = ["StopRequested", "WorkerDied", "SerialExecutor", "ProcessExecutor", "DaskExecutor",
           "make_executor", "batches", "POLL_SECONDS", "MAX_BATCH"]

#: How often a waiting executor checks for a stop request [s].
POLL_SECONDS = 0.2
#: Largest number of tasks in one batch (bounds the granularity of time-based checkpoints).
MAX_BATCH = 16
#: Batches per worker aimed at in a round (load balance vs. per-batch overhead).
BATCHES_PER_WORKER = 4
#: Seconds a worker gets to exit after the end-of-work message before it is killed.
EXIT_GRACE = 2.0


class StopRequested(Exception):
    """Raised by an executor when ``should_stop()`` became true while waiting."""


class WorkerDied(RuntimeError):
    """A local worker process ended without being asked to (crash, OOM killer, kill -9)."""


def batches(items, workers):
    """Split ``items`` into consecutive batches: about BATCHES_PER_WORKER per worker,
    at most MAX_BATCH tasks each."""
    items = list(items)
    if not items:
        return []
    size = max(1, min(MAX_BATCH, math.ceil(len(items) / (BATCHES_PER_WORKER * max(1, workers)))))
    return [items[i:i + size] for i in range(0, len(items), size)]


class SerialExecutor:
    """Runs batches in this process, in order.

    While a batch runs in the main thread, an interval timer polls
    ``should_stop`` every POLL_SECONDS and raises :class:`StopRequested` inside
    the batch (its results are not stored), so neither a signal nor the time
    limit waits for a long batch.
    """

    workers = 1
    description = "serial"
    #: True while a batch runs: a signal handler may then raise StopRequested at once.
    running = False

    def map_unordered(self, fn, payloads, should_stop):
        for i, p in enumerate(payloads):
            if should_stop():
                raise StopRequested
            with _polling_timer(should_stop):
                self.running = True
                try:
                    out = fn(p)
                finally:
                    self.running = False
            yield i, out

    def close(self, kill=False):
        pass


class _polling_timer:
    """SIGALRM every POLL_SECONDS calling ``should_stop`` (main thread only; else a no-op)."""

    def __init__(self, should_stop):
        self.should_stop = should_stop
        self.active = threading.current_thread() is threading.main_thread() \
            and hasattr(signal, "setitimer")

    def _tick(self, signum, frame):
        if self.should_stop():
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            raise StopRequested

    def __enter__(self):
        if self.active:
            self.old = signal.signal(signal.SIGALRM, self._tick)
            signal.setitimer(signal.ITIMER_REAL, POLL_SECONDS, POLL_SECONDS)
        return self

    def __exit__(self, *exc):
        if self.active:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self.old)
        return False


def _watch_parent(pid):
    while True:
        time.sleep(1.0)
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            os._exit(0)  # the synthesis process died (kill -9): do not linger
        except PermissionError:  # pragma: no cover - pid reused by another user
            os._exit(0)


def _worker_main(conn, parent_pid):
    """Loop of a local worker: receive ``(fn, payload)``, send ``(ok, result or error)``."""
    # The parent alone decides about stopping (it kills the workers it no longer needs).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    conn.send("ready")
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, payload = msg
        try:
            reply = (True, fn(payload))
        except BaseException as exc:  # noqa: BLE001 - re-raised in the parent
            reply = (False, exc, traceback.format_exc())
        try:
            conn.send(reply)
        except (OSError, EOFError):
            return
        except Exception:  # an unpicklable exception: send its text
            conn.send((False, RuntimeError(reply[2] if len(reply) > 2 else "worker error"), ""))


class _Worker:
    def __init__(self, ctx):
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True,
                                name="pwactl-worker")
        self.proc.start()
        child.close()

    def wait_ready(self, timeout=60.0):
        """Wait for the worker's hello (sent once it ignores SIGINT/SIGTERM)."""
        from multiprocessing.connection import wait

        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if self.conn.poll(POLL_SECONDS):
                try:
                    if self.conn.recv() == "ready":
                        return
                except (EOFError, OSError):
                    break
            if wait([self.proc.sentinel], 0):
                break
        self.kill()
        raise WorkerDied(f"a pwactl worker process (pid {self.proc.pid}) did not start")

    def kill(self):
        try:
            self.proc.kill()
        except (OSError, AttributeError, ValueError):
            pass

    def reap(self, timeout=None):
        self.proc.join(timeout)
        if self.proc.exitcode is not None:
            self.conn.close()
            self.proc.close()
            return True
        return False


class ProcessExecutor:
    """Local worker processes (forkserver start method), one pipe each.

    Not a ``concurrent.futures`` pool: its shutdown waits for running tasks
    and, after a worker was killed, could block on its internal queues. Here
    the parent sends a batch to an idle worker, waits on the pipes and the
    process sentinels with a timeout, and on a stop kills the busy workers.
    """

    def __init__(self, workers):
        import multiprocessing as mp

        self.workers = int(workers)
        self.description = f"{self.workers} local processes"
        self._ctx = mp.get_context("forkserver")
        self._ctx.set_forkserver_preload(["pwactl.reach.tasks"])
        self._pool = []
        self._closed = False
        self._fill()

    def _fill(self):
        self._pool = [w for w in self._pool if w.proc is not None]
        new = [_Worker(self._ctx) for _ in range(self.workers - len(self._pool))]
        self._pool.extend(new)
        for w in new:  # until then a signal to the process group could still end it
            w.wait_ready()

    def pids(self):
        """Process ids of the live workers (for tests and diagnostics)."""
        return [w.proc.pid for w in self._pool]

    def _discard(self, workers):
        for w in workers:
            w.kill()
        for w in workers:
            w.reap()
            w.proc = None
        self._pool = [w for w in self._pool if w.proc is not None]

    def map_unordered(self, fn, payloads, should_stop):
        from multiprocessing.connection import wait

        if self._closed:
            raise RuntimeError("executor is closed")
        self._fill()
        todo = deque(enumerate(payloads))
        idle = list(self._pool)
        busy = {}  # conn -> (worker, batch index)
        try:
            while todo or busy:
                if should_stop():
                    raise StopRequested
                while idle and todo:
                    w = idle.pop()
                    i, p = todo.popleft()
                    busy[w.conn] = (w, i)  # before sending: a stop during send kills it too
                    w.conn.send((fn, p))
                sentinels = {w.proc.sentinel: w for w, _ in busy.values()}
                ready = wait(list(busy) + list(sentinels), timeout=POLL_SECONDS)
                for obj in sorted(ready, key=lambda o: busy[o][1] if o in busy else -1):
                    if obj in busy:
                        w, i = busy[obj]
                        try:
                            reply = obj.recv()
                        except (EOFError, OSError):
                            raise WorkerDied(f"a pwactl worker process (pid {w.proc.pid}) ended "
                                             f"unexpectedly") from None
                        del busy[obj]
                        idle.append(w)
                        if not reply[0]:
                            raise reply[1]
                        yield i, reply[1]
                    elif obj in sentinels and sentinels[obj].conn in busy:
                        w = sentinels[obj]
                        raise WorkerDied(f"a pwactl worker process (pid {w.proc.pid}) ended "
                                         f"unexpectedly (exit code {w.proc.exitcode})")
        except BaseException:
            # abandoned batches: kill their workers at once (never wait for a running task)
            self._discard([w for w, _ in busy.values()])
            raise

    def close(self, kill=False):
        """End the workers: idle ones are told to exit, any still running is killed."""
        if self._closed:
            return
        self._closed = True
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

    def map_unordered(self, fn, payloads, should_stop):
        from distributed import wait

        futures = self._client.map(fn, payloads, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        pending = set(futures)
        try:
            while pending:
                if should_stop():
                    raise StopRequested
                try:
                    res = wait(list(pending), timeout=POLL_SECONDS, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    continue
                for fut in sorted(res.done, key=lambda f: index[f.key]):
                    pending.discard(fut)
                    yield index[fut.key], fut.result()
        except BaseException:
            try:
                self._client.cancel(list(pending), asynchronous=False)
            except Exception:  # noqa: BLE001 - a lost scheduler must not mask the stop
                pass
            raise
        finally:
            del futures

    def close(self, kill=False):
        if self._own:
            if kill:
                self._client.close(timeout=5)
            else:
                self._client.close()


def make_executor(workers=None, scheduler=None):
    """The executor for ``--workers N`` / ``--scheduler ADDRESS`` (scheduler wins).

    ``workers=None`` means ``os.cpu_count()``; one worker runs in-process.
    """
    if scheduler is not None:
        return DaskExecutor(scheduler)
    if workers is None:
        workers = os.cpu_count() or 1
    if int(workers) < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    return SerialExecutor() if int(workers) == 1 else ProcessExecutor(int(workers))
