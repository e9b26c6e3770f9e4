"""``pwactl verify OUT.h5``: check what a result file claims, from the file alone.

Exit 0 when every check passes, 1 when any fails (failing region ids and
witness points are printed), 2 when the file is unusable.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from pwactl.verify import Progress, verify

from .synth import local_workers


def _write_json(path, text):
    from pwactl.files import atomic_write

    atomic_write(Path(path), text + "\n")


@click.command("verify")
@click.argument("result", type=click.Path(dir_okay=False))
@click.option("--samples", type=click.IntRange(min=0), default=0, show_default=True,
              help="Random states per phase for the sampled cross-checks (closed loop, QP).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the samples.")
@click.option("--json", "json_file", type=click.Path(dir_okay=False),
              help="Also write the report as JSON to this file ('-' for stdout).")
@click.option("--workers", type=click.IntRange(min=1), callback=local_workers, default=1, show_default=True,
              help="Worker processes for the per-region checks.")
@click.option("--max-failures", type=click.IntRange(min=0), default=1, show_default=True,
              help="Stop each check at this many certified failures (0: check every item).")
@click.option("--float32", "float32", is_flag=True,
              help="Verify the law as `pwactl export --float32` rounds it (what that C runs).")
@click.option("--quiet", is_flag=True, help="No progress output.")
def command(result, samples, seed, json_file, workers, max_failures, float32, quiet):
    """Verify RESULT (a pwactl result file) with exact LP checks over whole regions.

    Checks per phase: stored model = compiled stored spec; regions non-empty and
    full-dimensional, inside their mode's domain and the state constraints;
    input and mixed constraints under the law; one-step decrease into lower
    layers / the target; coverage of the stored layers (no holes); overlaps and
    layer order; hand-over to the next phase; the reported volume.  With
    --samples N also a simulated closed loop and a direct QP cross-check.

    \b
    Units and tolerance: coordinates are scaled so each state/input axis of X/U
    is [-1, 1]; a margin is the tested constraint's own violation there (state
    sets: a distance in scaled state units; input bounds and mixed rows: the
    scaled constraint at (x, u(x)), for a bound a fraction of the input's
    half-range; images: the successor's distance from the set's facet).  A
    failure is reported only when an exact HiGHS LP confirms it and its
    witness, evaluated directly, lies in the region (within VERIFY_TOL = 1e-7)
    and violates the row by more than VERIFY_TOL.  A solver failure on one item
    is reported as a failure of that check, naming the region.

    \b
    Time bound: each check stops at its first certified failure (--max-failures)
    and prints it with its witness; every covering search (coverage, decrease,
    hand-over) visits at most 400 x (candidate sets + 1) pieces.  A search that
    reaches that cap fails its check as "not decided within the work bound" (no
    witness): verify never passes what it could not prove.  docs/verify.md.

    \b
    --float32 verifies the law that `pwactl export --float32` writes: regions and
    gains rounded to float32 as the export rounds them (bound rows stay double).
    """
    report = verify(result, samples=samples, workers=workers, seed=seed,
                    progress=Progress(enabled=not quiet, stream=sys.stderr),
                    max_failures=max_failures or None, float32=float32)
    if json_file == "-":
        click.echo(report.to_json())
    else:
        click.echo(report.table())
        if json_file:
            _write_json(json_file, report.to_json())
    click.get_current_context().exit(0 if report.passed else 1)
