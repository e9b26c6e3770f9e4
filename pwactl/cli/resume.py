"""``pwactl resume RUN_DIR``: continue an interrupted ``pwactl synth`` and write its result."""

from __future__ import annotations

import click

from .synth import (finish_interruptible, run_executor, run_or_exit, scheduler_option,
                    stop_on_signal)


@click.command("resume")
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--workers", type=click.IntRange(min=1),
              help="Local worker processes (default: all cores).")
@scheduler_option
@click.pass_context
def command(ctx, run_dir, workers, scheduler, scheduler_file):
    """Continue the run in RUN_DIR (same spec, same settings) and write its result file."""
    with stop_on_signal(ctx, run_dir):
        _resume(ctx, run_dir, workers, scheduler, scheduler_file)


def _resume(ctx, run_dir, workers, scheduler, scheduler_file):
    with run_executor(workers, scheduler, scheduler_file, ctx) as executor:
        from pwactl.errors import CheckpointError
        from pwactl.law.region_law import LawDuringSynthesis
        from pwactl.reach import resume

        law_work = LawDuringSynthesis()  # the law of the layers this session computes
        result, manifest = run_or_exit(ctx, lambda: resume(run_dir, progress=True,
                                                           side_work=law_work,
                                                           executor=executor))
        out = manifest.get("settings", {}).get("out")
        if not out:
            raise CheckpointError(f"{run_dir}: the manifest names no result file")
        run_or_exit(ctx, lambda: finish_interruptible(result, out, run_dir, executor, law_work))
