"""The workers' forkserver as a fork of a single-threaded parent (pwactl.reach.forked_forkserver).

Each test runs a small script in a fresh process with one OpenBLAS thread (as ``pwactl
synth`` has), so that the process is single-threaded when it makes its executor."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs /proc")

PROBE = '''
import os, sys

def probe(_):
    """What a worker sees: the parent's mark, numba loaded, its parent (the forkserver)."""
    return {"mark": getattr(sys, "_pwactl_test_mark", None), "numba": "numba" in sys.modules,
            "pid": os.getpid(), "server": os.getppid()}
'''

SCRIPT = '''
import json, os, sys, threading, time
import pwactl.reach.tasks
from probe import probe

if __name__ == "__main__":
    sys._pwactl_test_mark = os.getpid()
    if "--thread" in sys.argv:
        threading.Thread(target=time.sleep, args=(30,), daemon=True).start()
    if "--fork-fails" in sys.argv:
        def fork():
            raise BlockingIOError(11, "Resource temporarily unavailable")
        os.fork = fork
    held = open("held.txt", "w")
    from multiprocessing import forkserver
    from pwactl.law.region_law import LawDuringSynthesis
    from pwactl.reach.executor import make_executor, map_unordered
    ex = make_executor(2, preload=LawDuringSynthesis.preload)
    ex.wait_ready()  # else the first batches run here
    seen = [r for _, r in map_unordered(ex, probe, range(8), lambda: False)]
    server = forkserver._forkserver._forkserver_pid
    with open(f"/proc/{server}/stat") as f:
        server_parent = int(f.read().rsplit(")", 1)[1].split()[1])
    print(json.dumps({"parent": os.getpid(), "server_parent": server_parent, "forked": getattr(forkserver._forkserver, "_pwactl_forked", False),
                      "server": forkserver._forkserver._forkserver_pid,
                      "workers": ex.pids(), "seen": seen}), flush=True)
    if "--wait" in sys.argv:
        time.sleep(60)
    ex.close()
'''


def _env():
    env = dict(os.environ)
    env["OPENBLAS_NUM_THREADS"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [".", env.get("PYTHONPATH")]))
    return env


@pytest.fixture
def script(tmp_path):
    (tmp_path / "probe.py").write_text(PROBE)
    (tmp_path / "run.py").write_text(textwrap.dedent(SCRIPT))
    return tmp_path


def _run(where, *args):
    out = subprocess.run([sys.executable, "run.py", *args], cwd=where, env=_env(),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_single_threaded_parent_forks_the_forkserver_its_workers_start_with_its_state(script):
    """Forked from the parent, the forkserver (and every worker) has what the parent had
    imported and set; it loaded the law's preload (numba) itself; workers are its children."""
    out = _run(script)
    assert out["forked"] is True
    assert {s["server"] for s in out["seen"]} == {out["server"]}
    assert out["server_parent"] == out["parent"]
    assert {s["pid"] for s in out["seen"]} <= set(out["workers"])
    for s in out["seen"]:
        assert s["mark"] is not None  # set in the parent just before the executor
        assert s["numba"]


def test_a_parent_with_another_thread_gets_a_fresh_forkserver(script):
    """Forking a process with threads is unsafe: then multiprocessing's own forkserver, a
    fresh interpreter, runs the workers (which do not have the parent's mark)."""
    out = _run(script, "--thread")
    assert out["forked"] is False
    for s in out["seen"]:
        assert s["mark"] is None and s["numba"]


def test_a_fork_that_fails_leaves_multiprocessings_own_forkserver(script):
    """No process left to fork (EAGAIN): the executor starts the stock forkserver instead."""
    out = _run(script, "--fork-fails")
    assert out["forked"] is False
    assert {s["server"] for s in out["seen"]} == {out["server"]}
    for s in out["seen"]:
        assert s["mark"] is None and s["numba"]


def _fds(pid):
    fds = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            fds.add(os.readlink(f"/proc/{pid}/fd/{fd}"))
        except OSError:
            pass
    return fds


def _gone(pids, seconds):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        alive = []
        for p in pids:
            try:
                state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if state != "Z":
                alive.append(p)
        if not alive:
            return True
        time.sleep(0.05)
    return False


def test_the_forked_forkserver_holds_no_file_of_the_parent_and_leaves_with_it(script):
    """The fork keeps none of the parent's descriptors (a file the parent has open stays its
    own) and, when the parent is killed outright, the forkserver and the workers exit."""
    proc = subprocess.Popen([sys.executable, "run.py", "--wait"], cwd=script, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out = json.loads(proc.stdout.readline())
        assert out["forked"] is True
        held = str(script / "held.txt")
        assert held in _fds(proc.pid)
        assert held not in _fds(out["server"])
        for w in out["workers"]:
            assert held not in _fds(w)
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert _gone([out["server"], *out["workers"]], 10.0)


SIGTERM_SCRIPT = '''
import os, signal, sys, time
import pwactl.reach.tasks

def handler(signum, frame):
    with open(f"handled-{os.getpid()}", "w"):
        pass

if __name__ == "__main__":
    signal.signal(signal.SIGTERM, handler)
    from multiprocessing import forkserver
    from pwactl.reach.executor import make_executor
    ex = make_executor(2)
    ex.wait_ready()
    print(forkserver._forkserver._forkserver_pid, flush=True)
    sys.stdin.readline()
    ex.close()
    ex = make_executor(2)  # the dead forkserver is replaced by a new fork
    ex.wait_ready()
    print(forkserver._forkserver._forkserver_pid, forkserver._forkserver._pwactl_forked,
          flush=True)
    ex.close()
'''


def test_the_parents_python_signal_handlers_do_not_run_in_the_forked_forkserver(tmp_path):
    """A SIGTERM handler of the parent (pwactl's stop request) is not inherited: the
    forkserver gets the default action.  The next executor forks a new forkserver."""
    (tmp_path / "run.py").write_text(textwrap.dedent(SIGTERM_SCRIPT))
    with subprocess.Popen([sys.executable, "run.py"], cwd=tmp_path, env=_env(),
                          stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True) as proc:
        try:
            server = int(proc.stdout.readline())
            os.kill(server, signal.SIGTERM)
            assert _gone([server], 10.0)
            proc.stdin.write("\n")
            proc.stdin.flush()
            again, forked = proc.stdout.readline().split()
            assert int(again) != server and forked == "True"
            assert proc.wait(30) == 0
        finally:
            proc.kill()
    assert not list(tmp_path.glob("handled-*"))
