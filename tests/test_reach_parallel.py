"""Same layers serial, on local processes and on a dask cluster."""

from __future__ import annotations

import os
import signal
import time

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
