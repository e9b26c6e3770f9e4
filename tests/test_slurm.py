"""The SLURM job scripts of examples/slurm/ on a real (single-node) SLURM.

The cluster is the one ``tests/slurm/local_cluster.sh up`` starts (``.ci/run`` starts it);
when it is not up, the module starts it and stops it at the end.  A failed set-up fails
every test here with the script's output; only a machine where SLURM cannot be installed
(not root, or no apt-get) skips them, saying why.  Select them with ``-k slurm``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from runs import _arrays, _assert_same

pytestmark = [pytest.mark.slow, pytest.mark.slurm]

ROOT = Path(__file__).resolve().parent.parent
CLUSTER = ROOT / "tests" / "slurm" / "local_cluster.sh"
SYNTH_JOB = ROOT / "examples" / "slurm" / "synth.sbatch"
DASK_JOB = ROOT / "examples" / "slurm" / "synth-dask.sbatch"
#: About a minute of CPU (15 steps, growing): on 2 cores, while the uninterrupted reference
#: runs beside it, the job still synthesizes for more than the 30 s that SLURM may take to
#: send the time limit's SIGTERM.
LONG_SPEC = ROOT / "tests" / "slurm" / "long_sincos.toml"
LONG_STEPS = 15
SHORT_SPEC = ROOT / "specs" / "pwa_sincos.toml"


def _sh(*args, timeout=60, check=True):
    r = subprocess.run(list(map(str, args)), capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        pytest.fail(f"{' '.join(map(str, args))} exited {r.returncode}:\n{r.stdout}{r.stderr}")
    return r


@pytest.fixture(scope="module")
def slurm():
    """A single-node SLURM that takes jobs; its CPUs."""
    started = False
    if subprocess.run(["bash", CLUSTER, "status"], capture_output=True).returncode != 0:
        if shutil.which("sbatch") is None and (shutil.which("apt-get") is None
                                               or os.geteuid() != 0):
            pytest.skip("SLURM NOT TESTED: no SLURM here and it cannot be installed "
                        "(needs root and apt-get: bash tests/slurm/local_cluster.sh up)")
        r = subprocess.run(["bash", CLUSTER, "up"], capture_output=True, text=True, timeout=900)
        if r.returncode != 0:
            pytest.fail(f"SLURM set-up failed (bash {CLUSTER} up, exit {r.returncode}):\n"
                        f"{r.stdout}{r.stderr}")
        started = True
    cpus = int(_sh("sinfo", "-h", "-o", "%c").stdout.split()[0].rstrip("+"))
    yield cpus
    if started:
        subprocess.run(["bash", CLUSTER, "down"], capture_output=True, timeout=120)


@pytest.fixture
def job_env(tmp_path):
    """The environment of the jobs (sbatch passes it on): `pwactl` on PATH is this tree's,
    run by this interpreter; `dask` beside it."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    wrapper = bin_dir / "pwactl"
    wrapper.write_text(f"#!/bin/sh\nexec {sys.executable} -c "
                       f"'from pwactl.cli import main; main()' \"$@\"\n")
    wrapper.chmod(0o755)
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(bin_dir), str(Path(sys.executable).parent),
                                   env.get("PATH", "")])
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(":")
    return env


def _submit(env, *args):
    r = subprocess.run(["sbatch", "--parsable", *map(str, args)], capture_output=True, text=True,
                       env=env, timeout=60)
    if r.returncode != 0:
        pytest.fail(f"sbatch failed: {r.stderr}")
    return r.stdout.strip().split(";")[0]


def _job(job_id):
    """scontrol's fields of the job, e.g. {"JobState": "RUNNING", "Restarts": "1"}."""
    out = _sh("scontrol", "show", "job", "-o", job_id).stdout
    return dict(re.findall(r"(\w+)=(\S*)", out))


def _steps(run_dir):
    try:
        man = json.loads((run_dir / "manifest.json").read_text())
    except (OSError, ValueError):
        return -1
    return max((p.get("steps", -1) for p in man.get("phases", {}).values()), default=-1)


def _wait(what, cond, job_id, log, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        value = cond()
        if value:
            return value
        time.sleep(0.5)
    state = _job(job_id)
    subprocess.run(["scancel", job_id], capture_output=True)
    text = log.read_text() if log.exists() else "(no log)"
    pytest.fail(f"timed out waiting for {what}; job {job_id} {state.get('JobState')} "
                f"restarts {state.get('Restarts')}; log:\n{text[-4000:]}")


class _Reference:
    """An uninterrupted ``pwactl synth`` outside SLURM, run in the background meanwhile."""

    def __init__(self, tmp_path, spec, *args):
        self.out = tmp_path / "reference" / "reference.h5"
        self.out.parent.mkdir()
        self.proc = subprocess.Popen([sys.executable, "-c", "from pwactl.cli import main; main()",
                                      "synth", str(spec), "-o", str(self.out), *map(str, args)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def arrays(self):
        _, err = self.proc.communicate(timeout=900)
        assert self.proc.returncode == 0, err
        return _arrays(self.out)

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


@pytest.fixture
def reference(tmp_path):
    made = []

    def start(spec, *args):
        made.append(_Reference(tmp_path, spec, *args))
        return made[-1]
    yield start
    for ref in made:
        ref.kill()


def test_slurm_job_survives_a_preemption_and_a_time_limit(slurm, job_env, tmp_path, reference):
    """synth.sbatch is stopped twice, as a site stops jobs: a preemption's SIGTERM to the job
    and its processes (``scancel --full --signal=TERM``), then its time limit (the job's
    limit is cut to one minute while it runs, so the SIGTERM that --signal=B:TERM@120 asks
    for is due at once).  Each time pwactl checkpoints, exits 75 and the job requeues
    itself; the third start finishes, with the arrays of an uninterrupted run."""
    workers = min(2, slurm)
    spec = tmp_path / "long.toml"
    shutil.copy(LONG_SPEC, spec)
    out, run_dir, log = tmp_path / "out.h5", tmp_path / "out.h5.run", tmp_path / "job.log"
    t0 = time.monotonic()
    uninterrupted = reference(spec, "--workers", workers)  # slows the job down: no harm
    job = _submit(job_env, f"--cpus-per-task={workers}", "--time=10", f"--output={log}",
                  f"--chdir={tmp_path}", SYNTH_JOB, spec, out, "--checkpoint-every", 5)

    # 1. preemption: SIGTERM to the batch shell and pwactl, mid-synthesis
    _wait("step 5 of the first start", lambda: _steps(run_dir) >= 5, job, log, 300)
    _sh("scancel", "--full", "--signal=TERM", job)
    _wait("the first requeue", lambda: _job(job).get("Restarts") == "1", job, log, 120)
    steps_first = _steps(run_dir)

    # 2. the time limit, once the second start has made progress of its own
    _wait("progress of the second start", lambda: _steps(run_dir) > steps_first, job, log, 300)
    state = _job(job)
    assert state["JobState"] == "RUNNING", state
    # a limit a minute or so ahead (minutes are SLURM's unit); SIGTERM@120 is then due
    h, m, s = (int(v) for v in state["RunTime"].split("-")[-1].split(":"))
    _sh("scontrol", "update", f"JobId={job}", f"TimeLimit={h * 60 + m + 1 + (s > 0)}")
    _wait("the second requeue", lambda: _job(job).get("Restarts") == "2", job, log, 120)
    steps_second = _steps(run_dir)
    _sh("scontrol", "update", f"JobId={job}", "TimeLimit=10")  # the third start runs to the end

    _wait("the job's end", lambda: _job(job)["JobState"] in ("COMPLETED", "FAILED", "CANCELLED",
                                                            "TIMEOUT"), job, log, 600)
    seconds = time.monotonic() - t0
    state = _job(job)
    text = log.read_text()
    print(f"\nSLURM job {job}: {seconds:.0f} s, restarts {state['Restarts']}, steps done at the "
          f"interruptions {steps_first}, {steps_second}\n{text}")
    assert state["JobState"] == "COMPLETED" and state["ExitCode"] == "0:0", text
    assert state["Restarts"] == "2", text
    starts = re.findall(r"^\[(\S+)\] job \d+ start (\d): on ", text, re.M)
    assert [n for _, n in starts] == ["1", "2", "3"], text
    assert text.count("SIGTERM received") == 2, text
    assert text.count("pwactl stopped with a checkpoint (exit 75); requeueing") == 2, text
    assert f"pwactl: starting a new run in {run_dir}" in text
    assert len(re.findall(rf"pwactl: continuing the run in {re.escape(str(run_dir))} "
                          rf"\(steer \d+ layers done\)", text)) == 2, text
    assert re.search(r"start 3: done: ", text), text
    assert 0 <= steps_first < steps_second < LONG_STEPS

    _assert_same(_arrays(out), uninterrupted.arrays())

    # the job once more: the result is there, the job ends at once without recomputing it
    job2 = _submit(job_env, "--cpus-per-task=1", f"--output={tmp_path / 'again.log'}",
                   f"--chdir={tmp_path}", SYNTH_JOB, spec, out, "--checkpoint-every", 5)
    _wait("the repeated job's end", lambda: _job(job2)["JobState"] == "COMPLETED", job2,
          tmp_path / "again.log", 120)
    assert "nothing to do" in (tmp_path / "again.log").read_text()


def test_slurm_synth_on_dask_workers_from_srun(slurm, job_env, tmp_path, reference):
    """synth-dask.sbatch: the scheduler in the batch shell, two `dask worker` tasks started by
    srun, pwactl connected through --scheduler-file; the result is the serial run's."""
    if slurm < 2:
        pytest.skip("needs 2 CPUs for the 2 worker tasks")
    out, log = tmp_path / "out.h5", tmp_path / "job.log"
    serial = reference(SHORT_SPEC, "--max-steps", 6, "--workers", 1)
    env = dict(job_env, DASK_INTERFACE="lo")  # this machine only
    job = _submit(env, "--nodes=1", "--ntasks=2", "--ntasks-per-node=2", "--cpus-per-task=1",
                  "--time=10", f"--output={log}", f"--chdir={tmp_path}", DASK_JOB, SHORT_SPEC,
                  out, "--max-steps", 6)
    _wait("the job's end", lambda: _job(job)["JobState"] in ("COMPLETED", "FAILED", "CANCELLED",
                                                            "TIMEOUT"), job, log, 600)
    text = log.read_text()
    assert _job(job)["JobState"] == "COMPLETED", text
    workers = set(re.findall(r"Register worker addr: (tcp://127\.0\.0\.1:\d+)", text))
    assert len(workers) == 2, text
    m = re.search(r"executor dask at tcp://127\.0\.0\.1:\d+ \((\d+) threads\)", text)
    assert m and m.group(1) == "2", text
    assert not list(tmp_path.glob("dask-scheduler-*.json"))  # the job removed it
    _assert_same(_arrays(out), serial.arrays())
