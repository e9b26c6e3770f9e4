"""``pwactl synth SPEC -o OUT.h5``: synthesize every phase, compute the law, write the result."""

from __future__ import annotations

import signal
import sys
import threading

import click

#: Exit code of a run stopped by SIGTERM/SIGINT with a valid checkpoint (EX_TEMPFAIL).
EXIT_INTERRUPTED = 75

#: Local worker processes per core at most (``--workers``); more only oversubscribe the
#: machine, and 10^5 of them exhausted its memory.  Larger pools run under ``--scheduler``.
WORKERS_PER_CORE = 4


def local_workers(ctx, param, value):
    """``--workers`` callback: at most :data:`WORKERS_PER_CORE` per core of this machine."""
    import os

    limit = WORKERS_PER_CORE * (os.cpu_count() or 1)
    if value is not None and value > limit:
        raise click.BadParameter(f"{value} is more than {WORKERS_PER_CORE} local processes per "
                                 f"core ({limit} here); a dask scheduler (--scheduler) takes "
                                 "more", ctx=ctx, param=param)
    return value


def finite_seconds(ctx, param, value):
    """Callback of a duration option: a finite number (FloatRange lets NaN through)."""
    import math

    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"expected a finite number of seconds, got {value}", ctx=ctx,
                                 param=param)
    return value


def run_or_exit(ctx, fn):
    """Run ``fn`` with SIGTERM/SIGINT turned into a stop flag for the whole command (the
    synthesis and the law poll it; a signal during start-up is seen by the synthesis' first
    poll, one during the exit kills nothing); on :class:`~pwactl.errors.Interrupted` print
    the resume hint and exit 75."""
    from pwactl.errors import Interrupted
    from pwactl.parallel import StopFlag

    try:
        with StopFlag():
            return fn()
    except Interrupted as exc:
        click.echo(f"pwactl: {exc}", err=True)
        sys.stderr.flush()
        ctx.exit(EXIT_INTERRUPTED)
    finally:
        # the command is ending: a batch system's second SIGTERM (scancel --full signals
        # every process of the job, the job script passes its own on) must not turn the
        # exit status into a death by signal while the interpreter tears down
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                signal.signal(sig, signal.SIG_IGN)


def scheduler_option(fn):
    """``--scheduler ADDRESS`` and ``--scheduler-file PATH``, shared by synth and resume."""
    fn = click.option("--scheduler-file", type=click.Path(dir_okay=False), metavar="PATH",
                      help="dask.distributed scheduler file (written by `dask scheduler "
                           "--scheduler-file PATH`); waits for it and a first worker.")(fn)
    return click.option("--scheduler", metavar="ADDRESS",
                        help="dask.distributed scheduler address.")(fn)


def report(built):
    """The per-step table and the file written; a warning for a phase whose target no
    state reaches."""
    from pwactl.reach import format_table
    from pwactl.reach.progress import unreachable_text

    if built.result is None:  # --resume: OUT already is the run's result
        return
    click.echo(format_table(built.result, built.laws))
    click.echo(f"wrote {built.out}")
    for ph in built.result.phases:
        if ph.unreachable:
            click.echo(f"pwactl: warning: {unreachable_text(ph.phase)}", err=True)


@click.command("synth")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "out", required=True, type=click.Path(dir_okay=False),
              help="Result file (HDF5) to write.")
@click.option("--run-dir", type=click.Path(file_okay=False),
              help="Checkpoint directory (default: OUT + '.run').")
@click.option("--resume", "resume_run", is_flag=True,
              help="Continue the run in the run directory if it holds one of SPEC (start one "
                   "if it is empty or missing; exit 0 at once if OUT is its finished result; "
                   "refuse a run of another spec): the command of a requeued batch job.")
@click.option("--max-steps", type=click.IntRange(min=1), help="Override every phase's max_steps.")
@click.option("--max-regions", type=click.IntRange(min=1),
              help="Override every phase's max_regions: stop after the step that reaches at least "
                   "this many pieces (not law regions).")
@click.option("--time-limit", type=click.FloatRange(min=0, min_open=True), callback=finite_seconds,
              help="Wall-time budget of the whole run in seconds (counted across resumes).")
@click.option("--checkpoint-every", type=click.FloatRange(min=0), default=300.0,
              callback=finite_seconds,
              show_default=True, help="Seconds between checkpoints inside a long step.")
@click.option("--workers", type=click.IntRange(min=1), callback=local_workers,
              help="Local worker processes (default: all cores).")
@scheduler_option
@click.pass_context
def command(ctx, spec, out, run_dir, resume_run, max_steps, max_regions, time_limit,
            checkpoint_every, workers, scheduler, scheduler_file):
    """Synthesize the minimum-time layers of every phase of SPEC, then the explicit law."""
    from pwactl.main_job import build

    report(run_or_exit(ctx, lambda: build(
        spec, out, run_dir=run_dir, resume=resume_run, max_steps=max_steps,
        max_regions=max_regions, time_limit=time_limit, checkpoint_every=checkpoint_every,
        workers=workers, scheduler=scheduler, scheduler_file=scheduler_file, progress=True)))
