"""``pwactl simulate OUT.h5``: the closed loop on the spec's plant.

Prints the events (controller switches, mode switches, targets reached, how the run
ended), the metrics (with a back-up LQ also those of the two baselines, LQ alone and the
"existing strategy") and the open-loop minimum-time lower limit.  ``--sweep`` runs the
robustness cases of ``[simulation.sweep]`` instead, and ``--sweep-grid`` its two-parameter
grid, each with every strategy side by side (:mod:`pwactl.sim.sweep`).
"""

from __future__ import annotations

import csv
import io
import json

import click

from pwactl.errors import SimulationError

from .synth import local_workers


def _floats(text, what):
    try:
        # an empty field is an error, not dropped ("1,,2" is no 2-state x0)
        return [float(v) for v in text.split(",")] if text.strip() else []
    except ValueError:
        raise SimulationError(f"{what}: expected comma-separated numbers, got {text!r}") from None


def _x0(problem, text):
    """``--x0``: the plant's states (or every state of a delay-aware result), finite."""
    import math

    x0 = _floats(text, "--x0")
    n_plant, n = problem.n_plant, problem.n
    if len(x0) not in (n_plant, n) or not all(math.isfinite(v) for v in x0):
        want = f"{n_plant} finite values ({', '.join(problem.states[:n_plant])})"
        if n > n_plant:
            want += f" or {n} (with the buffer {', '.join(problem.states[n_plant:])})"
        raise SimulationError(f"--x0: expected {want}, comma-separated; got {text!r}")
    return x0


def _positive_seconds(ctx, param, value):
    """``--t-end`` callback: a finite duration above zero."""
    import math

    if value is not None and not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"expected a positive duration [s], got {value}",
                                 ctx=ctx, param=param)
    return value


def _fmt(v, unit=""):
    return "-" if v is None else f"{v:.4g}{unit}"


def _event_line(e):
    if e["kind"] == "controller":
        return f"controller {e['from'] or '(start)'} -> {e['to']}"
    if e["kind"] == "mode":
        rate = "" if e["facet_rate"] is None else f" (facet rate {e['facet_rate']:.4g})"
        return f"mode {e['from']} -> {e['to']}{rate}"
    if e["kind"] == "target":
        return f"target of {e['phase']} reached"
    if e["reason"] == "outside K_N":
        return (f"end: outside K_N of {e['phase']} at x = "
                f"[{', '.join(f'{v:.6g}' for v in e['x'])}] (no back-up configured)")
    return "end: every target reached" if e["reason"] == "targets reached" else "end: duration"


def _print_run(res, baselines):
    pb, sc = res.problem, res.scenario
    request = "" if sc.a_ref is None else f", request {sc.a_ref:g}"
    plant = "discrete map" if pb.discretization == "discrete" else "continuous plant"
    cp = res.controller_problem
    delay = ""
    if cp is not None and cp.input_delay:  # a delay-free result prints as it always did
        buffer = ", ".join(f"{k} = {v:.6g}" for k, v in zip(cp.states[cp.n_plant:], sc.buffer0))
        delay = (f", input delay {sc.input_delay} (delay-aware controller designed for "
                 f"{cp.input_delay}; buffer {buffer})")
    click.echo(f"{pb.name}: {res.strategy} on the {plant} "
               f"from x0 = [{', '.join(f'{v:.6g}' for v in sc.x0)}]{request}, {sc.t_end:g} s"
               + delay)
    click.echo("events:")
    for e in res.events:
        click.echo(f"  {e['t']:8.4f} s  {_event_line(e)}")
    ol = res.open_loop.times if res.open_loop is not None else None
    # the first phase's open-loop time is a lower limit; a later one starts where the previous
    # optimum ended, so a closed loop can beat it (sim/openloop.py)
    click.echo("target reached [s]:  " + "  ".join(
        f"{p} {_fmt(res.metrics['target_times'][p])}"
        + ("" if ol is None else f" (open-loop optimum {_fmt(ol.get(p))})" if k == 0
           else f" (open-loop, phase by phase {_fmt(ol.get(p))})")
        for k, p in enumerate(sc.phase_names)))
    m = res.metrics
    click.echo(f"final state: [{', '.join(f'{v:.6g}' for v in m['final_state'])}] after "
               f"{m['samples']} samples; {m['mode_switches']} mode switches; largest input "
               f"violation {m['max_input_violation']:.3g}")
    if sc.metrics != "tip_in":
        return
    click.echo(f"{'strategy':<12}{'traverse':>10}{'contact':>10}{'rel.speed':>11}{'jerk':>10}"
               f"{'peak shaft':>11}{'overshoot':>11}")
    for r in (res, *baselines):
        m = r.metrics
        click.echo(f"{r.strategy:<12}{_fmt(m['traverse_time']):>10}{_fmt(m['contact_time']):>10}"
                   f"{_fmt(m['relative_speed_at_contact']):>11}{_fmt(m['jerk_at_contact']):>10}"
                   f"{_fmt(m['peak_shaft_torque']):>11}{_fmt(m['acceleration_overshoot']):>11}")


_SWEEP_COLUMNS = (("target", "target_time"), ("contact", "contact_time"),
                  ("rel.speed", "relative_speed_at_contact"), ("jerk", "jerk_at_contact"),
                  ("peak shaft", "peak_shaft_torque"))
_CSV_COLUMNS = ("case", "strategy", "input_delay", "success", "target_time",
                "target_time_in_order", "plant_target_time", "end", "contact_time",
                "relative_speed_at_contact", "jerk_at_contact", "peak_shaft_torque",
                "acceleration_overshoot", "error")


def _figure_format(ctx, param, value):
    """``--plot`` callback: a file type matplotlib writes, checked before anything runs or is
    written (a figure that fails last must not cost the CSV written before it)."""
    if value is None:
        return value
    try:
        from matplotlib.figure import Figure
    except ImportError:  # the plot itself says how to install it
        return value
    kinds = Figure().canvas.get_supported_filetypes()
    suffix = value.rsplit(".", 1)[-1].lower() if "." in value.rsplit("/", 1)[-1] else ""
    if suffix not in kinds:
        raise click.BadParameter(f"{value}: expected a file name ending in one of "
                                 f"{', '.join('.' + k for k in sorted(kinds))}", ctx=ctx,
                                 param=param)
    return value


def _reached(r):
    return "error" if r["error"] else "yes" if r["success"] else "no"


def _print_sweep(problem, rows, tip_in, defaulted):
    from pwactl.sim.sweep import STRATEGY_TITLES, summary_line

    # "target": the first sample in the last target by any route (a single run's "traverse"
    # is the time through the phases in order, which LQ alone has not)
    cols = _SWEEP_COLUMNS if tip_in else _SWEEP_COLUMNS[:1]
    # the perturbed plant's own target (its inequalities with the case's parameters): what
    # the physical conditions say, beside the controller's nominal target that "reached" uses
    cols += (("plant tgt", "plant_target_time"),)
    width = max([24] + [len(r["case"]) + 2 for r in rows])
    if defaulted:
        click.echo(f"{problem.source}: no [simulation.sweep] table: nominal and a one-sample "
                   "input delay only")
    click.echo(f"{'case':<{width}}{'strategy':<14}{'reached':>8}"
               + "".join(f"{h:>11}" for h, _ in cols))
    last = None
    for r in rows:
        label = r["case"] if r["case"] != last else ""
        last = r["case"]
        click.echo(f"{label:<{width}}{STRATEGY_TITLES.get(r['strategy'], r['strategy']):<14}"
                   f"{_reached(r):>8}" + "".join(f"{_fmt(r[k]):>11}" for _, k in cols))
    for r in rows:
        if r["error"]:
            click.echo(f"error: {r['case']} [{r['strategy']}]: {r['error']}")
    click.echo(summary_line(rows))


def _grid_cell(reached, value):
    if not reached:
        return "-"
    return _fmt(float(value)) if value == value else "yes"  # reached, no contact switch


def _print_grid(grid, tip_in):
    from pwactl.sim.sweep import STRATEGY_TITLES

    a, b = grid.parameters
    what = "contact time" if tip_in else "target time"
    head = f"{a} \\ {b}"
    for s in grid.strategies:
        ok, n = grid.counts()[s]
        click.echo(f"{STRATEGY_TITLES.get(s, s)}: {ok}/{n} grid points reach the target "
                   f"({what} [s] where reached, '-' where not)")
        click.echo(f"  {head:>12}" + "".join(f"{f - 1:>+8.0%}" for f in grid.factors))
        val = grid.contact_time[s] if tip_in else grid.target_time[s]
        for i, fa in enumerate(grid.factors):
            cells = "".join(f"{_grid_cell(grid.success[s][i, j], val[i, j]):>8}"
                            for j in range(grid.factors.size))
            click.echo(f"  {fa - 1:>+12.0%}" + cells)


def _write_rows_csv(rows, path, extra=()):
    from pwactl.files import atomic_write

    text = io.StringIO(newline="")
    w = csv.writer(text)
    head = [*extra, *_CSV_COLUMNS]
    w.writerow(head)
    for r in rows:
        w.writerow(["" if r.get(k) is None else r[k] if not isinstance(r[k], float)
                    else f"{r[k]:.10g}" for k in head])
    atomic_write(path, text.getvalue())


def _sweep_command(ctrl, grid, points, workers, x0, t_end, plot_path, csv_path, as_json):
    from pwactl.sim import run_sweep, run_sweep_grid
    from pwactl.sim.sweep import sweep_settings, sweep_summary

    pb = ctrl.problem
    tip_in = pb.simulation is not None and pb.simulation.options.get("metrics") == "tip_in"
    if grid:
        res = run_sweep_grid(pb, ctrl, points=points, t_end=t_end, x0=x0, workers=workers)
        rows = res.rows
        if plot_path:
            from pwactl.plot import plot_sweep_grid
            plot_sweep_grid(res, plot_path)
        if csv_path:  # the two grid parameters' values as the first columns
            _write_rows_csv([{**r["overrides"], **r} for r in rows], csv_path,
                            extra=res.parameters)
        if as_json:
            click.echo(json.dumps({
                "parameters": list(res.parameters), "factors": res.factors.tolist(),
                "values": {n: v.tolist() for n, v in zip(res.parameters, res.values)},
                "strategies": list(res.strategies),
                "summary": {s: {"reached": ok, "points": n} for s, (ok, n) in
                            res.counts().items()},
                "points": rows}, indent=2))
        else:
            _print_grid(res, tip_in)
        return
    rows = run_sweep(pb, ctrl, t_end=t_end, x0=x0, workers=workers)
    if plot_path:
        from pwactl.plot import plot_sweep
        plot_sweep(rows, plot_path)
    if csv_path:
        _write_rows_csv(rows, csv_path)
    if as_json:
        click.echo(json.dumps({"cases": rows, "summary": {
            s: {"reached": ok, "cases": n} for s, (ok, n) in sweep_summary(rows).items()}},
            indent=2))
    else:
        _print_sweep(pb, rows, tip_in, sweep_settings(pb) is None)


@click.command("simulate")
@click.argument("result", type=click.Path(dir_okay=False))
@click.option("--x0", "x0_text",
              help="Initial state, comma-separated: the plant's states, or every state of a "
                   "delay-aware result (the input buffer too) (default: the spec's; needed "
                   "without [simulation]).")
@click.option("--t-end", type=float, callback=_positive_seconds,
              help="Duration [s]: the run takes the whole samples that fit in it (default: "
                   "the spec's; needed without [simulation]).")
@click.option("--input-delay", type=click.IntRange(min=0),
              help="Samples the plant applies each input late, in all (default: the spec's "
                   "[simulation.options] input_delay, else [system] input_delay, else 0).")
@click.option("--strategy", type=click.Choice(["supervisor", "lq", "existing"]),
              default="supervisor", show_default=True,
              help="Closed loop to run; lq and existing need [simulation.lq].")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), callback=_figure_format,
              help="Write the figure [simulation.options] figure selects: every state and input "
                   "(and the phase plane of a 2-D spec), or the tip-in Fig. 3; with --sweep, "
                   "the sweep's bars; with --sweep-grid, its success maps.")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False),
              help="Write the trace as CSV: time, every state and input, controller, phase, "
                   "mode (dense on the continuous plant, one row per sample on the discrete "
                   "map); with --sweep or --sweep-grid, the table (a row per case and strategy).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--sweep", is_flag=True,
              help="Robustness sweep: the cases of [simulation.sweep] (the powertrain: k, J_l, "
                   "alpha ±20 %, one-sample delay, two initial speeds), every strategy.")
@click.option("--sweep-grid", is_flag=True,
              help="The two parameters of [simulation.sweep.grid] (the powertrain: k and J_l, "
                   "±30 %) on a grid, every strategy.")
@click.option("--sweep-grid-points", type=click.IntRange(min=2),
              help="Points per axis of --sweep-grid (default: the spec's, else 7).")
@click.option("--workers", type=click.IntRange(min=1), callback=local_workers, default=1, show_default=True,
              help="Local worker processes for --sweep and --sweep-grid (same output).")
@click.option("--no-open-loop", is_flag=True,
              help="Skip the open-loop MILP optimum (a lower limit for the first phase; the "
                   "later phases', computed phase by phase from where the previous one ended, "
                   "are not).")
def command(result, x0_text, t_end, input_delay, strategy, plot_path, csv_path, as_json, sweep,
            sweep_grid, sweep_grid_points, workers, no_open_loop):
    """Simulate the controller in RESULT in closed loop from x0.

    The plant is the continuous PWA model for a "zoh" spec and the discrete map for a
    "discrete" one.  A delay-aware result ([system] input_delay = d) runs on the
    delay-free plant, which applies each input d samples late (--input-delay: another
    total); the controller sees the plant state and its last d commands, and --x0 takes
    the plant's states (the buffer then holds the input held before t = 0) or every
    state.  With [simulation.lq] the back-up LQ runs outside K_N and after the
    last target; without it the phases' laws run alone and the run ends where the state
    is outside the current phase's K_N (an "end" event) or after the last target.

    --sweep and --sweep-grid run the explicit-law supervisor, LQ alone and the existing
    strategy (the last two with [simulation.lq]) on perturbed plants; "reached" means
    the state was in the last phase's target at a sample.
    """
    import pwactl
    from pwactl.sim import simulate

    if sweep and sweep_grid:
        raise click.UsageError("give --sweep or --sweep-grid, not both")
    from pwactl.files import check_output_path

    # every output can take its file before anything runs or is written: a plot that cannot
    # be written once left a CSV already replaced
    for flag, path in (("--csv", csv_path), ("--plot", plot_path)):
        if path:
            check_output_path(path, inputs=(result,), what=flag)
    if sweep_grid_points is not None and not sweep_grid:
        raise click.UsageError("--sweep-grid-points needs --sweep-grid")
    if (sweep or sweep_grid) and input_delay is not None:
        raise click.UsageError("--input-delay applies to one run; a sweep takes its delays "
                               "from [simulation.sweep]")
    ctrl = pwactl.load(result)
    x0 = None if x0_text is None else _x0(ctrl.problem, x0_text)
    if sweep or sweep_grid:
        _sweep_command(ctrl, sweep_grid, sweep_grid_points, workers, x0, t_end, plot_path,
                       csv_path, as_json)
        return
    res = simulate(ctrl, strategy=strategy, x0=x0, t_end=t_end, input_delay=input_delay,
                   open_loop=not no_open_loop)
    baselines = [simulate(ctrl, strategy=s, x0=x0, t_end=t_end, input_delay=input_delay,
                          open_loop=False)
                 for s in ("lq", "existing") if s != strategy] if res.scenario.has_lq else []
    if csv_path:
        res.write_csv(csv_path)
    if plot_path:
        from pwactl.plot import plot_simulation
        plot_simulation(res, plot_path, baselines)
    if as_json:
        out = res.summary()
        out["baselines"] = {b.strategy: b.metrics for b in baselines}
        click.echo(json.dumps(out, indent=2))
    else:
        _print_run(res, baselines)
