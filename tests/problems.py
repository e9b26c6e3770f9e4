"""Problems built by hand from the model dataclasses (no spec parser), shared by the tests,
and a flat signature of a synthesis result for comparing runs."""

from __future__ import annotations

import math

import numpy as np

from pwactl.geometry.polytope import Polytope
from pwactl.model import Cost, Mode, Phase, Problem, StopRules


def make_problem(name, modes, xlim, ulim, target_lo, target_hi, stop=None, extra_phase=None):
    """One-phase Problem: box state/input constraints, box target."""
    n = modes[0].A.shape[0]
    m = modes[0].B.shape[1]
    X = Polytope.from_box(-np.asarray(xlim, float), np.asarray(xlim, float))
    U = Polytope.from_box(-np.asarray(ulim, float), np.asarray(ulim, float))
    C = Polytope(np.vstack([np.hstack([X.A, np.zeros((X.n_rows, m))]),
                            np.hstack([np.zeros((U.n_rows, n)), U.A])]),
                 np.concatenate([X.b, U.b]))
    cost = Cost(np.eye(n), np.eye(m), np.eye(n), np.zeros(n), np.zeros(m))
    T = Polytope.from_box(target_lo, target_hi)
    phases = [Phase("main", tuple(md.name for md in modes), C, X, U, T, cost,
                    stop or StopRules(max_steps=4))]
    if extra_phase is not None:
        phases.append(extra_phase(C, X, U, cost))
    return Problem(name, tuple(f"x{i}" for i in range(n)), tuple(f"u{i}" for i in range(m)), {},
                   1.0, tuple(modes), tuple(phases), {}, None, f"# {name}\n", "0" * 64, name)


def double_integrator(stop=None):
    md = Mode("lin", np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[0.5], [1.0]]), np.zeros(2),
              Polytope.universe(2))
    return make_problem("di", [md], [5.0, 2.0], [1.0], [-0.5, -0.5], [0.5, 0.5], stop)


def sincos(stop=None):
    """The PWA example of Bemporad & Morari: rotation by ±pi/3 depending on the sign of x0."""
    def rot(a):
        return 0.8 * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    B = np.array([[0.0], [1.0]])
    m1 = Mode("pos", rot(math.pi / 3), B, np.zeros(2), Polytope(np.array([[-1.0, 0.0]]), [0.0]))
    m2 = Mode("neg", rot(-math.pi / 3), B, np.zeros(2), Polytope(np.array([[1.0, 0.0]]), [0.0]))
    return make_problem("sincos", [m1, m2], [10.0, 10.0], [1.0], [-0.3, -0.3], [0.3, 0.3], stop)


def pwa_1d(stop=None):
    """1-D PWA with an affine term: x+ = 1.2 x + u + 0.1 (x >= 0), x+ = 0.6 x + 0.5 u (x <= 0)."""
    m1 = Mode("right", np.array([[1.2]]), np.array([[1.0]]), np.array([0.1]),
              Polytope(np.array([[-1.0]]), [0.0]))
    m2 = Mode("left", np.array([[0.6]]), np.array([[0.5]]), np.zeros(1),
              Polytope(np.array([[1.0]]), [0.0]))
    return make_problem("pwa1d", [m1, m2], [8.0], [0.4], [-0.1], [0.1], stop)


def layers_signature(result, with_lps=True):
    """Everything a synthesis result holds but timings, as a flat list (LP counts are per
    process: two dask workers in one process share the counter, hence ``with_lps``)."""
    out = []
    for ph in result.phases:
        out.append((ph.phase, ph.stop_reason))
        for L in ph.layers:
            for p in L:
                out.append((p.layer, p.mode, p.successor, p.polytope.A.tobytes(),
                            p.polytope.b.tobytes()))
        for r in ph.diagnostics:
            out.append((r.step, r.generated, r.pruned, r.merged, r.pieces, r.total_pieces,
                        r.volume_fraction) + ((r.lps,) if with_lps else ()))
    return out


def zoh_double_integrator_spec(name, max_steps, extra=""):
    """Spec text: the continuous double integrator, ZOH-discretized, one phase ``park``;
    ``extra`` is appended (e.g. a ``[simulation]`` section)."""
    return f"""
name = "{name}"
[system]
states = ["p", "v"]
inputs = ["u"]
sample_time = 0.5
discretization = "zoh"
[modes.free]
A = [[0, 1], [0, 0]]
B = [0, 1]
[constraints]
states = {{ p = [-4, 4], v = [-2, 2] }}
inputs = {{ u = [-1, 1] }}
[phases.park]
target = ["-0.5 <= p <= 0.5", "-0.5 <= v <= 0.5"]
[phases.park.cost]
Q = [1, 1]
R = 0.1
[phases.park.stop]
max_steps = {max_steps}
until_converged = true
{extra}"""
