"""Same layers serial, on local processes and on a dask cluster."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from pwactl.model import StopRules
from pwactl.reach import synthesize

from test_reach_layers import sincos


def _flat(result, with_lps=True):
    out = []
    for ph in result.phases:
        out.append((ph.phase, ph.stop_reason))
        for L in ph.layers:
            for p in L:
                out.append((p.layer, p.mode, p.successor, p.polytope.A.tobytes(),
                            p.polytope.b.tobytes()))
        for r in ph.diagnostics:
            out.append((r.step, r.generated, r.pruned, r.merged, r.pieces, r.total_regions,
                        r.volume_fraction) + ((r.lps,) if with_lps else ()))
    return out


@pytest.fixture(scope="module")
def serial():
    return synthesize(sincos(StopRules(max_steps=5)), workers=1)


def test_two_processes_equal_serial(serial):
    par = synthesize(sincos(StopRules(max_steps=5)), workers=2)
    assert _flat(par) == _flat(serial)


def test_a_given_executor_runs_the_batches_and_stays_open(serial):
    """``synthesize(executor=...)``: the caller's workers run the synthesis (the same
    layers as serial) and are still there, for the next run, when it returns."""
    from pwactl.reach.executor import ProcessExecutor

    ex = ProcessExecutor(2)
    try:
        first = synthesize(sincos(StopRules(max_steps=5)), executor=ex)
        pids = ex.pids()
        again = synthesize(sincos(StopRules(max_steps=5)), executor=ex)
        assert ex.pids() == pids and len(pids) == 2
    finally:
        ex.close()
    assert _flat(first) == _flat(serial) and _flat(again) == _flat(serial)


def test_dask_local_cluster_equals_serial(serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        res = synthesize(sincos(StopRules(max_steps=5)), scheduler=cluster.scheduler_address)
    # LP counts are per process; two dask workers in one process share the counter
    assert _flat(res, with_lps=False) == _flat(serial, with_lps=False)
    assert sum(r.lps for r in res.phases[0].diagnostics) > 0


# -- stopping: a long running batch never delays a stop, no worker is left behind ----------

def _alive(pids):
    psutil = pytest.importorskip("psutil")
    return [p for p in pids if psutil.pid_exists(p)
            and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]


def _deadline(seconds):
    t_end = time.monotonic() + seconds
    return lambda: time.monotonic() >= t_end


def test_process_executor_stop_kills_running_batches_at_once():
    from pwactl.reach.executor import ProcessExecutor, StopRequested

    ex = ProcessExecutor(2)
    try:
        first = ex.pids()
        t0 = time.monotonic()
        with pytest.raises(StopRequested):
            for _ in ex.map_unordered(time.sleep, [30.0] * 5, _deadline(0.5)):
                pass
        assert time.monotonic() - t0 < 2.0  # not the 30 s of a running batch
        assert _alive(first) == []  # the busy workers were killed and reaped
        # the executor replaces them and keeps working
        got = sorted(i for i, _ in ex.map_unordered(abs, [-1, -2, -3], lambda: False))
        assert got == [0, 1, 2]
        second = ex.pids()
    finally:
        ex.close()
    assert _alive(second) == []


def test_process_executor_reraises_task_errors_and_ignores_sigterm():
    from pwactl.reach.executor import ProcessExecutor

    ex = ProcessExecutor(2)
    try:
        for pid in ex.pids():  # the parent decides about stopping, not the workers
            os.kill(pid, signal.SIGTERM)
        with pytest.raises(TypeError):
            list(ex.map_unordered(abs, ["x"], lambda: False))
        assert sorted(v for _, v in ex.map_unordered(abs, [-4, 5], lambda: False)) == [4, 5]
    finally:
        ex.close()


def test_serial_executor_interrupts_a_long_batch():
    from pwactl.reach.executor import SerialExecutor, StopRequested

    t0 = time.monotonic()
    with pytest.raises(StopRequested):
        list(SerialExecutor().map_unordered(time.sleep, [30.0], _deadline(0.5)))
    assert time.monotonic() - t0 < 2.0


def _started_at(seconds):
    t = time.time()
    time.sleep(seconds)
    return t


def test_low_batches_queue_behind_running_ones_while_the_parent_is_busy():
    """While the parent is away from the queue (a phase's own work), a worker that finishes
    goes on with a low-priority batch already queued on its pipe instead of idling."""
    from pwactl.reach.executor import ProcessExecutor

    ex = ProcessExecutor(2)
    try:
        ex.wait_ready()
        with ex.queue() as q:
            for i in range(4):
                q.submit(i, _started_at, 0.2, low=True)
            t0 = time.time()
            first = q.next_done(lambda: False)  # sends two batches and queues two behind them
            time.sleep(2.0)  # the parent is busy elsewhere
            rest = [q.next_done(lambda: False) for _ in range(3)]
        starts = sorted(v for _, v in [first, *rest])
        assert sorted(k for k, _ in [first, *rest]) == [0, 1, 2, 3]
        assert starts[3] < t0 + 1.5  # all four started before the parent came back
    finally:
        ex.close()


def _pid_after(seconds):
    time.sleep(seconds)
    return os.getpid(), time.monotonic()


def test_a_worker_that_starts_while_the_parent_runs_a_batch_gets_work_at_once():
    """Until a worker is ready the parent runs batches itself; a worker that becomes ready
    (or finishes a batch) meanwhile gets the next batch then, not when the parent's ends."""
    from pwactl.reach.executor import ProcessExecutor

    ex = ProcessExecutor(1)
    try:
        with ex.queue() as q:
            q.submit("long", _pid_after, 8.0)  # no worker is ready yet: run by the parent
            for i in range(3):
                q.submit(i, _pid_after, 0.05)
            out = dict(q.next_done(lambda: False) for _ in range(4))
    finally:
        ex.close()
    assert out["long"][0] == os.getpid()
    for i in range(3):  # each short batch ran in the worker, before the parent's batch ended
        assert out[i][0] != os.getpid()
        assert out[i][1] < out["long"][1] - 1.0


_THREADED_PARENT = """
import json, threading, time
from pwactl.reach.executor import ProcessExecutor
from multiprocessing import forkserver
if __name__ == "__main__":
    threading.Thread(target=time.sleep, args=(60,), daemon=True).start()
    ex = ProcessExecutor(2)
    print(json.dumps({"pids": ex.pids(), "forked": getattr(forkserver._forkserver,
                                                          "_pwactl_forked", False)}), flush=True)
    input()
    ex.close()
"""


def test_the_workers_forkserver_runs_one_blas_thread(tmp_path):
    """multiprocessing's own forkserver (a parent with threads: no fork of it) sets
    OPENBLAS_NUM_THREADS=1 before it loads numpy: numpy's and scipy's OpenBLAS had a pool
    thread per further core there, spinning after the warm-up's calls beside the starting
    run; the workers forked from it have none either."""
    import json
    import subprocess
    import sys

    if not os.path.isdir("/proc/self/task"):
        pytest.skip("needs /proc")
    (tmp_path / "run.py").write_text(_THREADED_PARENT)
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    with subprocess.Popen([sys.executable, "run.py"], cwd=tmp_path, env=env, text=True,
                          stdin=subprocess.PIPE, stdout=subprocess.PIPE) as proc:
        try:
            out = json.loads(proc.stdout.readline())
            assert out["forked"] is False
            pids = out["pids"]
            (server,) = {int(Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[1])
                         for p in pids}
            assert len(os.listdir(f"/proc/{server}/task")) == 1
            for p in pids:  # the worker's own thread and its parent watch
                assert len(os.listdir(f"/proc/{p}/task")) == 2
            proc.stdin.write("\n")
            proc.stdin.flush()
            assert proc.wait(30) == 0
        finally:
            proc.kill()


def test_the_forkserver_lets_go_of_the_runs_output_before_its_teardown():
    """The forkserver's preload detaches stdout/stderr when its interpreter begins to exit, so
    a pipe the run writes into (a batch log, ``| tee``) is not held open by its teardown
    (about 0.3 s with numba loaded).  Here the teardown is a 5 s atexit handler registered
    before the preload: the pipe reaches EOF while the process still runs it."""
    import subprocess
    import sys

    code = ("import atexit, time; atexit.register(time.sleep, 5.0); "
            "import pwactl.reach.worker_preload; print('loaded', flush=True)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    try:
        with proc.stdout:
            out = proc.stdout.read()  # returns at EOF
        assert b"loaded" in out
        assert proc.poll() is None  # still in its teardown
    finally:
        proc.wait()
    assert proc.returncode == 0


def _swallowing_value_errors(seconds):
    """A batch whose own ``except ValueError`` would take an error raised into it."""
    t_end, caught = time.monotonic() + seconds, 0
    while time.monotonic() < t_end:
        try:
            time.sleep(0.01)
        except ValueError:
            caught += 1
    return caught


def test_a_workers_error_met_while_the_parent_runs_a_batch_is_raised_by_next_done():
    """A worker's error that arrives while the parent runs a batch itself is raised by
    ``next_done``, not into the parent's batch (whose ``except`` could swallow it)."""
    from pwactl.reach.executor import ProcessExecutor

    ex = ProcessExecutor(1)
    try:
        with ex.queue() as q:
            q.submit("long", _swallowing_value_errors, 6.0)  # run by the parent
            q.submit(0, int, "not a number")  # ValueError in the worker
            with pytest.raises(ValueError, match="not a number"):
                for _ in range(2):
                    q.next_done(lambda: False)
    finally:
        ex.close()
