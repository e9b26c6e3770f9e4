"""``pwactl synth SPEC -o OUT.h5``: synthesize every phase, compute the law, write the result."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

import click

#: Exit code of a run stopped by SIGTERM/SIGINT with a valid checkpoint (EX_TEMPFAIL).
EXIT_INTERRUPTED = 75
#: Seconds ``--scheduler-file`` waits for the file to appear and then for a first dask
#: worker to connect (a job script starts the scheduler and the workers just before pwactl).
SCHEDULER_FILE_WAIT = 120.0
#: After the first worker, seconds without another one connecting before the run starts.
WORKERS_SETTLE = 2.0


def scheduler_option(fn):
    """``--scheduler ADDRESS`` and ``--scheduler-file PATH``, shared by synth and resume."""
    fn = click.option("--scheduler-file", type=click.Path(dir_okay=False), metavar="PATH",
                      help="dask.distributed scheduler file (written by `dask scheduler "
                           "--scheduler-file PATH`); waits for it and a first worker.")(fn)
    return click.option("--scheduler", metavar="ADDRESS",
                        help="dask.distributed scheduler address.")(fn)


def _names_a_scheduler(path):
    """True once the scheduler file is there and complete (JSON with an ``address``)."""
    import json

    try:
        with open(path) as fh:
            return "address" in json.load(fh)
    except (OSError, ValueError, TypeError):
        return False


def connect_scheduler_file(ctx, path, wait=None):
    """A ``distributed.Client`` of the scheduler named in the scheduler file ``path``,
    once the file exists and a worker has connected; one line and exit 2 when either
    does not happen within ``wait`` seconds (dask itself would wait for the file forever)."""
    import os
    import time

    try:
        from distributed import Client
    except ImportError:
        click.echo("pwactl: error: --scheduler-file needs dask.distributed: "
                   "pip install 'pwactl[dist]'", err=True)
        ctx.exit(2)
    wait = SCHEDULER_FILE_WAIT if wait is None else wait
    deadline = time.monotonic() + wait
    while not _names_a_scheduler(path):
        if time.monotonic() > deadline:
            click.echo(f"pwactl: error: {path}: no dask scheduler file after {wait:.0f} s (start "
                       f"`dask scheduler --scheduler-file {path}` first)", err=True)
            ctx.exit(2)
        time.sleep(0.1)
    try:
        client = Client(scheduler_file=path, timeout=max(1.0, deadline - time.monotonic()))
    except (OSError, TimeoutError) as exc:
        click.echo(f"pwactl: error: {path}: the scheduler it names does not answer ({exc})",
                   err=True)
        ctx.exit(2)
    try:
        client.wait_for_workers(1, timeout=max(1.0, deadline - time.monotonic()))
    except TimeoutError:
        client.close()
        click.echo(f"pwactl: error: {path}: no dask worker connected to the scheduler within "
                   f"{wait:.0f} s", err=True)
        ctx.exit(2)
    # workers started together (one `srun`) connect within a second or so of each other:
    # wait for them, so that the batches are sized for all of them (not needed for the result)
    count, since = 0, time.monotonic()
    while time.monotonic() - since < WORKERS_SETTLE and time.monotonic() < deadline:
        now = len(client.scheduler_info().get("workers", {}))
        if now != count:
            count, since = now, time.monotonic()
        time.sleep(0.2)
    return client


def _without_stop_signals(fn, *args):
    """``fn(*args)`` with SIGTERM/SIGINT blocked (held, not lost: delivered after).  The
    local workers' forkserver, forked or started here, inherits the blocked signals, so a
    SIGTERM to every process of a batch job (``scancel --full``, a preemption) does not kill
    it while it still has workers to start; the workers ignore those signals themselves."""
    if threading.current_thread() is not threading.main_thread():
        return fn(*args)
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT})
    try:
        return fn(*args)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def run_executor(workers, scheduler, scheduler_file=None, ctx=None):
    """The executor of a ``synth`` or ``resume`` run, made before anything else: the local
    workers' forkserver imports numpy, scipy and the mp-QP kernels (about a second) while
    this process imports the library and loads the spec, instead of after.  Closed at the
    end (running workers killed when the block is left by an exception or an exit).
    ``scheduler_file`` (``--scheduler-file``) is turned into a ``distributed.Client`` here
    and closed after the executor."""
    from pwactl.law.region_law import LawDuringSynthesis
    from pwactl.reach.executor import make_executor

    client = None
    if scheduler_file is not None:
        if scheduler is not None:
            click.echo("pwactl: error: give --scheduler or --scheduler-file, not both", err=True)
            ctx.exit(2)
        client = scheduler = connect_scheduler_file(ctx, scheduler_file)
    try:
        executor = _without_stop_signals(make_executor, workers, scheduler,
                                         LawDuringSynthesis.preload)
        ok = False
        try:
            yield executor
            ok = True
        finally:
            executor.close(kill=not ok)
    finally:
        if client is not None:
            client.close(timeout=5)


def finish(result, out, executor, echo_table=True, law_work=None):
    """Compute the explicit law of every phase (on the run's ``executor``; the pieces that
    ``law_work``, a :class:`~pwactl.law.region_law.LawDuringSynthesis`, solved during the
    synthesis are taken from it), write ``out`` and print the diagnostics table."""
    import time

    from pwactl.law.region_law import explicit_laws, unsolved_pieces
    from pwactl.reach import format_table
    from pwactl.store.writer import write_result

    solved = law_work.solved if law_work is not None else None
    left = unsolved_pieces(result, solved)
    pieces = ", ".join(f"{ph.phase} {ph.n_regions}" for ph in result.phases)
    done = sum(ph.n_regions for ph in result.phases) - left
    click.echo(f"law: mp-QPs of the pieces ({pieces}"
               + (f"; {done} solved during the synthesis" if done else "") + ") ...",
               err=True)
    t0 = time.monotonic()
    laws = explicit_laws(result.problem, result, executor=executor if left else None,
                         solved=solved)
    sizes = ", ".join(f"{name} {len(law)}" for name, law in laws.items())
    click.echo(f"law: {sizes} regions ({time.monotonic() - t0:.1f} s)", err=True)
    write_result(out, result, laws)
    if echo_table:
        click.echo(format_table(result))
    click.echo(f"wrote {out}")


class interrupt_to_resume:
    """While the law is computed and written: SIGTERM/SIGINT raise
    :class:`~pwactl.errors.Interrupted` naming the resume command (the run directory
    already holds every layer; ``pwactl resume`` recomputes the law and writes the file)."""

    def __init__(self, run_dir):
        self.run_dir = run_dir
        self.old = {}

    def _handler(self, signum, frame):
        from pwactl.errors import Interrupted

        for sig, h in self.old.items():  # a second signal is not turned into a second raise
            signal.signal(sig, h if sig != signum else signal.SIG_IGN)
        raise Interrupted(f"interrupted by {signal.Signals(signum).name} while computing the law; "
                          f"checkpoint in {self.run_dir}; resume with: pwactl resume {self.run_dir}")

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self.old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        for sig, h in self.old.items():
            signal.signal(sig, h)
        return False


def _ignore_stop_signals():
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, signal.SIG_IGN)


def run_or_exit(ctx, fn):
    """Run ``fn``; on :class:`~pwactl.errors.Interrupted` print the resume hint and exit 75
    (further SIGTERM/SIGINT ignored: they must not turn that exit into a death by signal)."""
    from pwactl.errors import Interrupted

    try:
        return fn()
    except Interrupted as exc:
        _ignore_stop_signals()
        click.echo(f"pwactl: {exc}", err=True)
        sys.stderr.flush()
        ctx.exit(EXIT_INTERRUPTED)


class stop_on_signal:
    """Around a whole ``synth`` or ``resume`` command.  The synthesis and the law handle
    SIGTERM/SIGINT themselves and restore this handler after; outside them (start-up, spec
    loading, the exit), a first signal raises :class:`~pwactl.errors.Interrupted` (the run
    directory is consistent at every instant) and exits 75, and any later one is ignored.
    A batch system may deliver SIGTERM twice (``scancel --full`` signals every process of
    the job, and the job script passes its own on): the second must not kill a process
    that is on its way out with status 75."""

    def __init__(self, ctx, run_dir):
        self.ctx = ctx
        self.run_dir = run_dir
        self.old = {}

    def _handler(self, signum, frame):
        from pwactl.errors import Interrupted

        _ignore_stop_signals()
        raise Interrupted(f"interrupted by {signal.Signals(signum).name} outside the synthesis; "
                          f"{self.run_dir} is consistent: repeat the command with --resume "
                          f"to go on")

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self.old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, exc_type, exc, tb):
        from pwactl.errors import Interrupted

        if isinstance(exc, Interrupted):
            _ignore_stop_signals()
            click.echo(f"pwactl: {exc}", err=True)
            sys.stderr.flush()
            self.ctx.exit(EXIT_INTERRUPTED)
        if isinstance(exc, click.exceptions.Exit) and exc.exit_code == EXIT_INTERRUPTED:
            return False  # run_or_exit's exit 75: the signals stay ignored to the end
        for sig, h in self.old.items():
            signal.signal(sig, h)
        return False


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
@click.option("--max-steps", type=click.IntRange(min=0), help="Override every phase's max_steps.")
@click.option("--max-regions", type=click.IntRange(min=1),
              help="Override every phase's max_regions (regions per phase).")
@click.option("--time-limit", type=click.FloatRange(min=0),
              help="Wall-time budget of the whole run in seconds (counted across resumes).")
@click.option("--checkpoint-every", type=click.FloatRange(min=0), default=300.0,
              show_default=True, help="Seconds between checkpoints inside a long step.")
@click.option("--workers", type=click.IntRange(min=1),
              help="Local worker processes (default: all cores).")
@scheduler_option
@click.pass_context
def command(ctx, spec, out, run_dir, resume_run, max_steps, max_regions, time_limit,
            checkpoint_every, workers, scheduler, scheduler_file):
    """Synthesize the minimum-time layers of every phase of SPEC, then the explicit law."""
    run_dir = run_dir or f"{out}.run"
    with stop_on_signal(ctx, run_dir):
        _synth(ctx, spec, out, run_dir, resume_run, max_steps, max_regions, time_limit,
               checkpoint_every, workers, scheduler, scheduler_file)


def _synth(ctx, spec, out, run_dir, resume_run, max_steps, max_regions, time_limit,
           checkpoint_every, workers, scheduler, scheduler_file):
    plan = None
    if resume_run:
        from pwactl.reach.run_plan import plan_run

        plan = plan_run(spec, out, run_dir, {"max_steps": max_steps, "max_regions": max_regions,
                                             "time_limit": time_limit})
        click.echo(f"pwactl: {plan.message}", err=True)
        if plan.action == "done":
            return
    with run_executor(workers, scheduler, scheduler_file, ctx) as executor:
        from pwactl.law.region_law import LawDuringSynthesis

        law_work = LawDuringSynthesis()
        if plan is not None and plan.action == "continue":
            from pwactl.reach import resume

            result, _ = run_or_exit(ctx, lambda: resume(run_dir, progress=True,
                                                        side_work=law_work, executor=executor))
        else:
            from pwactl import load_spec
            from pwactl.reach import synthesize

            problem = load_spec(spec)
            result = run_or_exit(ctx, lambda: synthesize(
                problem, max_steps=max_steps, max_regions=max_regions, time_limit=time_limit,
                run_dir=run_dir, checkpoint_every=checkpoint_every, progress=True, out=out,
                side_work=law_work, executor=executor))
        run_or_exit(ctx, lambda: finish_interruptible(result, out, run_dir, executor,
                                                      law_work))


def finish_interruptible(result, out, run_dir, executor, law_work=None):
    """:func:`finish` with SIGTERM/SIGINT turned into a resume hint; then the run's manifest
    records ``out`` as its result (what ``synth --resume`` checks)."""
    from pwactl.reach.run_plan import record_result

    with interrupt_to_resume(run_dir):
        finish(result, out, executor, law_work=law_work)
    record_result(run_dir, out)
