"""``pwactl synth`` as a user runs it: exit codes, the result file, the printed table."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

import pwactl
from pwactl.cli import main

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "double_integrator.toml"


def test_synth_writes_a_loadable_result(tmp_path):
    out = tmp_path / "di.h5"
    r = CliRunner().invoke(main, ["synth", str(SPEC), "-o", str(out), "--max-steps", "3",
                                  "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "step" in r.output and "wrote" in r.output
    ctrl = pwactl.load(out)
    for name, pl in ctrl.layers.items():
        assert len(pl.layers) - 1 <= 3
        assert pl.stop_reason in ("max_steps", "converged", "covers", "max_regions")
    assert (tmp_path / "di.h5.run" / "manifest.json").exists()


def test_synth_bad_input_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 1\n")
    r = CliRunner().invoke(main, ["synth", str(bad), "-o", str(tmp_path / "x.h5")])
    assert r.exit_code == 2
    r = CliRunner().invoke(main, ["resume", str(tmp_path / "nowhere")])
    assert r.exit_code == 2 and "not a pwactl run directory" in r.output


def test_synth_starts_workers_first_yet_a_bad_spec_is_one_line_and_leaves_no_worker(tmp_path,
                                                                                   live_workers):
    """``pwactl synth`` starts its worker processes before it reads the spec (they import
    while the spec loads): a bad spec still exits 2 with one line, writes nothing and
    leaves no worker process behind."""
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 1\n")
    out = tmp_path / "x.h5"
    r = CliRunner().invoke(main, ["synth", str(bad), "-o", str(out), "--workers", "2"])
    assert r.exit_code == 2 and r.output.count("\n") == 1 and "pwactl: error:" in r.output
    assert not out.exists() and not (tmp_path / "x.h5.run").exists()
    assert live_workers() == []


def test_a_subcommand_imports_only_what_it_needs():
    """Subcommands load lazily: ``pwactl synth`` does not import the mp-QP kernels (numba),
    the result file (h5py) or the simulator before it runs."""
    heavy = ("numba", "h5py", "pwactl.mpqp", "pwactl.sim", "pwactl.verify")
    code = ("import sys; from pwactl.cli import main; main.get_command(None, 'synth'); "
            f"print([m for m in {heavy!r} if m in sys.modules])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]"
    r = CliRunner().invoke(main, ["--help"])
    for name in ("check", "eval", "export", "inspect", "mpqp", "resume", "simulate", "synth",
                 "verify"):
        assert f"  {name} " in r.output


def _openblas_threads(env_value):
    """OpenBLAS threads of a fresh process that imports the command (numpy and scipy's BLAS
    loaded after it), with OPENBLAS_NUM_THREADS unset or set to ``env_value``."""
    import json
    import os

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if env_value is not None:
        env["OPENBLAS_NUM_THREADS"] = env_value
    code = ("import json, pwactl.cli, scipy.linalg, threadpoolctl; print(json.dumps("
            "[i['num_threads'] for i in threadpoolctl.threadpool_info() "
            "if i['internal_api'] == 'openblas']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                       env=env)
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_command_runs_one_openblas_thread_unless_the_environment_asks_for_more():
    """``pwactl`` sets OPENBLAS_NUM_THREADS=1 before numpy loads (pool threads spin after
    calls, taking CPU from the workers); a value in the environment is kept."""
    import os

    threads = _openblas_threads(None)
    if not threads:
        pytest.skip("numpy/scipy do not use OpenBLAS here")
    assert threads == [1] * len(threads)
    if (os.cpu_count() or 1) >= 2:
        assert _openblas_threads("2") == [2] * len(threads)


def test_an_unreachable_target_is_a_warning_that_says_why(tmp_path):
    """A target no state of X reaches under U: the file is written (an empty law), exit 0,
    and stderr says so instead of silence."""
    spec = Path(__file__).parent / "specs" / "unreachable_target.toml"
    out = tmp_path / "u.h5"
    r = subprocess.run([sys.executable, "-c", "from pwactl.cli import main; main()", "synth",
                        str(spec), "-o", str(out), "--workers", "1"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "pwactl: warning: phase reach: the target is unreachable" in r.stderr
    assert "under U" in r.stderr
    ctrl = pwactl.load(out)
    assert sum(len(L) for L in ctrl.layers["reach"].layers[1:]) == 0


@pytest.mark.parametrize("args, says", [
    (["synth", str(SPEC), "-o", "{tmp}/o.h5", "--workers", "0"], "--workers"),
    (["synth", str(SPEC), "-o", "{tmp}/o.h5", "--workers", "100000"], "local processes per core"),
    (["synth", str(SPEC), "-o", "{tmp}/o.h5", "--time-limit", "nan"], "finite number"),
    (["synth", str(SPEC), "-o", "{tmp}/o.h5", "--checkpoint-every", "inf"], "finite number"),
    (["synth", "{tmp}", "-o", "{tmp}/o.h5"], "is a directory"),
    (["verify", "{tmp}/missing.h5", "--workers", "two"], "--workers"),
    (["no-such-command"], "No such command"),
    (["synth", str(SPEC), "-o", "{tmp}/o.h5", "--max-steps", "0"], "--max-steps"),
    (["synth", str(SPEC), "-o", "{tmp}/o.h5", "--time-limit", "0"], "--time-limit"),
    (["synth", str(SPEC), "-o", "{tmp}/afile/o.h5"], "afile is a file, not a directory"),
    (["synth", str(SPEC), "-o", "{tmp}/o.h5", "--run-dir", "{tmp}/afile/run"],
     "cannot make the run directory"),
])
def test_usage_errors_are_one_line_with_exit_2(tmp_path, args, says):
    """A bad option or argument gets what a bad spec gets: one line, exit 2, nothing run."""
    (tmp_path / "afile").write_text("in the way")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    r = subprocess.run([sys.executable, "-c", "from pwactl.cli import main; main()", *argv],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pwactl: error: ") and says in lines[0], r.stderr
    assert not (tmp_path / "o.h5").exists() and not (tmp_path / "o.h5.run").exists()


def test_output_that_is_the_spec_is_refused(tmp_path):
    """`synth x.toml -o x.toml` replaced the spec with HDF5 (an independent test)."""
    spec = tmp_path / "x.toml"
    spec.write_text(SPEC.read_text())
    r = subprocess.run([sys.executable, "-c", "from pwactl.cli import main; main()", "synth",
                        "x.toml", "-o", "./x.toml"], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path)
    assert r.returncode == 2 and "is the input x.toml" in r.stderr, r.stderr
    assert spec.read_text() == SPEC.read_text() and not (tmp_path / "x.toml.run").exists()


def test_a_run_dir_with_other_files_is_refused(tmp_path):
    """`--run-dir .` in a folder holding the user's own spec.toml replaced it with the run's
    spec copy (an independent test); a stray manifest.json was called an unfinished run."""
    mine = tmp_path / "spec.toml"
    mine.write_text("my own notes")
    r = subprocess.run([sys.executable, "-c", "from pwactl.cli import main; main()", "synth",
                        str(SPEC), "-o", str(tmp_path / "o.h5"), "--run-dir", str(tmp_path),
                        "--workers", "1"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "holds files and no pwactl run" in r.stderr, r.stderr
    assert mine.read_text() == "my own notes"
    mine.unlink()
    (tmp_path / "manifest.json").write_text('{"some": "thing"}')
    r = subprocess.run([sys.executable, "-c", "from pwactl.cli import main; main()", "synth",
                        str(SPEC), "-o", str(tmp_path / "o.h5"), "--run-dir", str(tmp_path),
                        "--workers", "1"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "is not a pwactl run's" in r.stderr, r.stderr
