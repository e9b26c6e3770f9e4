"""``pwactl resume RUN_DIR``: continue an interrupted ``pwactl synth`` and write its result."""

from __future__ import annotations

import click

from .synth import local_workers, report, run_or_exit, scheduler_option


@click.command("resume")
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("-o", "--output", "out", type=click.Path(dir_okay=False),
              help="Result file to write (default: the one the run was started for).")
@click.option("--workers", type=click.IntRange(min=1), callback=local_workers,
              help="Local worker processes (default: all cores).")
@scheduler_option
@click.pass_context
def command(ctx, run_dir, out, workers, scheduler, scheduler_file):
    """Continue the run in RUN_DIR (same spec, same settings) and write its result file."""
    from pwactl.main_job import resume_build

    report(run_or_exit(ctx, lambda: resume_build(run_dir, out=out, workers=workers,
                                                 scheduler=scheduler,
                                                 scheduler_file=scheduler_file,
                                                 progress=True)))
