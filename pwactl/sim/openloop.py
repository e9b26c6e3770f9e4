"""The open-loop minimum-time optimum on the discrete PWA model (the paper's lower limit).

Phase by phase: the smallest ``N`` for which an input sequence drives the discrete PWA
model from the phase's initial state into its target within its constraints, found by
solving a mixed-integer feasibility problem for ``N = 1, 2, ...``
(:func:`scipy.optimize.milp`, HiGHS).  Mode selection is big-M: binary ``d[k, i]``
(one per step and mode of the phase, summing to one) switches on mode ``i``'s domain
``H_i x_k <= K_i`` and its dynamics ``x_{k+1} = A_i x_k + B_i u_k + f_i``; each ``M`` is the
tightest bound of the row over the phase's bounding box.  Among the minimum-time
sequences the one with the least total input variation ``sum |u_k - u_{k-1}|`` is taken.
The next phase starts from the state the previous one ended in.  So the first phase's time
is a lower limit of every closed loop from ``x0``, but a later phase's is not: a closed loop
may reach an earlier target later, in a state from which the next target is nearer (an
independent test saw a two-phase 1-D loop beat the chain by one step).  A joint optimum
over all phases would need the hand-over step as a decision; it is not computed.

The result is re-simulated on the discrete PWA model with the modes chosen by the state
(not by the MILP) and checked against the targets, so round-off in the big-M rows cannot
go unnoticed.
"""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import lil_matrix

from pwactl.errors import SimulationError
from pwactl.geometry.operations import bounding_box
from pwactl.geometry.tolerances import CONTAIN_TOL, MILP_REPLAY_TOL

__all__ = ["OpenLoopPhase", "OpenLoopOptimum", "minimum_time_open_loop", "DEFAULT_MAX_STEPS"]

#: Largest horizon tried per phase unless ``max_steps`` is given.
DEFAULT_MAX_STEPS = 80
#: Wall-clock limit handed to HiGHS per MILP [s].
MILP_TIME_LIMIT = 60.0


@dataclass(frozen=True, eq=False)
class OpenLoopPhase:
    """One phase of the optimum: ``steps`` inputs ``u`` (steps, m), states ``x`` (steps+1, n),
    the modes the MILP chose, and whether the discrete re-simulation reaches the target."""

    phase: str
    steps: int
    u: np.ndarray
    x: np.ndarray
    modes: tuple
    verified: bool
    milps: int


@dataclass(frozen=True, eq=False)
class OpenLoopOptimum:
    """The phase-by-phase optimum; ``times[p]`` is when phase ``p``'s target is reached."""

    phases: tuple
    Ts: float

    @property
    def times(self):
        out, k = {}, 0
        for ph in self.phases:
            k += ph.steps
            out[ph.phase] = k * self.Ts
        return out

    @property
    def u(self):
        return np.vstack([ph.u for ph in self.phases]) if self.phases else np.zeros((0, 1))

    @property
    def t(self):
        return np.arange(self.u.shape[0]) * self.Ts


@contextlib.contextmanager
def _quiet_native_stdout():
    """Silence HiGHS' native diagnostics (printed on file descriptor 1, past Python's
    ``sys.stdout``), which would corrupt ``--json`` output."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # captured stdout without a descriptor
        fd = 1
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def _box(phase, n, m):
    lo, hi = bounding_box(phase.constraints)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise SimulationError(f"phases.{phase.name}: the constraints are unbounded; the open-loop "
                              "MILP needs finite big-M bounds")
    return lo, hi


def _row_range(c, lo, hi):
    """Min and max of ``c . z`` over the box ``lo <= z <= hi``."""
    return float(np.sum(np.minimum(c * lo, c * hi))), float(np.sum(np.maximum(c * lo, c * hi)))


def _solve_horizon(problem, phase, x_init, N, u_before):
    n, m = problem.n, problem.m
    modes = [problem.mode(name) for name in phase.modes]
    nm = len(modes)
    lo, hi = _box(phase, n, m)
    xlo, xhi = lo[:n], hi[:n]
    # layout: x_0..x_N | u_0..u_{N-1} | d[k,i] | w_k (|u_k - u_{k-1}|, per input)
    ix = lambda k: k * n                                       # noqa: E731
    iu = lambda k: (N + 1) * n + k * m                          # noqa: E731
    idd = lambda k, i: (N + 1) * n + N * m + k * nm + i          # noqa: E731
    iw = lambda k: (N + 1) * n + N * m + N * nm + k * m          # noqa: E731
    nv = (N + 1) * n + N * m + N * nm + N * m
    rows_A, rlo, rhi = [], [], []
    Cx, Cb = phase.constraints.A, phase.constraints.b

    def add(coefs, lo_, hi_):
        rows_A.append(coefs)
        rlo.append(lo_)
        rhi.append(hi_)

    for k in range(N):
        for a, b in zip(Cx, Cb):                                 # (x_k, u_k) in the constraints
            add({**{ix(k) + j: a[j] for j in range(n) if a[j]},
                 **{iu(k) + j: a[n + j] for j in range(m) if a[n + j]}}, -np.inf, b)
        add({idd(k, i): 1.0 for i in range(nm)}, 1.0, 1.0)
        for i, md in enumerate(modes):
            for h, kk in zip(md.domain.A, md.domain.b):            # H x_k <= K + M (1 - d)
                M = max(0.0, _row_range(h, xlo, xhi)[1] - kk)
                add({**{ix(k) + j: h[j] for j in range(n) if h[j]}, idd(k, i): M}, -np.inf, kk + M)
            for r in range(n):                                     # dynamics row r, big-M
                c = np.concatenate([-md.A[r], -md.B[r]])
                lo_c, hi_c = _row_range(c, lo, hi)
                up = xhi[r] + hi_c - md.f[r]
                dn = xlo[r] + lo_c - md.f[r]
                Mu, Md = max(0.0, up), max(0.0, -dn)
                base = {ix(k + 1) + r: 1.0}
                for j in range(n):
                    if md.A[r, j]:
                        base[ix(k) + j] = base.get(ix(k) + j, 0.0) - md.A[r, j]
                for j in range(m):
                    if md.B[r, j]:
                        base[iu(k) + j] = -md.B[r, j]
                add({**base, idd(k, i): Mu}, -np.inf, md.f[r] + Mu)
                add({**base, idd(k, i): -Md}, md.f[r] - Md, np.inf)
        for j in range(m):                                         # w >= |u_k - u_{k-1}|
            prev = {} if k == 0 else {iu(k - 1) + j: -1.0}
            c0 = float(u_before[j]) if k == 0 else 0.0
            add({iu(k) + j: 1.0, **prev, iw(k) + j: -1.0}, -np.inf, c0)
            add({iu(k) + j: -1.0, **{q: -v for q, v in prev.items()}, iw(k) + j: -1.0}, -np.inf, -c0)
    for a, b in zip(np.vstack([phase.X.A, phase.target.A]), np.concatenate([phase.X.b, phase.target.b])):
        add({ix(N) + j: a[j] for j in range(n) if a[j]}, -np.inf, b)
    A = lil_matrix((len(rows_A), nv))
    for q, coefs in enumerate(rows_A):
        for j, v in coefs.items():
            A[q, j] = v
    vlo, vhi = np.full(nv, -np.inf), np.full(nv, np.inf)
    for k in range(N + 1):
        vlo[ix(k):ix(k) + n], vhi[ix(k):ix(k) + n] = xlo, xhi
    vlo[:n] = vhi[:n] = x_init
    for k in range(N):
        vlo[iu(k):iu(k) + m], vhi[iu(k):iu(k) + m] = lo[n:], hi[n:]
        vlo[idd(k, 0):idd(k, 0) + nm], vhi[idd(k, 0):idd(k, 0) + nm] = 0.0, 1.0
        vlo[iw(k):iw(k) + m] = 0.0
    integrality = np.zeros(nv)
    integrality[(N + 1) * n + N * m:(N + 1) * n + N * m + N * nm] = 1
    cost = np.zeros(nv)
    cost[iw(0):] = 1.0
    with _quiet_native_stdout():
        res = milp(cost, integrality=integrality, bounds=Bounds(vlo, vhi),
                   constraints=LinearConstraint(A.tocsr(), rlo, rhi),
                   options={"time_limit": MILP_TIME_LIMIT})
    if res.status == 2 or res.x is None:        # infeasible (or no point found)
        return None
    if res.status not in (0, 1):
        raise SimulationError(f"open-loop MILP (phase {phase.name}, N={N}): {res.message}")
    z = res.x
    X = z[:(N + 1) * n].reshape(N + 1, n)
    U = z[(N + 1) * n:(N + 1) * n + N * m].reshape(N, m)
    D = z[(N + 1) * n + N * m:(N + 1) * n + N * m + N * nm].reshape(N, nm)
    return X, U, tuple(phase.modes[int(i)] for i in np.argmax(D, axis=1))


def _replay(problem, phase, x_init, U):
    """Discrete PWA replay with the mode chosen by the state; True if the target is reached."""
    x = np.asarray(x_init, float)
    for u in U:
        cands = [problem.mode(nm) for nm in phase.modes if problem.mode(nm).domain.contains_point(x)]
        if not cands:
            return False
        md = cands[0]
        x = md.A @ x + md.B @ u + md.f
    return bool(phase.target.contains_point(x, tol=max(CONTAIN_TOL, MILP_REPLAY_TOL)))


def minimum_time_open_loop(problem, x0, phase_names=None, u_before=None, max_steps=None):
    """Minimum-time input sequence from ``x0``, phase by phase.

    Parameters
    ----------
    problem : pwactl.model.Problem
    x0 : array_like
    phase_names : sequence of str, optional
        Phases in order (default: all, in the problem's order).
    u_before : array_like, optional
        Input before the first step (for the input-variation tie-break).
    max_steps : int, optional
        Largest horizon tried per phase (default ``DEFAULT_MAX_STEPS``).

    Returns
    -------
    OpenLoopOptimum
        Phases that could not be completed within ``max_steps`` end the list.
    """
    names = [ph.name for ph in problem.phases] if phase_names is None else list(phase_names)
    N_max = DEFAULT_MAX_STEPS if max_steps is None else int(max_steps)
    x = np.asarray(x0, float)
    u_prev = np.zeros(problem.m) if u_before is None else np.asarray(u_before, float).reshape(-1)
    out = []
    for name in names:
        phase = problem.phase(name)
        if phase.target.contains_point(x):          # already there: zero steps
            out.append(OpenLoopPhase(name, 0, np.zeros((0, problem.m)), x[None, :].copy(), (),
                                     True, 0))
            continue
        found = None
        for N in range(1, N_max + 1):
            sol = _solve_horizon(problem, phase, x, N, u_prev)
            if sol is not None:
                found = (N, sol)
                break
        if found is None:
            break
        N, (X, U, chosen) = found
        out.append(OpenLoopPhase(name, N, U, X, chosen, _replay(problem, phase, x, U), N))
        x, u_prev = X[-1], U[-1]
    return OpenLoopOptimum(tuple(out), float(problem.Ts))
