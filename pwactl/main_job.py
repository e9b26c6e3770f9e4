"""The main job as one library call: synthesis, the explicit law, the result file.

:func:`build` is what ``pwactl synth`` does and :func:`resume_build` what ``pwactl resume``
does; the commands only parse options and print.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from pwactl.errors import CheckpointError, Interrupted
from pwactl.files import check_output_path
from pwactl.parallel import StopFlag, StopRequested, make_executor, stop_reason

__all__ = ["Build", "build", "resume_build"]


@dataclass(frozen=True, eq=False)
class Build:
    """What a build produced: the layers, the law of every phase, the file written.
    ``result`` and ``laws`` are None when ``resume=True`` found OUT already written."""

    result: object  # pwactl.results.SynthesisResult
    laws: dict  # phase name -> pwactl.law.table.PiecewiseAffineLaw
    out: Path


def build(spec, out, *, run_dir=None, resume=False, max_steps=None, max_regions=None,
          time_limit=None, checkpoint_every=300.0, workers=None, scheduler=None,
          scheduler_file=None, progress=False, executor=None) -> Build:
    """Synthesize every phase of a spec, compute the explicit law, write the result file.

    Parameters
    ----------
    spec : path or pwactl.model.Problem
        The TOML spec (or a problem already loaded).
    out : path
        The HDF5 result file (written atomically).
    run_dir : path, optional
        Checkpoint directory (default ``OUT.run``); a killed run resumes from it.
    resume : bool
        The command of a requeued batch job (``pwactl synth --resume``): continue the run
        in ``run_dir`` when it holds one of this spec, start one when it is empty or
        missing, return at once when ``out`` already is its result; a run of another spec
        or other settings is refused (:class:`~pwactl.errors.CheckpointError`).  Needs the
        spec as a path (its bytes are the run's identity).
    max_steps, max_regions, time_limit, checkpoint_every
        As for :func:`pwactl.reach.synthesize`.
    workers : int, optional
        Local worker processes (default: all cores; 1 = in-process).
    scheduler, scheduler_file : optional
        A dask.distributed scheduler address, or its scheduler file (HPC clusters).
    progress : bool or pwactl.reach.Progress
        Progress on stderr.
    executor : optional
        An executor of :func:`pwactl.parallel.make_executor` to use (the caller closes it).

    Returns
    -------
    Build

    Raises
    ------
    pwactl.errors.Interrupted
        On SIGTERM/SIGINT, after a valid checkpoint (``pwactl resume`` continues).
    """
    from pwactl.law.region_law import LawDuringSynthesis
    from pwactl.reach import Progress, synthesize
    from pwactl.spec import load_spec

    check_output_path(out, inputs=(spec,))
    run_dir = Path(run_dir or f"{out}.run")
    if resume:
        from pwactl.reach.run_plan import plan_run

        if not isinstance(spec, (str, Path)):
            raise TypeError("build(resume=True) needs the spec's path")
        plan = plan_run(spec, out, run_dir, {"max_steps": max_steps,
                                             "max_regions": max_regions,
                                             "time_limit": time_limit})
        prog = progress if isinstance(progress, Progress) else Progress(bool(progress))
        prog.say(plan.message)
        if plan.action == "done":
            return Build(None, None, Path(out))
        if plan.action == "continue":
            return resume_build(run_dir, out=out, workers=workers, scheduler=scheduler,
                                scheduler_file=scheduler_file, progress=progress,
                                executor=executor)
    with _executor(executor, workers, scheduler, scheduler_file) as ex:
        problem = load_spec(spec) if isinstance(spec, (str, Path)) else spec
        law_work = LawDuringSynthesis()
        result = synthesize(problem, max_steps=max_steps, max_regions=max_regions,
                            time_limit=time_limit, run_dir=run_dir,
                            checkpoint_every=checkpoint_every, progress=progress, out=out,
                            side_work=law_work, executor=ex)
        return _law_and_file(result, Path(out), run_dir, ex, law_work, progress)


def resume_build(run_dir, *, out=None, workers=None, scheduler=None, scheduler_file=None,
                 progress=False, executor=None) -> Build:
    """Continue the interrupted build in ``run_dir`` and write its result file (``out``,
    default the file the run was started for).

    The same arrays as an uninterrupted :func:`build`.  Refuses
    (:class:`~pwactl.errors.CheckpointError`) a changed spec, another major version or a
    damaged checkpoint.
    """
    from pwactl.law.region_law import LawDuringSynthesis
    from pwactl.reach import resume
    from pwactl.reach.checkpoint import RunDirectory
    from pwactl.version import __version__

    if out is None:  # known before any work: the manifest, validated as resume() does
        stored = RunDirectory.open(run_dir, __version__).manifest["settings"].get("out")
        out = _stored_result_path(Path(run_dir), stored)
    check_output_path(out)
    with _executor(executor, workers, scheduler, scheduler_file) as ex:
        law_work = LawDuringSynthesis()  # the law of the layers this session computes
        result, _ = resume(run_dir, progress=progress, side_work=law_work, executor=ex)
        return _law_and_file(result, Path(out), Path(run_dir), ex, law_work, progress)


def _stored_result_path(run_dir, stored):
    """The result file a run was started for.  Runs record it absolute; a path recorded
    relative (by older runs) is relative to wherever synth ran, so it is taken only beside a
    run directory of the default name ``OUT.run``."""
    if not stored:
        raise CheckpointError(f"{run_dir}: the manifest names no result file")
    path = Path(stored)
    if path.is_absolute():
        return path
    if run_dir.name == f"{path.name}.run":
        return run_dir.parent / path.name
    raise CheckpointError(f"{run_dir}: the manifest names the result file {stored!r} relative to "
                          "the directory synth ran in, which is not known here; name it with -o")


class _executor:
    """The given executor, or one made (and closed) here; made before anything else, so
    that local workers start while the spec loads.  Killed when left by an exception."""

    def __init__(self, given, workers, scheduler, scheduler_file):
        self.given = given
        self.ex = given or make_executor(workers, scheduler, scheduler_file)

    def __enter__(self):
        return self.ex

    def __exit__(self, exc_type, exc, tb):
        if self.given is None:
            self.ex.close(kill=exc_type is not None)
        return False


def _law_and_file(result, out, run_dir, executor, law_work, progress):
    """The law of every piece not solved during the synthesis, then the file, recorded in
    the run directory as the run's result (what ``resume=True`` checks)."""
    from pwactl.law.region_law import explicit_laws, unsolved_pieces
    from pwactl.reach import Progress
    from pwactl.reach.run_plan import record_result
    from pwactl.store.writer import write_result

    prog = progress if isinstance(progress, Progress) else Progress(bool(progress))
    left = unsolved_pieces(result, law_work.solved)
    pieces = ", ".join(f"{ph.phase} {ph.n_pieces}" for ph in result.phases)
    done = sum(ph.n_pieces for ph in result.phases) - left
    forms = sorted({"clipped QP minimisers" if result.problem.phase(ph.phase).synthesis.law
                    == "clipped" else "mp-QPs" for ph in result.phases})
    prog.note(f"law: {' and '.join(forms)} of the pieces ({pieces}"
              + (f"; {done} solved during the synthesis" if done else "") + ")")
    t0 = time.monotonic()
    with StopFlag() as stop:
        try:
            laws = explicit_laws(result.problem, result, executor=executor if left else None,
                                 solved=law_work.solved,
                                 should_stop=lambda: stop.signalled is not None)
        except StopRequested as stopped:
            raise Interrupted(f"interrupted by {stop_reason(stop, stopped)} while computing the law; "
                              f"checkpoint in {run_dir}; resume with: pwactl resume {run_dir}"
                              ) from None
        sizes = ", ".join(f"{name} {len(law)}" for name, law in laws.items())
        prog.note(f"law: {sizes} law regions ({time.monotonic() - t0:.1f} s)")
        write_result(out, result, laws)
        record_result(run_dir, out)
    return Build(result, laws, out)
