"""``pwactl inspect OUT.h5 [--plot DIR] [--slice NAME=VALUE,...]``: the summary of a result."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from pwactl.cli.eval import _BadInput

_STEP_COLUMNS = ("step", "generated", "pruned", "merged", "pieces", "total_regions",
                 "volume_fraction", "volume_method", "lps", "seconds")


def summary_lines(ctrl, path):
    """The text summary: header, then per phase steps, regions per layer, stop, hand-over, table."""
    a = ctrl.attrs
    prob = ctrl.problem
    yield (f"{path}: pwactl result, schema {a.get('schema_version')}, written by pwactl "
           f"{a.get('pwactl_version')} at {a.get('created')}")
    yield f"problem {prob.name!r}: states {', '.join(prob.states)}; inputs {', '.join(prob.inputs)}; " \
          f"Ts = {prob.Ts:g} s; spec sha256 {a.get('spec_hash', '')[:12]}"
    if ctrl.checks:
        yield "checks: " + ", ".join(sorted(ctrl.checks))
    for name, pl in ctrl.layers.items():
        law = ctrl.laws.get(name)
        steps = len(pl.layers) - 1
        yield ""
        yield f"phase {name}: {steps} steps, stop reason: {pl.stop_reason}"
        per_layer = [len(layer) for layer in pl.layers]
        yield "  pieces per layer: " + " ".join(f"{j}:{c}" for j, c in enumerate(per_layer))
        if law is not None:
            counts = np.bincount(law.layer, minlength=steps + 1)[1:]
            yield f"  law: {len(law)} regions; regions per layer: " + \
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
        try:
            fixed[states.index(name)] = float(value)
        except ValueError:
            raise _BadInput(f"--slice: {item!r}: {value!r} is not a number") from None
    if len(states) - len(fixed) != 2:
        raise _BadInput(f"--slice: fix {len(states) - 2} of the states {', '.join(states)} so that two "
                        f"remain free; got {len(fixed)} fixed")
    return fixed


def _plot_growth(plt, ctrl, out_dir):
    files = []
    for name, pl in ctrl.layers.items():
        rows = pl.diagnostics
        if not rows:
            continue
        steps = [r.step for r in rows]
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
        axes[0].plot(steps, [r.total_regions for r in rows], "o-")
        axes[0].set_ylabel("regions (layers 1..j)")
        axes[1].plot(steps, [r.volume_fraction for r in rows], "o-")
        axes[1].set_ylabel("volume fraction of X")
        axes[2].plot(steps, [r.seconds for r in rows], "o-")
        axes[2].set_ylabel("seconds per step")
        for ax in axes:
            ax.set_xlabel("step")
            ax.grid(True, alpha=0.3)
        fig.suptitle(f"phase {name}: growth")
        fig.tight_layout()
        path = out_dir / f"growth_{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        files.append(path)
    return files


def _plot_slices(plt, ctrl, out_dir, fixed, resolution=400):
    prob = ctrl.problem
    free = [i for i in range(prob.n) if i not in fixed]
    files = []
    for name in ctrl.phase_names:
        X = prob.phase(name).X
        geo = ctrl.law_geometry.get(name)
        lo = geo["bbox_lo"].min(axis=0) if geo else np.full(prob.n, -1.0)
        hi = geo["bbox_hi"].max(axis=0) if geo else np.full(prob.n, 1.0)
        from pwactl.geometry.operations import bounding_box
        xlo, xhi = bounding_box(X)
        lo = np.where(np.isfinite(xlo), np.minimum(lo, xlo), lo)
        hi = np.where(np.isfinite(xhi), np.maximum(hi, xhi), hi)
        g0 = np.linspace(lo[free[0]], hi[free[0]], resolution)
        g1 = np.linspace(lo[free[1]], hi[free[1]], resolution)
        G0, G1 = np.meshgrid(g0, g1)
        pts = np.empty((G0.size, prob.n))
        for i, v in fixed.items():
            pts[:, i] = v
        pts[:, free[0]], pts[:, free[1]] = G0.ravel(), G1.ravel()
        res = ctrl.evaluate(pts, phase=name)
        layer = np.where(res.layer >= 0, res.layer, np.nan).reshape(G0.shape).astype(float)
        fig, ax = plt.subplots(figsize=(6, 5))
        mesh = ax.pcolormesh(G0, G1, np.ma.masked_invalid(layer), shading="auto", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="layer (steps to target)")
        ax.set_xlabel(prob.states[free[0]])
        ax.set_ylabel(prob.states[free[1]])
        where = ", ".join(f"{prob.states[i]}={v:g}" for i, v in sorted(fixed.items()))
        ax.set_title(f"phase {name}: regions by layer" + (f" ({where})" if where else ""), fontsize=9)
        fig.tight_layout()
        path = out_dir / f"slice_{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        files.append(path)
    return files


@click.command("inspect")
@click.argument("result", type=click.Path(dir_okay=False))
@click.option("--plot", "plot_dir", default=None, metavar="DIR",
              help="Write PNGs: growth curves per phase and a 2-D slice of each phase's partition.")
@click.option("--slice", "slice_", default=None, metavar="NAME=VALUE,...",
              help="States to fix for the 2-D slice (all but two); default: the Chebyshev centre "
                   "of the first region, for the states beyond the first two.")
def command(result, plot_dir, slice_):
    """Summarise RESULT: per phase steps, regions per layer, stop reason, hand-over, diagnostics."""
    from pwactl import load

    ctrl = load(result)
    states = list(ctrl.problem.states)
    fixed = parse_slice(slice_, states) if slice_ is not None else None
    for line in summary_lines(ctrl, result):
        click.echo(line)
    if plot_dir is None:
        if fixed is not None:
            raise _BadInput("--slice needs --plot DIR")
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(plot_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if fixed is None:
        fixed = {}
        if ctrl.phase_names and len(states) > 2:
            centre = ctrl.law_geometry[ctrl.phase_names[0]]["chebyshev_centre"][0] \
                if ctrl.law_geometry.get(ctrl.phase_names[0]) else np.zeros(len(states))
            fixed = {i: float(centre[i]) for i in range(2, len(states))}
    files = _plot_growth(plt, ctrl, out_dir) + _plot_slices(plt, ctrl, out_dir, fixed)
    for f in files:
        click.echo(f"wrote {f}")
