"""Figures of ``pwactl simulate``: the paper's Fig. 3 and the robustness sweep (matplotlib, Agg).

matplotlib is the optional extra ``pwactl[plot]``; it is imported only when a figure is drawn.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from pwactl.errors import SimulationError

__all__ = ["plot_tip_in", "plot_sweep"]


def _pyplot():
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise SimulationError("--plot needs matplotlib: pip install 'pwactl[plot]'") from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path, plt):
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    ext = os.path.splitext(path)[1] or ".png"
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".simulate-", suffix=ext)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=130, format=ext.lstrip("."))
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)


def plot_tip_in(result, path, baselines=()):
    """Three panels like the paper's Fig. 3.

    Top: motor and load speed scaled to vehicle speed (``r*omega_m/i`` solid, ``r*omega_l``
    dashed); middle: shaft displacement with the ``±alpha`` lines; bottom: input ``u`` (solid),
    engine torque ``T_m`` (dashed) and the open-loop optimum (dash-dotted).  Dashed vertical
    lines mark the controller switches.  ``baselines``: other results whose input is drawn thin.
    States not present in the problem (e.g. a non-powertrain spec) fall back to plotting
    every state in the top panel.
    """
    plt = _pyplot()
    pb, sc, tr = result.problem, result.scenario, result.trace
    st = list(pb.states)
    fig, ax = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True)
    r, i = sc.wheel_radius, sc.gear_ratio
    if "omega_m" in st and "omega_l" in st:
        ax[0].plot(tr.t, r * tr.x[:, st.index("omega_m")] / i, "-", label=r"$r\,\omega_m/i$")
        ax[0].plot(tr.t, r * tr.x[:, st.index("omega_l")], "--", label=r"$r\,\omega_l$")
        ax[0].set_ylabel("speed [m/s]")
    else:
        for j, name in enumerate(st):
            ax[0].plot(tr.t, tr.x[:, j], label=name)
        ax[0].set_ylabel("states")
    ax[0].legend(loc="best", fontsize=8)
    if "theta_d" in st:
        ax[1].plot(tr.t, tr.x[:, st.index("theta_d")], "-")
        a = pb.parameters.get("alpha")
        if a is not None:
            for s in (a, -a):
                ax[1].axhline(s, ls="--", color="0.4", lw=0.8)
        ax[1].set_ylabel(r"$\theta_d$ [rad]")
    else:
        ax[1].plot(tr.t, result.acceleration, "-")
        ax[1].set_ylabel("acceleration")
    ax[2].step(tr.sample_t[:-1], tr.sample_u[:, 0], where="post", label="u")
    if "T_m" in st:
        ax[2].plot(tr.t, tr.x[:, st.index("T_m")], "--", label=r"$T_m$")
    ol = result.open_loop
    if ol is not None and ol.u.size:
        tt = np.append(ol.t, ol.t[-1] + sc.Ts)
        ax[2].step(tt, np.append(ol.u[:, 0], ol.u[-1, 0]), "-.", where="post",
                   label="open-loop optimum")
    for b in baselines:
        ax[2].step(b.trace.sample_t[:-1], b.trace.sample_u[:, 0], where="post", lw=0.7,
                   alpha=0.6, label=f"u ({b.strategy})")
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


def plot_sweep(rows, path):
    """Traverse time and contact jerk per sweep case (bars; failed cases hatched)."""
    plt = _pyplot()
    labels = [r["case"] for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(2, 1, figsize=(max(6.0, 0.45 * len(rows)), 6.0), sharex=True)
    tt = [r["traverse_time"] if r["traverse_time"] is not None else 0.0 for r in rows]
    jk = [abs(r["jerk_at_contact"]) if r["jerk_at_contact"] is not None else 0.0 for r in rows]
    ok = [r["success"] for r in rows]
    ax[0].bar(x, tt, color=["tab:blue" if s else "tab:red" for s in ok])
    ax[0].set_ylabel("traverse time [s]")
    ax[1].bar(x, jk, color=["tab:blue" if s else "tab:red" for s in ok])
    ax[1].set_ylabel("|jerk| at contact [m/s³]")
    ax[1].set_xticks(x)
    ax[1].set_xticklabels(labels, rotation=70, ha="right", fontsize=7)
    ax[0].set_title("robustness sweep (red: contact target not reached)", fontsize=9)
    fig.tight_layout()
    _save(fig, path, plt)
