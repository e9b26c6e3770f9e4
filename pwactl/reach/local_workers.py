"""One local worker process of :class:`~pwactl.reach.executor.ProcessExecutor`.

A worker ignores SIGINT/SIGTERM (the parent alone decides about stopping and
kills the workers it no longer needs), answers ``(fn, payload)`` messages on
its pipe with ``(ok, result or error)``, and exits within a second when its
parent died (``kill -9`` of the synthesis process).
"""

from __future__ import annotations

import os
import signal
import threading
import time
import traceback

__all__ = ["LocalWorker", "WorkerDied", "POLL_SECONDS", "single_threaded_blas"]

#: How often a waiting executor (or a starting worker) checks for a stop request [s].
POLL_SECONDS = 0.2


class WorkerDied(RuntimeError):
    """A local worker process ended without being asked to (crash, OOM killer, kill -9)."""


def single_threaded_blas():
    """Limit BLAS to one thread in this process (returns the limiter; a context manager).

    The matrices of a synthesis are small: OpenBLAS threads gain nothing there,
    and their spinning takes cores from the worker processes."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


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
    single_threaded_blas()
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


class LocalWorker:
    """A worker process and its pipe; :meth:`start` may run in another thread (a
    forkserver's first start waits for its preloaded imports), the worker's
    ``"ready"`` arrives on the pipe once it ignores SIGINT/SIGTERM."""

    def __init__(self, ctx):
        self.conn, self._child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(self._child, os.getpid()),
                                daemon=True, name="pwactl-worker")
        self.started = threading.Event()
        self.ready = False

    def start(self):
        try:
            self.proc.start()
        finally:
            self._child.close()
            self.started.set()

    @property
    def sentinel(self):
        """The process sentinel, or None while the process is not started."""
        if not self.started.is_set():
            return None
        try:
            return self.proc.sentinel
        except ValueError:  # start failed
            return None

    def check_ready(self):
        """Read the hello if it arrived; returns ``self.ready``. Raises WorkerDied when
        the process ended before saying it."""
        if not self.ready and self.conn.poll(0):
            try:
                msg = self.conn.recv()
            except (EOFError, OSError):
                raise WorkerDied(f"a pwactl worker process (pid {self.proc.pid}) did not "
                                 f"start") from None
            self.ready = msg == "ready"
        return self.ready

    def kill(self):
        self.started.wait()
        try:
            self.proc.kill()
        except (OSError, AttributeError, ValueError):
            pass

    def reap(self, timeout=None):
        self.started.wait()
        try:
            self.proc.join(timeout)
        except (AssertionError, ValueError):  # never started
            self.conn.close()
            return True
        if self.proc.exitcode is not None:
            self.conn.close()
            self.proc.close()
            return True
        return False
