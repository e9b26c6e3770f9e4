"""Every figure pwactl draws (matplotlib, Agg): ``simulate --plot`` and ``inspect --plot``.

matplotlib is the optional extra ``pwactl[plot]``; it is imported only when a figure is
drawn.  Files are written under a temporary name, fsynced and renamed.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pwactl.errors import PwactlError

__all__ = ["plot_simulation", "plot_states", "plot_tip_in", "plot_sweep", "plot_sweep_grid",
           "plot_growth", "plot_slices", "plot_inspect"]


def _pyplot():
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise PwactlError("--plot needs matplotlib: pip install 'pwactl[plot]'") from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path, plt, dpi=130):
    from pwactl.files import atomic_path

    ext = os.path.splitext(os.fspath(path))[1] or ".png"
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=ext.lstrip("."))
    finally:
        plt.close(fig)


# -- simulate ---------------------------------------------------------------------------------
def plot_simulation(result, path, baselines=()):
    """The figure ``[simulation.options] figure`` selects: ``"states"`` or ``"tip_in"``."""
    if result.scenario.figure == "tip_in":
        return plot_tip_in(result, path, baselines)
    return plot_states(result, path, baselines)


def _phase_switches(axes, result):
    """Dotted lines where a phase's target was reached, red dashed where the run left K_N."""
    for p, t in result.trace.targets_reached.items():
        for k, axis in enumerate(axes):
            axis.axvline(t, ls=":", color="tab:green", lw=1.0)
            if k == 0:
                axis.annotate(f"{p} done", (t, 1.0), xycoords=("data", "axes fraction"),
                              fontsize=7, color="tab:green", rotation=90, va="top", ha="right")
    end = result.trace.end
    if end.get("reason") == "outside K_N":
        for axis in axes:
            axis.axvline(end["t"], ls="--", color="tab:red", lw=1.0)


def _end_text(result):
    end = result.trace.end
    if end.get("reason") == "outside K_N":
        return f"ended at t = {end['t']:g}: outside K_N of {end['phase']}"
    if end.get("reason") == "targets reached":
        return f"ended at t = {end['t']:g}: every target reached"
    return f"{end['t']:g} s"


def _label(problem, name):
    unit = problem.units.get(name)
    return f"{name} [{unit}]" if unit else name


def _polygon(P):
    """Vertices of a bounded 2-D polytope in angular order (closed), or None."""
    from pwactl.geometry.errors import GeometryError
    from pwactl.geometry.vertices import vertices

    try:
        V = vertices(P)
    except GeometryError:
        return None
    if len(V) < 3:
        return None
    c = V.mean(axis=0)
    V = V[np.argsort(np.arctan2(V[:, 1] - c[1], V[:, 0] - c[0]))]
    return np.vstack([V, V[:1]])


def plot_states(result, path, baselines=()):
    """Every state and input over time, the phase switches marked; a phase plane for n = 2.

    The input panels show the input applied in each sample (step), the input bounds of
    the first phase (grey dashed) and the baselines' inputs (thin).  For a 2-D spec a
    right-hand panel draws the trajectory in the plane with each phase's target and the
    first phase's state constraints.
    """
    plt = _pyplot()
    pb, tr = result.problem, result.trace
    n, m = pb.n, pb.m
    discrete = pb.discretization == "discrete"
    rows = n + m
    plane = n == 2
    fig = plt.figure(figsize=(11.0 if plane else 7.0, max(4.0, 1.5 * rows + 1.0)))
    gs = fig.add_gridspec(rows, 2 if plane else 1, width_ratios=[1.4, 1.0] if plane else None)
    axes = []
    for k in range(rows):
        axes.append(fig.add_subplot(gs[k, 0], sharex=axes[0] if axes else None))
    for j, name in enumerate(pb.states):
        ax = axes[j]
        if discrete:
            ax.plot(tr.sample_t, tr.sample_x[:, j], ".-")
        else:
            ax.plot(tr.t, tr.x[:, j], "-")
        ax.set_ylabel(_label(pb, name))
    from pwactl.geometry.operations import bounding_box
    lo, hi = bounding_box(pb.phases[0].U)
    for i, name in enumerate(pb.inputs):
        ax = axes[n + i]
        if tr.sample_u.shape[0]:
            ax.step(np.append(tr.sample_t[:-1], tr.sample_t[-1]),
                    np.append(tr.sample_u[:, i], tr.sample_u[-1, i]), where="post",
                    label=f"{name} ({result.strategy})")
        for b in baselines:
            bu = b.trace.sample_u
            if bu.shape[0]:
                ax.step(b.trace.sample_t[:-1], bu[:, i], where="post", lw=0.7, alpha=0.6,
                        label=f"{name} ({b.strategy})")
        for v in (lo[i], hi[i]):
            if np.isfinite(v):
                ax.axhline(v, ls="--", color="0.5", lw=0.8)
        ax.set_ylabel(_label(pb, name))
        if baselines:
            ax.legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    axes[-1].set_xlim(0.0, max(float(tr.end["t"]), float(pb.Ts)))
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    _phase_switches(axes, result)
    axes[0].set_title(f"{pb.name}: {result.strategy} ({_end_text(result)})", fontsize=9)
    if plane:
        ax = fig.add_subplot(gs[:, 1])
        X = _polygon(pb.phases[0].X)
        if X is not None:
            ax.plot(X[:, 0], X[:, 1], "--", color="0.5", lw=0.8, label="X")
        for k, ph in enumerate(pb.phases):
            T = _polygon(ph.target)
            if T is not None:
                ax.fill(T[:, 0], T[:, 1], alpha=0.25, color=f"C{k + 1}",
                        label=f"target of {ph.name}")
        xs = tr.sample_x if discrete else tr.x
        ax.plot(xs[:, 0], xs[:, 1], ".-" if discrete else "-", color="C0", label="trajectory")
        ax.plot(*tr.sample_x[0], "o", color="C0")
        ax.plot(*tr.sample_x[-1], "s", color="tab:red" if tr.end.get("reason") == "outside K_N"
                else "C0")
        ax.set_xlabel(_label(pb, pb.states[0]))
        ax.set_ylabel(_label(pb, pb.states[1]))
        ax.set_title("phase plane (o start, square end)", fontsize=9)
        ax.legend(loc="best", fontsize=7)
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    _save(fig, path, plt)


def plot_tip_in(result, path, baselines=()):
    """Three panels like the paper's Fig. 3, from the names in ``[simulation.options.tip_in]``.

    Top: motor and load speed scaled to vehicle speed (``r*motor_speed/gear_ratio`` solid,
    ``r*load_speed`` dashed); middle: the displacement with the ``±gap`` lines; bottom:
    input ``u`` (solid), the engine torque state (dashed) and the open-loop optimum
    (dash-dotted).  Dashed vertical lines mark the controller switches.  ``baselines``:
    other results whose input is drawn thin.
    """
    plt = _pyplot()
    pb, sc, tr = result.problem, result.scenario, result.trace
    ti = sc.tip_in
    st = list(pb.states)
    fig, ax = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True)
    r, i = sc.wheel_radius, sc.gear_ratio
    motor, load, disp = ti["motor_speed"], ti["load_speed"], ti["displacement"]
    ax[0].plot(tr.t, r * tr.x[:, st.index(motor)] / i, "-", label=f"r {motor} / i")
    ax[0].plot(tr.t, r * tr.x[:, st.index(load)], "--", label=f"r {load}")
    ax[0].set_ylabel("speed [m/s]")
    ax[0].legend(loc="best", fontsize=8)
    ax[1].plot(tr.t, tr.x[:, st.index(disp)], "-")
    for s in (ti["gap"], -ti["gap"]):
        ax[1].axhline(s, ls="--", color="0.4", lw=0.8)
    ax[1].set_ylabel(_label(pb, disp))
    if tr.sample_u.shape[0]:
        ax[2].step(tr.sample_t[:-1], tr.sample_u[:, 0], where="post", label=pb.inputs[0])
    tq = ti.get("engine_torque")
    if tq is not None:
        ax[2].plot(tr.t, tr.x[:, st.index(tq)], "--", label=tq)
    ol = result.open_loop
    if ol is not None and ol.u.size:
        tt = np.append(ol.t, ol.t[-1] + sc.Ts)
        ax[2].step(tt, np.append(ol.u[:, 0], ol.u[-1, 0]), "-.", where="post",
                   label="open-loop optimum")
    for b in baselines:
        ax[2].step(b.trace.sample_t[:-1], b.trace.sample_u[:, 0], where="post", lw=0.7,
                   alpha=0.6, label=f"{pb.inputs[0]} ({b.strategy})")
    ax[2].set_ylabel("torque [Nm]")
    ax[2].set_xlabel("t [s]")
    ax[2].legend(loc="best", fontsize=8)
    for t, a_, b_ in tr.controller_switches:
        if a_ is not None:
            for axis in ax:
                axis.axvline(t, ls="--", color="0.6", lw=0.8)
    times = ", ".join(f"{p} {t:.2f} s" for p, t in tr.targets_reached.items())
    ax[0].set_title(f"{pb.name}: {result.strategy}" + (f" (targets: {times})" if times else ""),
                    fontsize=9)
    fig.tight_layout()
    _save(fig, path, plt)


_STRATEGY_COLORS = {"supervisor": "tab:blue", "lq": "tab:orange", "existing": "tab:green"}


def _strategy_title(s):
    from pwactl.sim.sweep import STRATEGY_TITLES
    return STRATEGY_TITLES.get(s, s)


def plot_sweep(rows, path):
    """Per sweep case, one bar per strategy: the time the last target was reached, and
    the contact time and |jerk| at contact where the spec computes them; a red cross
    marks a strategy that did not reach the target in that case."""
    plt = _pyplot()
    cases = list(dict.fromkeys(r["case"] for r in rows))
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    at = {(r["case"], r["strategy"]): r for r in rows}
    panels = [("target_time", "last target reached [s]")]
    if any(r.get("contact_time") is not None for r in rows):
        panels += [("contact_time", "contact time [s]"),
                   ("jerk_at_contact", "|jerk| at contact")]
    fig, ax = plt.subplots(len(panels), 1, figsize=(max(6.0, 0.7 * len(cases)),
                                                    2.4 * len(panels) + 1.2),
                           sharex=True, squeeze=False)
    ax = ax[:, 0]
    x = np.arange(len(cases))
    w = 0.8 / max(1, len(strategies))
    for k, s in enumerate(strategies):
        off = x - 0.4 + w * (k + 0.5)
        for axis, (key, _) in zip(ax, panels):
            vals = [at[(c, s)].get(key) if (c, s) in at else None for c in cases]
            axis.bar(off, [abs(v) if v is not None else 0.0 for v in vals], w,
                     color=_STRATEGY_COLORS.get(s, f"C{k}"),
                     label=_strategy_title(s) if axis is ax[0] else None)
        failed = [i for i, c in enumerate(cases) if (c, s) in at and not at[(c, s)]["success"]]
        ax[0].plot(off[failed], np.zeros(len(failed)), "x", color="tab:red", ms=7, mew=2)
    for axis, (_, label) in zip(ax, panels):
        axis.set_ylabel(label, fontsize=8)
    ax[-1].set_xticks(x)
    ax[-1].set_xticklabels(cases, rotation=60, ha="right", fontsize=7)
    ax[0].legend(fontsize=7, ncol=len(strategies), loc="lower right", bbox_to_anchor=(1, 1))
    ax[0].set_title("robustness sweep (red x: last target not reached)", fontsize=9, loc="left")
    fig.tight_layout()
    _save(fig, path, plt)


def plot_sweep_grid(grid, path):
    """One panel per strategy over the two grid parameters (relative change [%]): a
    square coloured by the contact time (the target time where the spec has no contact
    metrics) where the last target was reached, a red cross where it was not."""
    plt = _pyplot()
    a, b = grid.parameters
    tip = any(np.isfinite(grid.contact_time[s]).any() for s in grid.strategies)
    vals = grid.contact_time if tip else grid.target_time
    shown = [vals[s][grid.success[s]] for s in grid.strategies]
    shown = np.concatenate([v[np.isfinite(v)] for v in shown]) if shown else np.zeros(0)
    lo, hi = (float(shown.min()), float(shown.max())) if shown.size else (0.0, 1.0)
    if hi <= lo:
        hi = lo + 1e-3
    pct = 100.0 * (grid.factors - 1.0)
    step = pct[1] - pct[0]
    edges = np.concatenate([pct - step / 2, [pct[-1] + step / 2]])
    n = len(grid.strategies)
    fig, ax = plt.subplots(1, n, figsize=(3.6 * n + 1.0, 4.2), squeeze=False,
                           sharey=True, constrained_layout=True)
    ax = ax[0]
    mesh = None
    for axis, s in zip(ax, grid.strategies):
        # arrays are indexed (a, b); draw a on the x axis, b on the y axis
        data = np.where(grid.success[s], vals[s], np.nan).T
        mesh = axis.pcolormesh(edges, edges, np.ma.masked_invalid(data), cmap="viridis",
                               vmin=lo, vmax=hi, edgecolors="white", linewidth=0.5)
        reached_nan = grid.success[s] & ~np.isfinite(vals[s])  # reached, no contact time
        ia, ib = np.nonzero(reached_nan)
        axis.plot(pct[ia], pct[ib], "o", color="0.4", ms=5)
        ia, ib = np.nonzero(~grid.success[s])
        axis.plot(pct[ia], pct[ib], "x", color="tab:red", ms=7, mew=2)
        ok, tot = grid.counts()[s]
        axis.set_title(f"{_strategy_title(s)}: {ok}/{tot} reach the target", fontsize=9)
        axis.set_xlabel(f"{a} change [%]", fontsize=8)
        axis.set_xlim(edges[0], edges[-1])
        axis.set_ylim(edges[0], edges[-1])
        axis.set_aspect("equal")
    ax[0].set_ylabel(f"{b} change [%]", fontsize=8)
    cb = fig.colorbar(mesh, ax=list(ax), shrink=0.85)
    cb.set_label(("contact time" if tip else "last target reached") + " [s]", fontsize=8)
    _save(fig, path, plt)


# -- inspect ----------------------------------------------------------------------------------
def plot_growth(ctrl, out_dir):
    """``growth_<phase>.png`` per phase: regions, volume fraction and seconds per step."""
    plt = _pyplot()
    files = []
    for name, pl in ctrl.layers.items():
        rows = pl.diagnostics
        if not rows:
            continue
        steps = [r.step for r in rows]
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
        axes[0].plot(steps, [r.total_pieces for r in rows], "o-")
        axes[0].set_ylabel("pieces (layers 1..j)")
        axes[1].plot(steps, [r.volume_fraction for r in rows], "o-")
        axes[1].set_ylabel("volume fraction of X")
        axes[2].plot(steps, [r.seconds for r in rows], "o-")
        axes[2].set_ylabel("seconds per step")
        for ax in axes:
            ax.set_xlabel("step")
            ax.grid(True, alpha=0.3)
        fig.suptitle(f"phase {name}: growth")
        fig.tight_layout()
        path = Path(out_dir) / f"growth_{name}.png"
        _save(fig, path, plt, dpi=100)
        files.append(path)
    return files


def plot_slices(ctrl, out_dir, fixed, resolution=400):
    """``slice_<phase>.png`` per phase: the layer of each state on a 2-D slice.

    ``fixed``: state index -> value for all states but two.
    """
    from pwactl.geometry.operations import bounding_box

    plt = _pyplot()
    prob = ctrl.problem
    free = [i for i in range(prob.n) if i not in fixed]
    files = []
    for name in ctrl.phase_names:
        X = prob.phase(name).X
        geo = ctrl.law_geometry.get(name)
        has = geo is not None and len(geo["bbox_lo"]) > 0  # a law with no region: X's box
        lo = geo["bbox_lo"].min(axis=0) if has else np.full(prob.n, -1.0)
        hi = geo["bbox_hi"].max(axis=0) if has else np.full(prob.n, 1.0)
        xlo, xhi = bounding_box(X)
        lo = np.where(np.isfinite(xlo), np.minimum(lo, xlo) if has else xlo, lo)
        hi = np.where(np.isfinite(xhi), np.maximum(hi, xhi) if has else xhi, hi)
        if len(free) == 1:  # a 1-D problem: the layer along the state
            files.append(_layer_line(ctrl, name, free[0], lo, hi, resolution, out_dir, plt))
            continue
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
        ax.set_title(f"phase {name}: regions by layer" + (f" ({where})" if where else ""),
                     fontsize=9)
        fig.tight_layout()
        path = Path(out_dir) / f"slice_{name}.png"
        _save(fig, path, plt, dpi=100)
        files.append(path)
    return files


def _layer_line(ctrl, name, axis, lo, hi, resolution, out_dir, plt):
    """``slice_<phase>.png`` of a 1-D problem: the layer of each state along its axis."""
    prob = ctrl.problem
    x = np.linspace(lo[axis], hi[axis], 4 * resolution)
    layer = ctrl.evaluate(x[:, None], phase=name).layer
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.step(x, np.where(layer >= 0, layer, np.nan), where="mid")
    ax.set_xlabel(prob.states[axis])
    ax.set_ylabel("layer (steps to target)")
    ax.set_title(f"phase {name}: layer along {prob.states[axis]} (gaps: outside K_N)",
                 fontsize=9)
    fig.tight_layout()
    path = Path(out_dir) / f"slice_{name}.png"
    _save(fig, path, plt, dpi=100)
    return path


def plot_inspect(ctrl, out_dir, fixed=None):
    """The figures of ``pwactl inspect --plot DIR``: growth curves and slices; the paths.

    ``fixed`` (state index -> value) defaults to the Chebyshev centre of the first phase's
    first region for the states beyond the first two.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n = ctrl.problem.n
    if fixed is None:
        fixed = {}
        if ctrl.phase_names and n > 2:
            geo = ctrl.law_geometry.get(ctrl.phase_names[0])
            centre = geo["chebyshev_centre"][0] if geo and len(geo["chebyshev_centre"]) \
                else np.zeros(n)
            fixed = {i: float(centre[i]) for i in range(2, n)}
    return plot_growth(ctrl, out_dir) + plot_slices(ctrl, out_dir, fixed)
