"""``pwactl simulate OUT.h5``: the closed loop on the spec's plant.

Prints the events (controller switches, mode switches, targets reached, how the run
ended), the metrics (with a back-up LQ also those of the two baselines, LQ alone and the
"existing strategy") and the open-loop minimum-time lower limit.  ``--sweep`` runs the
robustness cases instead.
"""

from __future__ import annotations

import json

import click

from pwactl.errors import SimulationError


def _floats(text, what):
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SimulationError(f"{what}: expected comma-separated numbers, got {text!r}") from None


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
    click.echo(f"{pb.name}: {res.strategy} on the {plant} "
               f"from x0 = [{', '.join(f'{v:.6g}' for v in sc.x0)}]{request}, {sc.t_end:g} s")
    click.echo("events:")
    for e in res.events:
        click.echo(f"  {e['t']:8.4f} s  {_event_line(e)}")
    ol = res.open_loop.times if res.open_loop is not None else None
    click.echo("target reached [s]:  " + "  ".join(
        f"{p} {_fmt(res.metrics['target_times'][p])}"
        + ("" if ol is None else f" (open-loop optimum {_fmt(ol.get(p))})")
        for p in sc.phase_names))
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


@click.command("simulate")
@click.argument("result", type=click.Path(dir_okay=False))
@click.option("--x0", "x0_text",
              help="Initial state, comma-separated (default: the spec's; needed without "
                   "[simulation]).")
@click.option("--t-end", type=float,
              help="Duration [s] (default: the spec's; needed without [simulation]).")
@click.option("--strategy", type=click.Choice(["supervisor", "lq", "existing"]),
              default="supervisor", show_default=True,
              help="Closed loop to run; lq and existing need [simulation.lq].")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
              help="Write the figure [simulation.options] figure selects: every state and input "
                   "(and the phase plane of a 2-D spec), or the tip-in Fig. 3; with --sweep, "
                   "the sweep plot.")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False),
              help="Write the trace as CSV: time, every state and input, controller, phase, "
                   "mode (dense on the continuous plant, one row per sample on the discrete map).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--sweep", is_flag=True,
              help="Robustness sweep: k, J_l, alpha ±20 %, one-sample delay, initial speeds.")
@click.option("--no-open-loop", is_flag=True, help="Skip the open-loop MILP lower limit.")
def command(result, x0_text, t_end, strategy, plot_path, csv_path, as_json, sweep, no_open_loop):
    """Simulate the controller in RESULT in closed loop from x0.

    The plant is the continuous PWA model for a "zoh" spec and the discrete map for a
    "discrete" one.  With [simulation.lq] the back-up LQ runs outside K_N and after the
    last target; without it the phases' laws run alone and the run ends where the state
    is outside the current phase's K_N (an "end" event) or after the last target.
    """
    import pwactl
    from pwactl.sim import run_sweep, simulate

    ctrl = pwactl.load(result)
    x0 = _floats(x0_text, "--x0") if x0_text else None
    if sweep:
        from pwactl.plot import plot_sweep
        rows = run_sweep(ctrl.problem, ctrl, t_end=t_end, x0=x0)
        if plot_path:
            plot_sweep(rows, plot_path)
        if as_json:
            click.echo(json.dumps({"cases": rows}, indent=2))
            return
        click.echo(f"{'case':<28}{'success':>8}{'traverse':>10}{'contact':>10}{'jerk':>10}")
        for r in rows:
            click.echo(f"{r['case']:<28}{'yes' if r['success'] else 'no':>8}"
                       f"{_fmt(r['traverse_time']):>10}{_fmt(r['contact_time']):>10}"
                       f"{_fmt(r['jerk_at_contact']):>10}")
        n_ok = sum(r["success"] for r in rows)
        click.echo(f"success rate: {n_ok}/{len(rows)}")
        return
    res = simulate(ctrl, strategy=strategy, x0=x0, t_end=t_end, open_loop=not no_open_loop)
    baselines = [simulate(ctrl, strategy=s, x0=x0, t_end=t_end, open_loop=False)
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
