"""Same layers in-process, on local processes and on dask; how the local workers stop."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from pwactl.model import StopRules
from pwactl.parallel import InProcess, LocalProcesses, StopRequested
from pwactl.reach import synthesize

from problems import layers_signature, sincos

psutil = pytest.importorskip("psutil")


@pytest.fixture(scope="module")
def serial():
    return synthesize(sincos(StopRules(max_steps=5)), workers=1)


def _run_all(executor, fn, payloads, should_stop=lambda: False):
    with executor.queue() as q:
        for i, p in enumerate(payloads):
            q.submit(i, fn, p)
        return dict(q.next_done(should_stop) for _ in payloads)


def _pids(executor):
    """The worker processes of ``executor`` (each reports its pid until all have)."""
    seen = set()
    for _ in range(50):
        seen |= set(_run_all(executor, _pid_after, [0.05] * (2 * executor.workers)).values())
        if len(seen) >= executor.workers:
            return sorted(seen)
    raise AssertionError(f"only {len(seen)} workers answered")


def _pid_after(seconds):
    time.sleep(seconds)
    return os.getpid()


def _gone(pids, timeout=10.0):
    procs = [psutil.Process(p) for p in pids if psutil.pid_exists(p)]
    _, alive = psutil.wait_procs(procs, timeout=timeout)
    return [p for p in alive if p.status() != psutil.STATUS_ZOMBIE] == []


def test_two_processes_equal_serial(serial):
    par = synthesize(sincos(StopRules(max_steps=5)), workers=2)
    assert layers_signature(par) == layers_signature(serial)


def test_a_given_executor_runs_the_batches_and_stays_open(serial):
    """``synthesize(executor=...)``: the caller's workers run the synthesis (the same
    layers as serial) and are still there, for the next run, when it returns."""
    ex = LocalProcesses(2)
    try:
        first = synthesize(sincos(StopRules(max_steps=5)), executor=ex)
        pids = _pids(ex)
        again = synthesize(sincos(StopRules(max_steps=5)), executor=ex)
        assert _pids(ex) == pids and len(pids) == 2
    finally:
        ex.close()
    assert layers_signature(first) == layers_signature(serial)
    assert layers_signature(again) == layers_signature(serial)
    assert _gone(pids)


def test_dask_local_cluster_equals_serial(serial):
    distributed = pytest.importorskip("distributed")
    # the scheduler serves HTTP even without a dashboard, on :8787 unless told otherwise:
    # ":0" takes a free port, so a dask cluster already on the machine does not fail this
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=":0") as cluster:
        res = synthesize(sincos(StopRules(max_steps=5)), scheduler=cluster.scheduler_address)
    assert layers_signature(res, with_lps=False) == layers_signature(serial, with_lps=False)
    assert sum(r.lps for r in res.phases[0].diagnostics) > 0


def test_a_stop_abandons_running_batches_and_the_executor_goes_on():
    """A queue left by StopRequested with 30-second batches running kills their workers
    (nothing waits for them); the next queue gets fresh workers."""
    ex = LocalProcesses(2)
    try:
        first = _pids(ex)
        t_end = time.monotonic() + 0.5
        with pytest.raises(StopRequested):
            _run_all(ex, time.sleep, [30.0] * 5, lambda: time.monotonic() >= t_end)
        assert _gone(first)
        assert sorted(_run_all(ex, abs, [-1, -2, -3]).values()) == [1, 2, 3]
        second = _pids(ex)
        assert not set(second) & set(first)
    finally:
        ex.close()
    assert _gone(second)


def test_task_errors_are_raised_and_workers_ignore_sigterm():
    ex = LocalProcesses(2)
    try:
        pids = _pids(ex)
        for pid in pids:  # the parent decides about stopping, not the workers
            os.kill(pid, signal.SIGTERM)
        with pytest.raises(TypeError):
            _run_all(ex, abs, ["x"])
        assert sorted(_run_all(ex, abs, [-4, 5]).values()) == [4, 5]
        assert _pids(ex) == pids
    finally:
        ex.close()


def test_in_process_low_batches_run_after_the_others_and_stop_between_batches():
    ex = InProcess()
    order = []
    with ex.queue() as q:
        q.submit("low", order.append, "low", low=True)
        q.submit("a", order.append, "a")
        q.submit("b", order.append, "b")
        q.next_done(lambda: False)
        with pytest.raises(StopRequested):
            q.next_done(lambda: True)
        q.next_done(lambda: False)
        q.next_done(lambda: False)
    assert order == ["a", "b", "low"]


def test_low_batches_behind_withdrawn_ones_still_run():
    """A time limit withdraws the step's batches; the law's low batches queued behind them
    were never handed out, and `synth --workers 2 --time-limit` ended in "next_done on an
    empty task queue" (an independent test, 4 runs of 4)."""
    ex = LocalProcesses(2)
    try:
        with ex.queue() as q:
            for i in range(3):
                q.submit(("round", i), time.sleep, 0.5)
            q.submit("low-1", abs, -1, low=True)
            q.submit("low-2", abs, -2, low=True)
            q.discard([("round", i) for i in range(3)])
            got = dict(q.next_done(lambda: False) for _ in range(2))
        assert got == {"low-1": 1, "low-2": 2}
    finally:
        ex.close()


def test_workers_exit_when_their_parent_is_killed(tmp_path):
    """``kill -9`` of the parent: no worker is left behind (they check on their parent)."""
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent("""
        import os, sys, time
        from pwactl.parallel import LocalProcesses

        def pid_after(s):
            time.sleep(s)
            return os.getpid()

        if __name__ == "__main__":
            ex = LocalProcesses(2)
            with ex.queue() as q:
                for i in range(4):
                    q.submit(i, pid_after, 0.2)
                pids = {q.next_done(lambda: False)[1] for _ in range(4)}
                q.submit("long", time.sleep, 60.0)  # one worker busy when the parent dies
                print(" ".join(map(str, sorted(pids))), flush=True)
                time.sleep(120)
    """))
    with subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                          text=True) as proc:
        try:
            pids = [int(p) for p in proc.stdout.readline().split()]
            assert pids
        finally:
            proc.kill()
    assert _gone(pids)


class _LosesItsCluster(LocalProcesses):
    """Local processes whose cluster is lost after ``keep`` finished batches (what a dask
    scheduler that closes under the run looks like to the queue)."""

    def __init__(self, workers, keep):
        super().__init__(workers)
        self.keep = keep

    def result(self, fut):
        from pwactl.parallel import ClusterLost

        if self.keep <= 0:
            raise ClusterLost("the dask scheduler was lost (test)")
        self.keep -= 1
        return super().result(fut)


def test_a_lost_cluster_stops_the_run_with_a_checkpoint(tmp_path):
    """A preempted SLURM job signals the dask scheduler too; pwactl then crashed with
    FutureCancelledError and exit 1, and the job was not requeued.  Now the run stops as
    on a signal (Interrupted: exit 75) and a resume gives the uninterrupted layers."""
    from pathlib import Path

    from pwactl.errors import Interrupted
    from pwactl.reach import resume
    from pwactl.spec import load_spec

    spec = Path(__file__).resolve().parent.parent / "specs" / "pwa_sincos.toml"
    plain = synthesize(load_spec(spec), max_steps=5, workers=1)
    ex = _LosesItsCluster(2, keep=6)
    try:
        with pytest.raises(Interrupted, match="dask scheduler was lost"):
            synthesize(load_spec(spec), max_steps=5, executor=ex, run_dir=tmp_path / "run",
                       checkpoint_every=0.0)
    finally:
        ex.close()
    res, _ = resume(tmp_path / "run", workers=1)
    assert layers_signature(res) == layers_signature(plain)


def test_a_dask_cluster_without_workers_is_lost_after_the_wait(monkeypatch):
    """Every dask worker gone: dask would wait forever; the queue gives up after
    SCHEDULER_FILE_WAIT without one (ClusterLost, exit 75 with the checkpoint)."""
    distributed = pytest.importorskip("distributed")
    import pwactl.parallel as par

    monkeypatch.setattr(par, "SCHEDULER_FILE_WAIT", 1.0)
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as cl:
        ex = par.DaskCluster(cl.scheduler_address)
        try:
            with ex.queue() as q:
                q.submit(0, _pid_after, 0.0)
                t0 = time.monotonic()
                with pytest.raises(par.ClusterLost, match="no dask worker"):
                    q.next_done(lambda: False)
                assert time.monotonic() - t0 < 30
        finally:
            ex.close()
