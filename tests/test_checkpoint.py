"""Checkpoints: SIGKILL + resume gives the same arrays, SIGTERM exits 75, bad resumes refused."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time

import pytest

from pwactl.errors import CheckpointError

from runs import SPEC, _arrays, _assert_same, _pwactl, _wait_for_step


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    out = d / "ref.h5"
    r = subprocess.run(_pwactl("synth", SPEC, "-o", out, "--workers", 1), capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return _arrays(out)


@pytest.mark.slow
def test_sigkill_then_resume_gives_identical_arrays(tmp_path, reference):
    spec = tmp_path / "spec.toml"
    shutil.copy(SPEC, spec)
    out = tmp_path / "out.h5"
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(_pwactl("synth", spec, "-o", out, "--run-dir", run_dir,
                                    "--workers", 1, "--checkpoint-every", 0),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_step(run_dir, proc, 4)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert not out.exists()
    r = subprocess.run(_pwactl("resume", run_dir, "--workers", 2), capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    _assert_same(_arrays(out), reference)


@pytest.mark.slow
def test_sigterm_exits_75_with_valid_checkpoint(tmp_path, reference):
    out = tmp_path / "out.h5"
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(_pwactl("synth", SPEC, "-o", out, "--run-dir", run_dir,
                                    "--workers", 1, "--checkpoint-every", 0),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_step(run_dir, proc, 3)
    t0 = time.time()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert time.time() - t0 < 10
    assert proc.returncode == 75, err
    assert f"pwactl resume {run_dir}" in err
    from pwactl import __version__
    from pwactl.reach.checkpoint import RunDirectory
    RunDirectory.open(run_dir, __version__)  # valid: does not raise
    r = subprocess.run(_pwactl("resume", run_dir, "--workers", 1), capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    _assert_same(_arrays(out), reference)


def _small_run(tmp_path):
    from pwactl import load_spec
    from pwactl.reach import synthesize

    spec = tmp_path / "spec.toml"
    shutil.copy(SPEC, spec)
    run_dir = tmp_path / "run"
    synthesize(load_spec(spec), max_steps=2, workers=1, run_dir=run_dir, out=tmp_path / "o.h5")
    man = json.loads((run_dir / "manifest.json").read_text())
    man["finished"] = False  # pretend it was interrupted
    (run_dir / "manifest.json").write_text(json.dumps(man))
    return spec, run_dir


def test_resume_refuses_changed_spec_damage_and_other_major(tmp_path):
    from pwactl import __version__
    from pwactl.reach import resume
    from pwactl.reach.checkpoint import RunDirectory

    spec, run_dir = _small_run(tmp_path)
    RunDirectory.open(run_dir, __version__)
    # another major version
    with pytest.raises(CheckpointError, match="major"):
        RunDirectory.open(run_dir, "99.0.0")
    # the original spec changed
    text = spec.read_text()
    spec.write_text(text + "\n# edited\n")
    with pytest.raises(CheckpointError, match="spec changed"):
        resume(run_dir, workers=1)
    spec.write_text(text)
    # the run directory's copy changed
    copy = run_dir / "spec.toml"
    copy.write_text(text + "\n")
    with pytest.raises(CheckpointError, match="spec changed"):
        resume(run_dir, workers=1)
    copy.write_text(text)
    # a damaged layer file
    layer = sorted(run_dir.glob("p0_layer*.npz"))[-1]
    data = bytearray(layer.read_bytes())
    data[len(data) // 2] ^= 0xFF
    layer.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="damaged"):
        resume(run_dir, workers=1)
    # a truncated manifest, through the CLI: exit 2, one line
    (run_dir / "manifest.json").write_text('{"format": 1, "pwac')
    r = subprocess.run(_pwactl("resume", run_dir), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "damaged checkpoint manifest" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_synth_refuses_unfinished_run_dir(tmp_path):
    from pwactl import load_spec
    from pwactl.reach import synthesize

    spec, run_dir = _small_run(tmp_path)
    with pytest.raises(CheckpointError, match="unfinished run"):
        synthesize(load_spec(spec), max_steps=2, workers=1, run_dir=run_dir)
    assert os.path.isdir(run_dir)


def _process_tree(pid):
    psutil = pytest.importorskip("psutil")
    return psutil.Process(pid).children(recursive=True)


def _gone(procs, timeout=3.0):
    psutil = pytest.importorskip("psutil")
    _, alive = psutil.wait_procs(procs, timeout=timeout)
    return [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]


def test_sigterm_with_two_workers_mid_step(tmp_path, reference):
    """SIGTERM while worker processes run a step: exit 75 within seconds, a valid checkpoint,
    no worker left behind, and the resumed run equals an uninterrupted one."""
    out = tmp_path / "out.h5"
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(_pwactl("synth", SPEC, "-o", out, "--run-dir", run_dir,
                                    "--workers", 2, "--checkpoint-every", 0),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_step(run_dir, proc, 3)  # steps 4-7 are the longest of this spec
    children = _process_tree(proc.pid)  # the workers start while the first steps run
    assert len(children) >= 2  # the workers
    t0 = time.time()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    latency = time.time() - t0
    assert proc.returncode == 75, err
    assert latency < 10.0, latency  # the promise: exit 75 within 10 s of SIGTERM
    assert f"pwactl resume {run_dir}" in err
    assert _gone(children) == []
    from pwactl import __version__
    from pwactl.reach.checkpoint import RunDirectory
    RunDirectory.open(run_dir, __version__)
    r = subprocess.run(_pwactl("resume", run_dir, "--workers", 2), capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    _assert_same(_arrays(out), reference)


def test_time_limit_mid_step_stops_promptly_and_writes_the_result(tmp_path):
    import pwactl

    out = tmp_path / "out.h5"
    run_dir = tmp_path / "run"
    limit = 0.3  # the run needs 1-3 s of synthesis (8 steps): expires inside a step
    proc = subprocess.Popen(_pwactl("synth", SPEC, "-o", out, "--run-dir", run_dir,
                                    "--workers", 2, "--time-limit", limit),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_step(run_dir, proc, 0)
    children = _process_tree(proc.pid)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    man = json.loads((run_dir / "manifest.json").read_text())
    assert man["finished"] and man["partial"] is None
    # stopped inside the run (8 steps when it is not limited), not after it
    assert max(info["steps"] for info in man["phases"].values()) < 8, man["phases"]
    ctrl = pwactl.load(out)
    assert [pl.stop_reason for pl in ctrl.layers.values()] == ["time_limit"]
    assert _gone(children) == []
