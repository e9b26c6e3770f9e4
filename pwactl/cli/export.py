"""``pwactl export OUT.h5 --c DIR [--phase NAME] [--float32]``: C99 code of the explicit law.

Writes ``DIR/pwactl_controller.h`` and ``DIR/pwactl_controller.c``.  With
``--phase`` (or a result holding one phase) the functions are
``pwactl_eval`` / ``pwactl_eval_sequential`` / ``pwactl_layer``; without
``--phase`` and several phases every phase gets its own set, suffixed with
the phase name (``pwactl_eval_<phase>``).  Prints one summary line per phase.
"""

from __future__ import annotations

import click


@click.command("export")
@click.argument("result", type=click.Path(dir_okay=False))
@click.option("--c", "c_dir", required=True, type=click.Path(file_okay=False),
              help="Directory for pwactl_controller.h / .c (created if missing).")
@click.option("--phase", default=None, help="Export only this phase (unsuffixed function names).")
@click.option("--float32", "float32", is_flag=True,
              help="Store tables as float (arithmetic stays double; error bound in the header).")
def command(result, c_dir, phase, float32):
    """Export the explicit law of RESULT as self-contained C99 code."""
    import pwactl
    from pwactl.errors import PwactlError
    from pwactl.export import export_c

    ctrl = pwactl.load(result)
    problem = ctrl.problem
    laws = {name: ctrl.laws[name] for name in ctrl.phase_names}
    if phase is not None and phase not in laws:
        raise PwactlError(f"{result}: --phase: unknown phase {phase!r}; the file has laws for "
                          f"{', '.join(laws) or '(none)'}")
    out = export_c(laws, c_dir, phase=phase, float32=float32,
                   spec_hash=str(ctrl.attrs.get("spec_hash", "")),
                   state_names=list(problem.states), input_names=list(problem.inputs),
                   version=pwactl.__version__, log=lambda line: click.echo(line, err=True),
                   problem=problem)
    for name, info in out.phases.items():
        t = info["tree"]
        click.echo(f"{name}: {info['function']}: {t['regions']} regions, tree {t['nodes']} nodes, "
                   f"depth {t['depth']}, worst {t['worst_evaluations']} / mean "
                   f"{t['mean_evaluations']:.1f} hyperplane evaluations, "
                   f"{info['table_bytes']} bytes of tables, built in {info['build_seconds']:.1f} s")
    click.echo(f"wrote {out.header} and {out.source}")
