"""``pwactl export OUT.h5 --c DIR [--phase NAME] [--float32]``: C99 code of the explicit law.

Writes ``DIR/pwactl_controller.h`` and ``DIR/pwactl_controller.c``.  With
``--phase`` (or a result holding one phase) the functions are
``pwactl_eval`` / ``pwactl_eval_sequential`` / ``pwactl_layer``; without
``--phase`` and several phases every phase gets its own set, suffixed with
the phase name (``pwactl_eval_<phase>``), and ``pwactl_in_target`` /
``pwactl_state_layer`` report layer 0 in the target.  Prints one summary line per phase.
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
    """Export the explicit law of RESULT as self-contained C99 code.

    \b
    Per phase: pwactl_eval(x, u) returns the region (-1 outside; u written
    only when >= 0, brought into the input constraints like ctrl.evaluate's;
    for a clipped law F x + G is first clipped to the region's bound rows),
    pwactl_layer(r) a region's layer, pwactl_in_target(x) 1 in the phase's
    target, pwactl_state_layer(x, r) the steps to the target: 0 in the target
    (u is then the law's input when r >= 0, untouched when r = -1), else
    pwactl_layer(r).  Containment is tested in the problem's scaled
    coordinates, as in ctrl.evaluate and pwactl eval.  A law with no region
    exports a controller that reports -1 (outside) for every state.
    """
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
                   + (f"{info['bound_rows']} input bound rows (clipped law), "
                      if info["bound_rows"] else "")
                   + f"{info['table_bytes']} bytes of tables, built in {info['build_seconds']:.1f} s")
    click.echo(f"wrote {out.header} and {out.source}")
    if float32:
        for ph in problem.phases:
            if ph.name in out.phases and ph.synthesis.margin <= 0 and len(laws[ph.name]):
                click.echo(f"pwactl: warning: phase {ph.name} has no margin: its law steers onto "
                           "region rows, which the float32 tables move inward, so its C code "
                           "can report successors outside K_N (pwactl verify --float32 fails "
                           "float32_margin); give [phases." + ph.name + ".synthesis] a margin",
                           err=True)
