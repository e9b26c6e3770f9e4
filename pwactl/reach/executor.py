"""Executors for the batches of a synthesis step: in-process, local processes, dask.

All three expose :meth:`map_unordered`, which yields ``(batch_index, result)``
as batches finish and polls ``should_stop`` at least every
``POLL_SECONDS``; when it returns true the remaining work is cancelled and
:class:`StopRequested` is raised, so a SIGTERM is honoured within seconds.
Results are keyed by batch index, so completion order never affects the
synthesis result.
"""

from __future__ import annotations

import math
import os
import signal

__all__ = ["StopRequested", "SerialExecutor", "ProcessExecutor", "DaskExecutor", "make_executor",
           "batches", "POLL_SECONDS", "MAX_BATCH"]

#: How often a waiting executor checks for a stop request [s].
POLL_SECONDS = 0.2
#: Largest number of tasks in one batch (bounds the work lost on a stop and the
#: granularity of time-based checkpoints).
MAX_BATCH = 16
#: Batches per worker aimed at in a round (load balance vs. per-batch overhead).
BATCHES_PER_WORKER = 4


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


class SerialExecutor:
    """Runs batches in this process, in order."""

    workers = 1
    description = "serial"
    #: True while a batch runs: a signal handler may then raise StopRequested at once.
    running = False

    def map_unordered(self, fn, payloads, should_stop):
        for i, p in enumerate(payloads):
            if should_stop():
                raise StopRequested
            self.running = True
            try:
                out = fn(p)
            finally:
                self.running = False
            yield i, out

    def close(self, kill=False):
        pass


def _watch_parent(pid):
    import time

    while True:
        time.sleep(1.0)
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            os._exit(0)  # the synthesis process died (kill -9): do not linger
        except PermissionError:  # pragma: no cover - pid reused by another user
            os._exit(0)


def _worker_init(parent_pid):
    # The parent handles SIGINT/SIGTERM and shuts the workers down itself; a worker whose
    # parent was killed outright exits within a second (watchdog thread).
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()


class ProcessExecutor:
    """A pool of local worker processes (forkserver start method)."""

    def __init__(self, workers):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self.workers = int(workers)
        self.description = f"{self.workers} local processes"
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["pwactl.reach.tasks"])
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx,
                                         initializer=_worker_init, initargs=(os.getpid(),))

    def map_unordered(self, fn, payloads, should_stop):
        from concurrent.futures import FIRST_COMPLETED, wait

        futures = {self._pool.submit(fn, p): i for i, p in enumerate(payloads)}
        pending = set(futures)
        try:
            while pending:
                if should_stop():
                    raise StopRequested
                done, pending = wait(pending, timeout=POLL_SECONDS, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=futures.get):
                    yield futures[fut], fut.result()
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise

    def close(self, kill=False):
        if kill:
            for proc in list(getattr(self._pool, "_processes", {}).values()):
                try:
                    proc.kill()
                except (OSError, AttributeError):
                    pass
        self._pool.shutdown(wait=not kill, cancel_futures=True)


class DaskExecutor:
    """Batches on a dask.distributed cluster given by its scheduler address
    (or an existing ``distributed.Client``)."""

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
            self._client.cancel(list(pending))
            raise
        finally:
            del futures

    def close(self, kill=False):
        if self._own:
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
