"""``pwactl check SPEC``: validate a spec and print the compiled discrete model."""

from __future__ import annotations

import json

import click
import numpy as np

from pwactl import load_spec
from pwactl.spec.set_checks import chebyshev


def _ball(P):
    centre, r = chebyshev(P)
    return (None if centre is None else centre.tolist()), float(r)


def _poly(P):
    c, r = _ball(P)
    return {"A": P.A.tolist(), "b": P.b.tolist(), "chebyshev_centre": c, "chebyshev_radius": r}


def summary(problem):
    """The compiled problem as a JSON-ready dict (what ``--json`` prints)."""
    modes = []
    for md in problem.modes:
        ev = np.linalg.eigvals(md.A)
        modes.append({"name": md.name, "A": md.A.tolist(), "B": md.B.tolist(), "f": md.f.tolist(),
                      "eigenvalues": [[float(e.real), float(e.imag)] for e in ev],
                      "domain": {"A": md.domain.A.tolist(), "b": md.domain.b.tolist()}})
    phases = []
    for ph in problem.phases:
        st = ph.stop
        cov = st.until_covers
        cover = None
        if cov is not None:
            cover = ({"points": cov.points.tolist()} if cov.points is not None else
                     {"box": _poly(cov.box)} if cov.box is not None else
                     {"hull": cov.hull_points.tolist(), "set": _poly(cov.polytope)}
                     if cov.hull_points is not None else
                     {"set": _poly(cov.polytope)} if cov.polytope is not None else
                     {"phase": cov.phase})
        unc = ph.uncertainty
        phases.append({
            "uncertainty": None if unc is None else {
                "parameters": {k: list(v) for k, v in unc.parameters.items()},
                "vertex_models": [len(m) for m in unc.vertex_models],
                "disturbance": [unc.disturbance_lo.tolist(), unc.disturbance_hi.tolist()],
                "gap": [unc.gap_lo.tolist(), unc.gap_hi.tolist()]},
            "name": ph.name, "modes": list(ph.modes), "hands_over_to": ph.hands_over_to,
            "constraints": _poly(ph.constraints), "X": _poly(ph.X), "U": _poly(ph.U),
            "target": _poly(ph.target),
            "cost": {k: getattr(ph.cost, k).tolist() for k in ("Q", "R", "P", "x_ref", "u_ref")},
            "stop": {"max_steps": st.max_steps, "max_regions": st.max_regions,
                     "time_limit": st.time_limit, "until_converged": st.until_converged,
                     "until_covers": cover}})
    sim = problem.simulation
    out = {"name": problem.name, "source": problem.source, "spec_hash": problem.spec_hash,
           "states": list(problem.states), "inputs": list(problem.inputs),
           "units": problem.units, "Ts": problem.Ts, "discretization": problem.discretization,
           "input_delay": problem.input_delay,
           "parameters": problem.parameters, "modes": modes, "phases": phases,
           "simulation": None}
    if sim is not None:
        out["simulation"] = {
            "x0": sim.x0.tolist(), "u0": None if sim.u0 is None else sim.u0.tolist(),
            "initial_condition": sim.initial_condition, "initial_mode": sim.initial_mode,
            "duration": sim.t_end, "setpoints": sim.setpoints,
            "lq_mode": sim.lq_mode, "options": sim.options}
    return out


def uncertainty_line(unc, prob):
    """One line: the phase's parameter intervals, vertex models, disturbance and gap boxes."""
    params = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in unc.parameters.items())
    models = max((len(m) for m in unc.vertex_models), default=1)

    def box(lo, hi):
        on = [j for j in range(prob.n) if lo[j] != 0.0 or hi[j] != 0.0]
        return ", ".join(f"{prob.states[j]} [{lo[j]:.3g}, {hi[j]:.3g}]" for j in on) or "none"

    return (f"robust: parameters {params or 'none'} ({models} vertex models per mode at most); "
            f"disturbance {box(unc.disturbance_lo, unc.disturbance_hi)}; "
            f"discretisation gap {box(unc.gap_lo, unc.gap_hi)}")


def _mat(M, indent="      "):
    with np.printoptions(precision=6, suppress=False, linewidth=110):
        return "\n".join(indent + line for line in np.array2string(np.asarray(M)).splitlines())


def _names(names, x):
    return ", ".join(f"{n}={v:.6g}" for n, v in zip(names, x))


def render(problem):
    """Human-readable summary of a compiled problem."""
    p = problem
    units = [f"{s} [{p.units[s]}]" if s in p.units else s for s in p.states]
    iunits = [f"{s} [{p.units[s]}]" if s in p.units else s for s in p.inputs]
    lines = [f"spec {p.source}  (sha256 {p.spec_hash[:12]})",
             f"problem {p.name}: {p.n} states ({', '.join(units)}), {p.m} inputs "
             f"({', '.join(iunits)})",
             f"sample time {p.Ts:g} s, discretization {p.discretization}"
             + (" (exact ZOH of the continuous affine model)" if p.discretization == "zoh" else "")]
    if p.input_delay:
        lines.append(f"input delay {p.input_delay} sample(s): the last {p.n - p.n_plant} states "
                     f"are the pending inputs ({', '.join(p.states[p.n_plant:])})")
    lines += ["", f"modes ({len(p.modes)}):"]
    for md in p.modes:
        ev = np.linalg.eigvals(md.A)
        lines += [f"  {md.name}: domain {md.domain.n_rows} inequalities",
                  "    A =", _mat(md.A), "    B =", _mat(md.B), "    f =", _mat(md.f),
                  "    eigenvalues: " + ", ".join(
                      f"{e.real:.6g}{e.imag:+.6g}j" if abs(e.imag) > 0 else f"{e.real:.6g}"
                      for e in ev)]
    lines += ["", f"phases ({len(p.phases)}): "
              + " -> ".join(ph.name for ph in p.phases)]
    for ph in p.phases:
        lines.append(f"  {ph.name}: modes {', '.join(ph.modes)}"
                     + (f"; hands over to {ph.hands_over_to}" if ph.hands_over_to else ""))
        for label, P in (("constraints (x,u)", ph.constraints), ("X", ph.X), ("U", ph.U),
                         ("target", ph.target)):
            c, r = _ball(P)
            lines.append(f"    {label}: {P.n_rows} rows, Chebyshev radius {r:.4g}")
        c, _ = _ball(ph.target)
        lines.append(f"    target centre: {_names(p.states, c)}")
        if ph.uncertainty is not None:
            lines.append("    " + uncertainty_line(ph.uncertainty, p))
        st = ph.stop
        rules = [f"{k}={v}" for k, v in (("max_steps", st.max_steps),
                                          ("max_regions", st.max_regions),
                                          ("time_limit", st.time_limit)) if v is not None]
        if st.until_converged:
            rules.append("until_converged")
        cov = st.until_covers
        if cov is not None:
            rules.append("until_covers " + (
                f"{len(cov.points)} point(s)" if cov.points is not None
                else "a box" if cov.box is not None
                else f"the hull of {len(cov.hull_points)} points ({cov.polytope.n_rows} rows)"
                if cov.hull_points is not None
                else f"a set of {cov.polytope.n_rows} inequalities" if cov.polytope is not None
                else f"phase {cov.phase}'s target"))
        lines.append("    stop: " + ", ".join(rules))
    sim = p.simulation
    if sim is not None:
        lines += ["", f"simulation: {sim.t_end:g} s from {sim.initial_condition}"
                  + (f" (mode {sim.initial_mode})" if sim.initial_mode else ""),
                  f"  x0: {_names(p.states, sim.x0)}"]
        if sim.u0 is not None:
            lines.append(f"  u0: {_names(p.inputs, sim.u0)}")
        if sim.setpoints:
            lines.append("  setpoints: " + ", ".join(f"{k}={v:g}" for k, v in sim.setpoints.items()))
    lines += ["", "ok"]
    return "\n".join(lines)


@click.command("check")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the compiled problem as JSON.")
def command(spec, as_json):
    """Validate SPEC and print the compiled discrete-time model.

    Prints each mode's discrete matrices and eigenvalues, the constraint sets
    with their Chebyshev radius, the targets, the phase chain and the
    simulation's initial state.  Exit 0 when the spec is valid, 2 otherwise.
    """
    problem = load_spec(spec)
    if as_json:
        click.echo(json.dumps(summary(problem), indent=1))
    else:
        click.echo(render(problem))
