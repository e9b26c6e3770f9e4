"""``pwactl inspect OUT.h5 [--plot DIR] [--slice NAME=VALUE,...]``: the summary of a result."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from pwactl.cli.check import uncertainty_line
from pwactl.cli.eval import _BadInput

_STEP_COLUMNS = ("step", "generated", "pruned", "merged", "pieces", "total_pieces",
                 "volume_fraction", "volume_method", "lps", "seconds")


def summary_lines(ctrl, path):
    """The text summary: header, then per phase steps, pieces and law regions per layer, stop,
    hand-over, table."""
    a = ctrl.attrs
    prob = ctrl.problem
    yield (f"{path}: pwactl result, schema {a.get('schema_version')}, written by pwactl "
           f"{a.get('pwactl_version')} at {a.get('created')}")
    yield f"problem {prob.name!r}: states {', '.join(prob.states)}; inputs {', '.join(prob.inputs)}; " \
          f"Ts = {prob.Ts:g} s; spec sha256 {a.get('spec_hash', '')[:12]}"
    if prob.input_delay:
        buffer = [s for s in prob.states[prob.n_plant:]]
        yield (f"input delay: {prob.input_delay} sample(s); the last {len(buffer)} states are "
               f"the pending inputs ({', '.join(buffer)})")
    if ctrl.checks:
        yield "checks: " + ", ".join(sorted(ctrl.checks))
    phases = {ph.name: ph for ph in prob.phases}
    for name, pl in ctrl.layers.items():
        law = ctrl.laws.get(name)
        steps = len(pl.layers) - 1
        yield ""
        yield f"phase {name}: {steps} steps, stop reason: {pl.stop_reason}"
        unc = getattr(phases.get(name), "uncertainty", None)
        if unc is not None:
            yield "  " + uncertainty_line(unc, prob)
        per_layer = [len(layer) for layer in pl.layers]
        yield "  pieces per layer: " + " ".join(f"{j}:{c}" for j, c in enumerate(per_layer))
        if law is not None:
            counts = np.bincount(law.layer, minlength=steps + 1)[1:]
            form = "" if law.bounds is None else \
                f" (clipped: one per piece, {len(law.bounds.side)} input bounds)"
            yield f"  law: {len(law)} law regions{form}; law regions per layer: " + \
                  " ".join(f"{j + 1}:{c}" for j, c in enumerate(counts))
        else:
            yield "  law: none stored"
        ho = pl.handover
        if ho is None:
            yield "  hand-over: none"
        else:
            verdict = "holds" if ho["holds"] else "FAILS"
            wit = "" if ho.get("witness") is None else f" (witness {np.round(ho['witness'], 6).tolist()})"
            yield f"  hand-over to {ho['next']}: {verdict}{wit}"
        if pl.diagnostics:
            widths = {c: max(9, len(c)) for c in _STEP_COLUMNS}
            widths["volume_method"] = 16
            yield "  " + " ".join(f"{c:>{widths[c]}}" for c in _STEP_COLUMNS)
            for row in pl.diagnostics:
                cells = []
                for c in _STEP_COLUMNS:
                    v = getattr(row, c)
                    w = widths[c]
                    if c == "volume_method":
                        cells.append(f"{str(v)[:w]:>{w}}")
                    elif isinstance(v, float):
                        cells.append(f"{v:>{w}.4g}")
                    else:
                        cells.append(f"{v:>{w}d}")
                yield "  " + " ".join(cells)


def parse_slice(text, states):
    """``"omega_m=360,omega_l=30"`` -> {index: value}; exactly n - 2 states must be fixed."""
    fixed = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        name, eq, value = item.partition("=")
        name = name.strip()
        if not eq or name not in states:
            raise _BadInput(f"--slice: {item!r}: expected NAME=VALUE with NAME one of {', '.join(states)}")
        if states.index(name) in fixed:
            raise _BadInput(f"--slice: {name} is fixed twice")
        try:
            fixed[states.index(name)] = float(value)
        except ValueError:
            raise _BadInput(f"--slice: {item!r}: {value!r} is not a number") from None
    if len(states) - len(fixed) != 2:
        raise _BadInput(f"--slice: fix {len(states) - 2} of the states {', '.join(states)} so that two "
                        f"remain free; got {len(fixed)} fixed")
    return fixed


@click.command("inspect")
@click.argument("result", type=click.Path(dir_okay=False))
@click.option("--plot", "plot_dir", default=None, metavar="DIR",
              help="Write PNGs: growth curves per phase and a 2-D slice of each phase's partition.")
@click.option("--slice", "slice_", default=None, metavar="NAME=VALUE,...",
              help="States to fix for the 2-D slice (all but two); default: the Chebyshev centre "
                   "of the first region, for the states beyond the first two.")
def command(result, plot_dir, slice_):
    """Summarise RESULT: per phase steps, pieces and law regions per layer, stop reason,
    hand-over, diagnostics."""
    from pwactl import load

    if slice_ is not None and plot_dir is None:
        raise _BadInput("--slice needs --plot DIR")
    if plot_dir is not None and Path(plot_dir).exists() and not Path(plot_dir).is_dir():
        raise _BadInput(f"--plot {plot_dir}: is a file; expected a directory for the PNGs")
    ctrl = load(result)
    states = list(ctrl.problem.states)
    fixed = parse_slice(slice_, states) if slice_ is not None else None
    for line in summary_lines(ctrl, result):
        click.echo(line)
    if plot_dir is None:
        return
    from pwactl.plot import plot_inspect

    for f in plot_inspect(ctrl, plot_dir, fixed):
        click.echo(f"wrote {f}")
