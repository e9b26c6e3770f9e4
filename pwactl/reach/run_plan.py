"""What ``pwactl synth --resume`` does with its run directory: start, continue, or nothing.

A batch job that is requeued runs the same command again; :func:`plan_run` decides from
the run directory's manifest and the result file what that command must do, and refuses
a directory that holds another spec's run.  :func:`record_result` writes into a finished
run's manifest the SHA-256 of the result file written from it, which is how a later
:func:`plan_run` knows that file is the run's result (and not an older or foreign file).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from pwactl.errors import CheckpointError

from pwactl.files import atomic_write

from .checkpoint import FORMAT_VERSION, MANIFEST, SPEC_COPY

__all__ = ["RunPlan", "plan_run", "record_result", "COMPARED_SETTINGS"]

#: Settings that change a run's arrays: a run is continued only under the same values.
#: (``checkpoint_every`` changes when checkpoints are written, not what is computed; the
#: run's own value is kept.  ``out`` may differ: the result goes to the file named now.)
COMPARED_SETTINGS = ("max_steps", "max_regions", "time_limit")


@dataclass(frozen=True)
class RunPlan:
    """``action`` is ``"start"`` (a new run in ``run_dir``), ``"continue"`` (resume the run
    in ``run_dir``, finished or not, and write ``out``) or ``"done"`` (``out`` is the
    finished run's result: nothing to do); ``message`` says which, in one line."""

    action: str
    run_dir: Path
    out: Path
    message: str


def _sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _only_leftovers(run_dir: Path) -> bool:
    """True when ``run_dir`` holds nothing but what a run's creation leaves before its
    first manifest (the spec copy, temporary files of :func:`atomic_write`)."""
    return all(f.name == SPEC_COPY or (f.name.startswith(".") and ".tmp" in f.name)
               for f in run_dir.iterdir())


def _progress(manifest: dict) -> str:
    phases = manifest.get("phases") or {}
    done = [f"{name} {info.get('steps', -1) + 1} layers" for name, info in phases.items()]
    return ", ".join(done) if done else "no layer yet"


def plan_run(spec_path, out, run_dir, settings: dict) -> RunPlan:
    """Decide what ``pwactl synth SPEC -o OUT --run-dir DIR --resume`` does.

    Parameters
    ----------
    spec_path : path
        The spec the command names (its bytes' SHA-256 is the run's identity).
    out : path
        The result file the command writes.
    run_dir : path
        The run directory (may be missing).
    settings : dict
        The command's ``max_steps``, ``max_regions`` and ``time_limit`` (None = the spec's).

    Raises
    ------
    CheckpointError
        One line: ``run_dir`` holds a run of another spec or other settings, is not a run
        directory but not empty, or its manifest is unreadable.
    """
    spec_path, out, run_dir = Path(spec_path), Path(out), Path(run_dir)
    try:
        spec_hash = hashlib.sha256(spec_path.read_bytes()).hexdigest()
    except OSError as exc:
        raise CheckpointError(f"{spec_path}: cannot read the spec: {exc.strerror or exc}") \
            from None
    if not run_dir.exists():
        return RunPlan("start", run_dir, out, f"starting a new run in {run_dir}")
    if not run_dir.is_dir():
        raise CheckpointError(f"{run_dir}: run directory path exists and is not a directory")
    mpath = run_dir / MANIFEST
    if not mpath.exists():
        if _only_leftovers(run_dir):
            return RunPlan("start", run_dir, out, f"starting a new run in {run_dir}")
        raise CheckpointError(f"{run_dir}: not a pwactl run directory (no {MANIFEST}) and not "
                              f"empty; give another --run-dir or empty it")
    try:
        manifest = json.loads(mpath.read_text())
        if not isinstance(manifest, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{mpath}: damaged checkpoint manifest ({exc}); delete {run_dir} "
                              f"to start again") from None
    if manifest.get("format") != FORMAT_VERSION or "spec_hash" not in manifest:
        raise CheckpointError(f"{mpath}: not a run directory of this pwactl (format "
                              f"{manifest.get('format')!r}); delete {run_dir} to start again")
    if manifest["spec_hash"] != spec_hash:
        source = manifest.get("source") or "another spec"
        raise CheckpointError(
            f"{run_dir}: holds a run of another spec ({source}, SHA-256 "
            f"{manifest['spec_hash'][:12]}...; {spec_path} is {spec_hash[:12]}...); give "
            f"another --run-dir, or delete {run_dir} to start this spec's run")
    ran = manifest.get("settings") or {}
    differ = [f"{key} {ran.get(key)} (asked {settings.get(key)})" for key in COMPARED_SETTINGS
              if ran.get(key) != settings.get(key)]
    if differ:
        raise CheckpointError(f"{run_dir}: holds a run of {spec_path} with other settings: "
                              f"{', '.join(differ)}; repeat the run's settings, or delete "
                              f"{run_dir} to start a new run")
    if manifest.get("finished"):
        result = manifest.get("result") or {}
        if out.is_file() and result.get("sha256") and _sha256_file(out) == result["sha256"]:
            return RunPlan("done", run_dir, out,
                           f"{out} is already the result of the finished run in {run_dir}; "
                           f"nothing to do")
        return RunPlan("continue", run_dir, out,
                       f"the run in {run_dir} is finished ({_progress(manifest)}); writing "
                       f"its result {out}")
    return RunPlan("continue", run_dir, out,
                   f"continuing the run in {run_dir} ({_progress(manifest)} done)")


def record_result(run_dir, out) -> None:
    """Record in the finished run's manifest that ``out`` (as it is now) is its result."""
    run_dir, out = Path(run_dir), Path(out)
    mpath = run_dir / MANIFEST
    manifest = json.loads(mpath.read_text())
    if not manifest.get("finished"):
        raise CheckpointError(f"{run_dir}: the run is not finished; no result to record")
    manifest["result"] = {"file": str(out.resolve()), "sha256": _sha256_file(out)}
    atomic_write(mpath, json.dumps(manifest, indent=1, sort_keys=True).encode())
