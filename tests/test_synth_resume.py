"""``pwactl synth --resume``, the command a requeued batch job runs again: it starts a run,
continues one, does nothing when the result is already there, and refuses another spec's
run directory.  Run as a user runs it: the command in a subprocess."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from runs import SPEC, _arrays, _assert_same, _pwactl, _wait_for_step

#: A short run: 6 steps of the 2-D benchmark (a few seconds on one worker).
STEPS = ("--max-steps", 6, "--workers", 1)


def _run(*args, timeout=300):
    return subprocess.run(_pwactl(*args), capture_output=True, text=True, timeout=timeout)


def _synth_resume(spec, out, run_dir, *extra):
    return _run("synth", spec, "-o", out, "--run-dir", run_dir, "--resume", *STEPS, *extra)


def _one_error_line(r):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and lines[0].startswith("pwactl: error: "), r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A plain ``synth`` of the same settings, no --resume."""
    d = tmp_path_factory.mktemp("ref")
    out = d / "ref.h5"
    r = _run("synth", SPEC, "-o", out, *STEPS)
    assert r.returncode == 0, r.stderr
    return _arrays(out)


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "spec.toml"
    shutil.copy(SPEC, path)
    return path


@pytest.mark.parametrize("existing", ["missing", "empty", "spec copy only"])
def test_starts_a_run_when_the_run_dir_is_missing_or_empty(tmp_path, spec, reference, existing):
    out, run_dir = tmp_path / "out.h5", tmp_path / "run"
    if existing != "missing":
        run_dir.mkdir()
    if existing == "spec copy only":  # what a kill between the spec copy and the manifest leaves
        shutil.copy(spec, run_dir / "spec.toml")
    r = _synth_resume(spec, out, run_dir)
    assert r.returncode == 0, r.stderr
    assert f"starting a new run in {run_dir}" in r.stderr
    _assert_same(_arrays(out), reference)
    man = json.loads((run_dir / "manifest.json").read_text())
    assert man["finished"] and man["result"]["file"] == str(out.resolve())


def test_continues_an_interrupted_run_then_does_nothing(tmp_path, spec, reference):
    out, run_dir = tmp_path / "out.h5", tmp_path / "run"
    proc = subprocess.Popen(_pwactl("synth", spec, "-o", out, "--run-dir", run_dir, "--resume",
                                    *STEPS, "--checkpoint-every", 0),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_step(run_dir, proc, 2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 75, err
    assert not out.exists()
    steps_done = json.loads((run_dir / "manifest.json").read_text())["phases"]

    r = _synth_resume(spec, out, run_dir)
    assert r.returncode == 0, r.stderr
    layers = ", ".join(f"{name} {p['steps'] + 1} layers" for name, p in steps_done.items())
    assert f"continuing the run in {run_dir} ({layers} done)" in r.stderr
    _assert_same(_arrays(out), reference)

    # the same command again: the result is there, nothing is computed or written
    before = out.read_bytes(), out.stat().st_mtime_ns, (run_dir / "manifest.json").read_bytes()
    r = _synth_resume(spec, out, run_dir)
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == (f"pwactl: {out} is already the result of the finished run in "
                                f"{run_dir}; nothing to do")
    assert r.stdout == ""
    assert (out.read_bytes(), out.stat().st_mtime_ns,
            (run_dir / "manifest.json").read_bytes()) == before


def test_out_that_is_not_the_runs_result_is_written_again(tmp_path, spec, reference):
    """A finished run whose OUT is missing, or is another file (here: the result of a shorter
    run of the same spec, a real pwactl file with the same spec hash), gets its own result
    written from the stored layers, without the synthesis being run again."""
    out, run_dir = tmp_path / "out.h5", tmp_path / "run"
    assert _synth_resume(spec, out, run_dir).returncode == 0
    other = tmp_path / "other.h5"
    r = _run("synth", spec, "-o", other, "--run-dir", tmp_path / "other.run", "--max-steps", 2,
             "--workers", 1)
    assert r.returncode == 0, r.stderr
    layers = {p.name: p.stat().st_mtime_ns for p in run_dir.glob("p*_layer*.npz")}
    for replace in (lambda: out.unlink(), lambda: shutil.copy(other, out)):
        replace()
        r = _synth_resume(spec, out, run_dir)
        assert r.returncode == 0, r.stderr
        assert f"the run in {run_dir} is finished" in r.stderr and "writing its result" in r.stderr
        assert {p.name: p.stat().st_mtime_ns for p in run_dir.glob("p*_layer*.npz")} == layers
        _assert_same(_arrays(out), reference)
        assert "nothing to do" in _synth_resume(spec, out, run_dir).stderr


def test_refuses_a_run_of_another_spec(tmp_path, spec):
    out, run_dir = tmp_path / "out.h5", tmp_path / "run"
    assert _synth_resume(spec, out, run_dir).returncode == 0
    manifest = (run_dir / "manifest.json").read_bytes()
    result = out.read_bytes()
    edited = tmp_path / "edited.toml"
    edited.write_text(spec.read_text() + "\n# another spec: one more comment line\n")
    line = _one_error_line(_synth_resume(edited, out, run_dir))
    assert f"{run_dir}: holds a run of another spec ({spec}" in line
    assert f"delete {run_dir}" in line
    assert (run_dir / "manifest.json").read_bytes() == manifest and out.read_bytes() == result


def test_refuses_a_run_of_other_settings(tmp_path, spec):
    out, run_dir = tmp_path / "out.h5", tmp_path / "run"
    assert _synth_resume(spec, out, run_dir).returncode == 0
    r = _run("synth", spec, "-o", out, "--run-dir", run_dir, "--resume", "--max-steps", 4,
             "--workers", 1)
    line = _one_error_line(r)
    assert "other settings: max_steps 6 (asked 4)" in line


def test_refuses_a_directory_that_is_not_a_run(tmp_path, spec):
    out, run_dir = tmp_path / "out.h5", tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "notes.txt").write_text("someone's files")
    line = _one_error_line(_synth_resume(spec, out, run_dir))
    assert f"{run_dir}: not a pwactl run directory" in line
    assert sorted(p.name for p in run_dir.iterdir()) == ["notes.txt"] and not out.exists()
    # a damaged manifest: refused too (a requeued job must not loop on it)
    (run_dir / "notes.txt").unlink()
    (run_dir / "manifest.json").write_text('{"format": 1, "spec')
    assert "damaged checkpoint manifest" in _one_error_line(_synth_resume(spec, out, run_dir))


def test_scheduler_file_that_never_appears_is_one_line(tmp_path, spec, monkeypatch):
    """--scheduler-file waits for the file (a job script starts the scheduler just before),
    but not forever.  (The real cluster run is tests/test_slurm.py.)"""
    from click.testing import CliRunner

    from pwactl.cli import main
    import pwactl.parallel

    pytest.importorskip("distributed")
    monkeypatch.setattr(pwactl.parallel, "SCHEDULER_FILE_WAIT", 0.5)
    missing = tmp_path / "scheduler.json"
    r = CliRunner().invoke(main, ["synth", str(spec), "-o", str(tmp_path / "o.h5"),
                                  "--scheduler-file", str(missing)])
    assert r.exit_code == 2
    assert f"{missing}: no dask scheduler file after" in r.output
    assert not (tmp_path / "o.h5").exists() and not (tmp_path / "o.h5.run").exists()


def test_sigterm_to_every_process_of_the_job_exits_75(tmp_path, spec):
    """A preemption signals every process of a job (``scancel --full``), pwactl's worker
    processes and their forkserver included, and the job script passes its own SIGTERM on:
    pwactl still exits 75 with a checkpoint (the forkserver once died of it while workers
    were starting, and pwactl hung), and the same command then finishes the run."""
    out, run_dir = tmp_path / "out.h5", tmp_path / "run"
    args = ("synth", spec, "-o", out, "--run-dir", run_dir, "--resume", "--max-steps", 6,
            "--workers", 2)
    proc = subprocess.Popen(_pwactl(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    _wait_for_step(run_dir, proc, 0)  # the run has started; workers may still be starting
    os.killpg(proc.pid, signal.SIGTERM)
    os.kill(proc.pid, signal.SIGTERM)  # the job script's own
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 75, err
    assert "Traceback" not in err
    r = _run(*args)
    assert r.returncode == 0, r.stderr
    assert "continuing the run" in r.stderr


def test_scheduler_and_scheduler_file_together_are_refused(tmp_path, spec):
    from click.testing import CliRunner

    from pwactl.cli import main

    r = CliRunner().invoke(main, ["synth", str(spec), "-o", str(tmp_path / "o.h5"),
                                  "--scheduler", "tcp://127.0.0.1:1",
                                  "--scheduler-file", str(tmp_path / "s.json")])
    assert r.exit_code == 2
    assert "give --scheduler or --scheduler-file, not both" in r.output


def _interrupted_run(cwd, spec, *args):
    """A run started in ``cwd`` with the given synth arguments, stopped by SIGTERM after
    its first steps (exit 75)."""
    proc = subprocess.Popen(_pwactl("synth", spec, *args, *STEPS, "--checkpoint-every", 0),
                            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_step(cwd / args[args.index("--run-dir") + 1] if "--run-dir" in args
                   else cwd / f"{args[args.index('-o') + 1]}.run", proc, 1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 75, err


def test_resume_from_another_directory_writes_the_runs_own_file(tmp_path, spec, reference):
    """`-o out.h5` typed relative: `pwactl resume` run elsewhere writes that same file, and
    leaves a file of the same name in its own directory alone."""
    here, elsewhere = tmp_path / "here", tmp_path / "elsewhere"
    here.mkdir()
    elsewhere.mkdir()
    _interrupted_run(here, spec, "-o", "out.h5", "--run-dir", "job.run")
    bystander = elsewhere / "out.h5"
    bystander.write_text("not a pwactl file")
    r = subprocess.run(_pwactl("resume", here / "job.run", "--workers", 1), cwd=elsewhere,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert bystander.read_text() == "not a pwactl file"
    _assert_same(_arrays(here / "out.h5"), reference)


def test_a_resumed_file_names_the_spec_as_synth_was_given_it(tmp_path, spec):
    """A run started as `synth ../spec.toml` recorded that path; after a kill and a resume
    from elsewhere the file named the spec by its absolute path (an independent test)."""
    import h5py

    here, elsewhere = tmp_path / "here", tmp_path / "elsewhere"
    here.mkdir()
    elsewhere.mkdir()
    _interrupted_run(here, Path("..") / spec.name, "-o", "out.h5")
    r = subprocess.run(_pwactl("resume", here / "out.h5.run", "--workers", 1), cwd=elsewhere,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with h5py.File(here / "out.h5", "r") as f:
        sources = {bytes(f[g].attrs["source"]).decode() for g in ("spec", "model")}
    assert sources == {"../spec.toml"}


def test_resume_of_a_run_that_recorded_a_relative_path(tmp_path, spec, reference):
    """Older runs recorded OUT as typed.  Beside a run directory of the default name it is
    the file next to it; elsewhere it is unknown, and `resume -o` names it."""
    _interrupted_run(tmp_path, spec, "-o", "out.h5")
    for run_dir, out in ((tmp_path / "out.h5.run", "out.h5"),):
        man = json.loads((run_dir / "manifest.json").read_text())
        man["settings"]["out"] = out
        (run_dir / "manifest.json").write_text(json.dumps(man))
    moved = tmp_path / "moved.run"
    shutil.copytree(tmp_path / "out.h5.run", moved)
    r = _run("resume", moved, "--workers", 1)
    line = _one_error_line(r)
    assert "relative to the directory synth ran in" in line and "-o" in line
    r = _run("resume", moved, "-o", tmp_path / "named.h5", "--workers", 1)
    assert r.returncode == 0, r.stderr
    _assert_same(_arrays(tmp_path / "named.h5"), reference)
    r = subprocess.run(_pwactl("resume", tmp_path / "out.h5.run", "--workers", 1),
                       cwd=tmp_path.parent, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    _assert_same(_arrays(tmp_path / "out.h5"), reference)


@pytest.mark.parametrize("edit", ["files not an object", "elapsed not a number",
                                  "a phase entry not an object"])
def test_resume_of_a_hand_edited_manifest_is_one_line(tmp_path, spec, edit):
    _interrupted_run(tmp_path, spec, "-o", "out.h5")
    path = tmp_path / "out.h5.run" / "manifest.json"
    man = json.loads(path.read_text())
    if edit == "files not an object":
        man["files"] = "x"
    elif edit == "elapsed not a number":
        man["elapsed"] = "soon"
    else:
        man["phases"][next(iter(man["phases"]))] = 5
    path.write_text(json.dumps(man))
    line = _one_error_line(_run("resume", tmp_path / "out.h5.run", "--workers", 1))
    assert "damaged checkpoint" in line


def test_a_scheduler_address_that_is_no_address_is_one_line(tmp_path, spec):
    pytest.importorskip("distributed")
    line = _one_error_line(_run("synth", spec, "-o", tmp_path / "o.h5",
                                "--scheduler", "notanaddress:xx"))
    assert "--scheduler 'notanaddress:xx': not a scheduler address" in line
    assert not (tmp_path / "o.h5").exists()


def test_sigterm_while_waiting_for_the_scheduler_file_exits_75_at_once(tmp_path, spec):
    """The wait for a scheduler file (or its first worker) ignored SIGTERM for up to 120 s,
    longer than SLURM's KillWait: now it exits 75 at once, with nothing computed."""
    pytest.importorskip("distributed")
    proc = subprocess.Popen(_pwactl("synth", spec, "-o", tmp_path / "o.h5",
                                    "--scheduler-file", tmp_path / "never.json"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)  # past the imports, in the wait
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 75, err
    assert time.monotonic() - t0 < 20
    assert "waiting for the dask scheduler" in err and "Traceback" not in err
    assert not (tmp_path / "o.h5").exists()


@pytest.mark.parametrize("address", ['"foo:bar"', "5"])
def test_a_scheduler_file_whose_address_is_no_address_is_one_line(tmp_path, spec, address):
    """It was a traceback and exit 1 (an independent test)."""
    pytest.importorskip("distributed")
    f = tmp_path / "s.json"
    f.write_text(f'{{"address": {address}}}')
    line = _one_error_line(_run("synth", spec, "-o", tmp_path / "o.h5", "--scheduler-file", f))
    assert f"{f}: its address is not a scheduler address" in line


def test_a_scheduler_lost_before_its_first_worker_exits_75(tmp_path, spec):
    """pwactl waited out the 120 s for a worker, then said exit 2 "no worker": a crashed
    scheduler is a lost cluster, which a batch job requeues (exit 75)."""
    pytest.importorskip("distributed")
    f = tmp_path / "s.json"
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                              "--scheduler-file", str(f), "--port", "0",
                              "--dashboard-address", ":0"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    try:
        proc = subprocess.Popen(_pwactl("synth", spec, "-o", tmp_path / "o.h5",
                                        "--scheduler-file", f),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(300):  # the client connected: it waits for a worker now
            if f.exists() and sched.poll() is None and proc.poll() is None:
                time.sleep(4.0)
                break
            time.sleep(0.1)
        sched.terminate()
        sched.wait(timeout=30)
        _, err = proc.communicate(timeout=90)
    finally:
        if sched.poll() is None:
            sched.kill()
    assert proc.returncode == 75, err
    assert "was lost while waiting for a worker" in err and "Traceback" not in err
