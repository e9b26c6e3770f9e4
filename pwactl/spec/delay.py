"""``[system] input_delay = d``: the problem augmented with the last d inputs as states.

The plant applies each input d samples late: ``x+ = A x + B u_{k-d} + f``.  The compiled
problem's state is ``(x, b)`` with the buffer ``b = (u_{k-1}, ..., u_{k-d})`` (most recent
first, named ``<input>_delay<j>``); ``b+ = (u_k, b_1, ..., b_{d-1})``.  Constraints,
targets and cover sets take the buffer free within U; costs give it zero weight; the
uncertainty's vertex models are augmented the same way (the buffer is exact: no gap, no
disturbance).  docs/spec.md, "Input delay".
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pwactl.geometry import Polytope
from pwactl.model import Cost, CoverSet, Mode, Uncertainty

from .set_checks import chebyshev

__all__ = ["buffer_names", "augment_model", "augment_problem_parts", "buffer_fill",
           "apply_input_delay", "MAX_INPUT_DELAY"]

#: The largest ``input_delay`` a spec may give (samples).  Each sample adds ``m`` states,
#: and pre-sets in the augmented dimension grow with it; a delay of 100 000 asked for a
#: 75 GiB matrix before this bound.  It also bounds ``[simulation.options] input_delay``.
MAX_INPUT_DELAY = 64


def buffer_names(inputs, d):
    """``u_delay1, ..., u_delayd`` per input, most recent first (inputs inner)."""
    return tuple(f"{u}_delay{j}" for j in range(1, d + 1) for u in inputs)


def augment_model(A, B, f, d):
    """The discrete ``(A, B, f)`` with d samples of input delay, over ``(x, b)``."""
    n, m = B.shape
    N = n + m * d
    Aa = np.zeros((N, N))
    Aa[:n, :n] = A
    Aa[:n, n + m * (d - 1):] = B                      # the plant applies b_d = u_{k-d}
    Aa[n + m:, n:n + m * (d - 1)] = np.eye(m * (d - 1))  # b_{j+1}+ = b_j
    Ba = np.zeros((N, m))
    Ba[n:n + m] = np.eye(m)                           # b_1+ = u_k
    return Aa, Ba, np.r_[np.asarray(f, float), np.zeros(m * d)]


def _lift_states(P, n, m, d, U):
    """``P`` over x (n columns) -> ``P x U^d`` over ``(x, b)``."""
    N = n + m * d
    rows = [np.hstack([P.A, np.zeros((P.n_rows, m * d))])]
    b = [P.b]
    for j in range(d):
        r = np.zeros((U.n_rows, N))
        r[:, n + j * m:n + (j + 1) * m] = U.A
        rows.append(r)
        b.append(U.b)
    return Polytope(np.vstack(rows), np.concatenate(b), normalise=False)


def _lift_joint(P, n, m, d, U):
    """Joint ``(x, u)`` rows -> ``(x, b, u)`` rows with every buffer entry in U."""
    N = n + m * d
    rows = [np.hstack([P.A[:, :n], np.zeros((P.n_rows, m * d)), P.A[:, n:]])]
    b = [P.b]
    for j in range(d):
        r = np.zeros((U.n_rows, N + m))
        r[:, n + j * m:n + (j + 1) * m] = U.A
        rows.append(r)
        b.append(U.b)
    return Polytope(np.vstack(rows), np.concatenate(b), normalise=False)


def buffer_fill(U, u0, m, d):
    """The buffer before t = 0: ``u0`` d times, or the Chebyshev centre of U without it."""
    if u0 is not None:
        fill = np.asarray(u0, float)
    else:
        fill, _ = chebyshev(U)
    return np.tile(fill, d)


def _cover(cov, n, m, d, U, u0):
    if cov is None or cov.phase is not None:
        return cov
    if cov.points is not None:
        buf = buffer_fill(U, u0, m, d)
        return CoverSet(points=np.hstack([cov.points, np.tile(buf, (len(cov.points), 1))]))
    if cov.box is not None:
        return CoverSet(box=_lift_states(cov.box, n, m, d, U))
    return CoverSet(polytope=_lift_states(cov.polytope, n, m, d, U))


def _uncertainty(unc, n, m, d):
    if unc is None:
        return None
    zeros = np.zeros(m * d)
    return Uncertainty(
        parameters=unc.parameters,
        disturbance_lo=np.r_[unc.disturbance_lo, zeros],
        disturbance_hi=np.r_[unc.disturbance_hi, zeros],
        vertex_models=tuple(tuple(augment_model(A, B, f, d) for A, B, f in models)
                            for models in unc.vertex_models),
        gap_lo=np.r_[unc.gap_lo, zeros], gap_hi=np.r_[unc.gap_hi, zeros],
        gap_levels=tuple((g, np.r_[lo, zeros], np.r_[hi, zeros])
                         for g, lo, hi in unc.gap_levels))


def augment_problem_parts(modes, phases, states, units, inputs, d, u0):
    """Modes, phases, state names and units of the delayed problem (d >= 1).

    The augmented modes carry no continuous model (``Ac`` is None): their plant is the
    delay-free one.  Cover points get the buffer ``u0`` (the input held before t = 0),
    or the Chebyshev centre of U without one.
    """
    n, m = len(states), len(inputs)
    names = buffer_names(inputs, d)
    out_units = dict(units)
    for j in range(d):
        for k, u in enumerate(inputs):
            if u in units:
                out_units[names[j * m + k]] = units[u]
    out_modes = []
    for md in modes:
        A, B, f = augment_model(md.A, md.B, md.f, d)
        dom = Polytope(np.hstack([md.domain.A, np.zeros((md.domain.n_rows, m * d))]),
                       md.domain.b, normalise=False)
        out_modes.append(Mode(md.name, A, B, f, dom))
    out_phases = []
    for ph in phases:
        U = ph.U
        c = ph.cost
        N = n + m * d

        def pad(W):
            out = np.zeros((N, N))
            out[:n, :n] = W
            return out

        cost = Cost(Q=pad(c.Q), R=c.R, P=pad(c.P),
                    x_ref=np.r_[c.x_ref, np.tile(c.u_ref, d)], u_ref=c.u_ref)
        stop = dataclasses.replace(ph.stop, until_covers=_cover(ph.stop.until_covers, n, m, d,
                                                                 U, u0))
        out_phases.append(dataclasses.replace(
            ph, constraints=_lift_joint(ph.constraints, n, m, d, U),
            X=_lift_states(ph.X, n, m, d, U), U=U, target=_lift_states(ph.target, n, m, d, U),
            cost=cost, stop=stop, uncertainty=_uncertainty(ph.uncertainty, n, m, d)))
    return tuple(out_modes), tuple(out_phases), tuple(states) + names, out_units


def apply_input_delay(src, d, modes, phases, states, units, inputs, params, simulation, U0):
    """``load_spec``'s delay step: the augmented modes, phases, states, units and the
    simulation with ``x0`` extended by the buffer (``U0``: the global input set)."""
    clash = [b for b in buffer_names(inputs, d) if b in set(params) | set(states) | set(inputs)]
    if clash:
        raise src.error("system.input_delay", f"the delay buffer state {clash[0]!r} clashes "
                        "with a parameter, state or input of that name")
    u0 = simulation.u0 if simulation is not None else None
    modes, phases, states, units = augment_problem_parts(modes, phases, states, units, inputs,
                                                         d, u0)
    if simulation is not None:
        simulation = dataclasses.replace(simulation, x0=np.r_[
            simulation.x0, buffer_fill(U0, u0, len(inputs), d)])
    return modes, phases, states, units, simulation
