"""multiprocessing's forkserver, started by forking this process when that is safe.

The stock forkserver is a fresh interpreter: it imports numpy, scipy and
pwactl again (about 0.5 s of CPU in a powertrain run whose process has
imported them already), and only then the preloads this process lacks (the
law's numba kernels).  Forked from this process it starts with what is
imported here and pays only for the rest; everything after the start is
multiprocessing's own (its workers, sentinels, exit codes).

Forking is safe only in a process with one thread (a lock another thread
holds at the fork stays held in the child for ever; ``pwactl synth`` once
deadlocked that way).  :func:`start` therefore forks only when this process
has exactly one thread, on Linux, on a Python whose forkserver has the
layout used here (checked when it runs: the signature of
``multiprocessing.forkserver.main`` and the attributes set; 3.11's, and
not 3.14's, which adds an authentication key).  Otherwise
it does nothing and multiprocessing starts its own forkserver as before.
``pwactl synth`` and ``pwactl resume`` are single-threaded (one OpenBLAS
thread); a notebook kernel, which runs threads, gets the stock forkserver.

The child closes every descriptor but the forkserver's two and the standard
streams (a file this process has open, an HDF5 file with its lock, stays
this process's alone), freezes the garbage collector (an object inherited
from here is never finalized there: it might close a descriptor number now
used by something else), puts back the default action of every signal this
process handles in Python (a SIGTERM handler of this process must not run
there), and leaves with ``os._exit`` (never running this process's atexit
handlers or the interpreter teardown).
"""

from __future__ import annotations

import gc
import inspect
import os
import signal
import socket
import sys
import threading

__all__ = ["start", "fork_is_safe"]


def fork_is_safe() -> bool:
    """True when this process has exactly one thread (Linux: counted in /proc)."""
    if threading.active_count() != 1:
        return False
    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:  # not Linux: threads of native libraries cannot be counted
        return False


def _layout_known(forkserver) -> bool:
    server = getattr(forkserver, "_forkserver", None)
    try:
        params = list(inspect.signature(forkserver.main).parameters)
    except (TypeError, ValueError, AttributeError):
        return False
    return (params == ["listener_fd", "alive_r", "preload", "main_path", "sys_path"]
            and server is not None
            and all(hasattr(server, a) for a in ("_lock", "_forkserver_pid",
                                                 "_forkserver_address",
                                                 "_forkserver_alive_fd",
                                                 "_preload_modules")))


def start() -> bool:
    """Start multiprocessing's forkserver as a fork of this process (with the preloads
    set by ``set_forkserver_preload``), if none runs and forking is safe; returns True
    when a forkserver forked from here runs."""
    from multiprocessing import connection, forkserver, util

    if not hasattr(os, "fork") or not _layout_known(forkserver):
        return False
    server = forkserver._forkserver
    with server._lock:
        if server._forkserver_pid is not None:
            if not getattr(server, "_pwactl_forked", False):
                return False  # multiprocessing's own, started before
            try:
                if os.waitpid(server._forkserver_pid, os.WNOHANG)[0] == 0:
                    return True  # ours, running
            except ChildProcessError:  # reaped by someone else's handler
                pass
            # ours, dead (reaped): forget it as multiprocessing would
            os.close(server._forkserver_alive_fd)
            server._forkserver_address = server._forkserver_alive_fd = None
            server._forkserver_pid = None
            server._pwactl_forked = False
        if not fork_is_safe():
            return False
        preload = list(server._preload_modules)
        listener = socket.socket(socket.AF_UNIX)
        try:
            address = connection.arbitrary_address("AF_UNIX")
            listener.bind(address)
            if not util.is_abstract_socket_namespace(address):
                os.chmod(address, 0o600)
            listener.listen()
            alive_r, alive_w = os.pipe()
            for stream in (sys.stdout, sys.stderr):  # no buffered output copied into it
                try:
                    stream.flush()
                except (AttributeError, OSError, ValueError):
                    pass
            try:
                pid = os.fork()
            except OSError:  # no memory or no process left: multiprocessing's own then
                os.close(alive_r)
                os.close(alive_w)
                return False
            if pid == 0:  # pragma: no cover - the child (tested through its workers)
                _child(listener.fileno(), alive_r, preload)
            os.close(alive_r)
        finally:
            listener.close()
        server._forkserver_address = address
        server._forkserver_alive_fd = alive_w
        server._forkserver_pid = pid
        server._pwactl_forked = True
    return True


def _child(listener_fd, alive_r, preload):  # pragma: no cover - runs in the child
    code = 1
    try:
        gc.freeze()
        _close_fds_but({0, 1, 2, listener_fd, alive_r})
        signal.set_wakeup_fd(-1)
        for sig in signal.valid_signals():
            try:
                if callable(signal.getsignal(sig)):
                    signal.signal(sig, signal.SIG_DFL)
            except (OSError, ValueError, RuntimeError):
                pass
        from multiprocessing import forkserver, util

        _main_as_the_workers_expect()
        util._finalizer_registry.clear()
        util._run_after_forkers()
        forkserver._forkserver._lock = threading.Lock()  # held by the parent at the fork
        forkserver.main(listener_fd, alive_r, preload)
        code = 0
    except SystemExit:  # the parent and all workers are gone
        code = 0
    except BaseException:  # noqa: BLE001
        try:
            sys.excepthook(*sys.exc_info())
            sys.stderr.flush()
        except BaseException:  # noqa: BLE001
            pass
    finally:
        os._exit(code)


def _main_as_the_workers_expect():  # pragma: no cover - runs in the child
    """A worker finds ``__main__`` populated when its ``__file__`` is the path the parent
    sends (absolute); else it runs the file again (``<stdin>``: fails) as a spawned one."""
    from multiprocessing import process

    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if path is None or getattr(getattr(main, "__spec__", None), "name", None) is not None:
        return
    if not os.path.isabs(path) and process.ORIGINAL_DIR is not None:
        path = os.path.join(process.ORIGINAL_DIR, path)
    main.__file__ = os.path.normpath(path)


def _close_fds_but(keep):  # pragma: no cover - runs in the child
    try:
        fds = [int(name) for name in os.listdir("/proc/self/fd")]
    except OSError:
        fds = range(os.sysconf("SC_OPEN_MAX"))
    for fd in fds:
        if fd not in keep:
            try:
                os.close(fd)
            except OSError:
                pass
