"""Test oracle: the minimum number of steps to a phase's target on the discrete PWA model.

An independent reference for the synthesis' layers: one mixed-integer program per state
(scipy.optimize.milp, HiGHS), built here from the compiled problem's data alone (modes'
discrete A, B, f and domains, the phase's joint constraints, modes and target).  Nothing
of pwactl's synthesis, geometry or ``pwactl/sim/openloop.py`` is used.

Formulation, horizon N, in scaled variables ``z = (x - c) / s`` where ``[c - s, c + s]`` is
the bounding box of the phase's X (so every state variable lies in [-1, 1] and each big-M is
O(1)), inputs likewise from the box of U:

* ``t_k`` binary (k = 0..N), ``sum t_k = 1``: the target is reached at step k, and
  ``G_T z_k <= h_T + M (1 - t_k)``; the objective is ``sum k t_k``;
* ``d_{k,i}`` binary (k < N, i a mode of the phase), ``sum_i d_{k,i} = 1 - sum_{j<=k} t_j``
  (one mode while the target is not yet reached, none after): mode i's domain rows and its
  dynamics ``z_{k+1} = Az_i z_k + Bz_i w_k + fz_i`` hold when ``d_{k,i} = 1`` (big-M, each M
  the row's largest violation over the variable box);
* the phase's joint (x, u) constraints hold at every step before the target is reached.

``depth`` (scaled units, rows of unit norm) asks every state after the first to lie that far
inside its mode's domain, the phase's X and (the last one) the target: the synthesis' own
``margin`` steers each successor that deep, so ``min_steps(..., depth=margin)`` is what a
margin-``margin`` synthesis can achieve at best and ``depth=0`` the true minimum.

Every MILP status is checked.  The MILP accepts small big-M slack (HiGHS' integrality and
feasibility tolerances), so an optimum is replayed: an LP over the chosen mode sequence
without big-M (:func:`replay_depth`) gives how deep inside every constraint the best
trajectory with those modes can stay; a negative depth beyond ``REPLAY_TOL`` is an error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, linprog, milp
from scipy.sparse import coo_matrix

__all__ = ["PhaseModel", "MinSteps", "phase_model", "all_phases_box", "min_steps", "min_steps_big_m",
           "min_steps_checked", "replay_depth", "REPLAY_TOL",
           "first_layer", "tip_in_state", "envelope_vertices", "envelope_samples",
           "approach_target_samples", "ENVELOPE"]

#: An optimum whose replayed trajectory is deeper than ``-REPLAY_TOL`` (scaled units) is
#: accepted; HiGHS' default feasibility tolerances are 1e-7 (primal) and 1e-6 (integrality).
REPLAY_TOL = 1e-6
#: Wall-clock limit per MILP [s]; reaching it is an error, not an answer.
MILP_TIME_LIMIT = 120.0
#: HiGHS presolve off: on the powertrain's approach phase (x0 of the Fig. 3 scenario, depth
#: 5e-6, scaled to all phases' box) presolve declared the 16-step hull MILP infeasible
#: although the 15-step one is feasible (and every 15-step solution is a 16-step one).
PRESOLVE = False


def _solve(cost, rows, nvar, integrality, lb, ub, x0):
    """HiGHS' optimum of one formulation, None when it is infeasible; any other status
    raises."""
    res = milp(cost, constraints=rows.constraint(nvar), integrality=integrality,
               bounds=Bounds(lb, ub),
               options={"time_limit": MILP_TIME_LIMIT, "mip_rel_gap": 0.0, "presolve": PRESOLVE})
    if res.status == 2:
        return None
    if res.status != 0 or res.x is None:
        raise RuntimeError(f"MILP from x0 = {np.asarray(x0).tolist()}: status {res.status} "
                           f"({res.message})")
    return res

def _unit_rows(G, h):
    G = np.asarray(G, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64).reshape(-1)
    nrm = np.linalg.norm(G, axis=1)
    keep = nrm > 1e-12
    if np.any(~keep & (h < 0)):
        raise ValueError("an infeasible zero row")
    return G[keep] / nrm[keep, None], h[keep] / nrm[keep]


def _box(G, h, dim):
    """Bounding box of ``{v : G v <= h}`` by 2 dim LPs (HiGHS)."""
    lo, hi = np.empty(dim), np.empty(dim)
    for j in range(dim):
        for sign, out in ((1.0, lo), (-1.0, hi)):
            c = np.zeros(dim)
            c[j] = sign
            res = linprog(c, A_ub=G, b_ub=h, bounds=[(None, None)] * dim, method="highs")
            if res.status != 0:
                raise ValueError(f"bounding box LP of axis {j}: {res.message}")
            out[j] = res.x[j]
    return lo, hi


@dataclass(frozen=True)
class PhaseModel:
    """One phase in scaled coordinates ``x = cx + sx z``, ``u = cu + su w``."""

    n: int
    m: int
    cx: np.ndarray
    sx: np.ndarray
    cu: np.ndarray
    su: np.ndarray
    modes: tuple      # (name, Az, Bz, fz, Gd, hd): dynamics and domain rows in z
    Gc: np.ndarray    # joint constraint rows in (z, w)
    hc: np.ndarray
    Gx: np.ndarray    # the state-only rows of the joint constraints (X), in z
    hx: np.ndarray
    Gt: np.ndarray    # target rows in z
    ht: np.ndarray

    def scale(self, x):
        return (np.asarray(x, dtype=np.float64) - self.cx) / self.sx


def all_phases_box(problem):
    """``(lo, hi)`` over (x, u): the union of every phase's constraint box, which is what
    the synthesis scales to [-1, 1] (docs/reach.md, "Scaled coordinates"); ``depth``
    against a synthesis' ``margin`` must be measured in these coordinates."""
    boxes = [_box(np.asarray(ph.constraints.A, float), np.asarray(ph.constraints.b, float),
                  problem.n + problem.m) for ph in problem.phases]
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def phase_model(problem, phase_name, box=None) -> PhaseModel:
    """Read a phase's data from a compiled :class:`pwactl.model.Problem` and scale it:
    ``box = (lo, hi)`` over (x, u) maps to [-1, 1] (default: the phase's own constraint
    box; it must contain it, e.g. :func:`all_phases_box`)."""
    ph = problem.phase(phase_name)
    n, m = problem.n, problem.m
    C = np.asarray(ph.constraints.A, dtype=np.float64)
    d = np.asarray(ph.constraints.b, dtype=np.float64)
    lo, hi = _box(C, d, n + m)
    if box is not None:
        blo, bhi = (np.asarray(v, dtype=np.float64) for v in box)
        if np.any(blo > lo + 1e-9 * (1 + abs(lo))) or np.any(bhi < hi - 1e-9 * (1 + abs(hi))):
            raise ValueError(f"phase {phase_name}: the box does not contain its constraints")
        lo, hi = blo, bhi
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        raise ValueError(f"phase {phase_name}: the constraints do not bound a box")
    c, s = 0.5 * (lo + hi), 0.5 * (hi - lo)
    cx, sx, cu, su = c[:n], s[:n], c[n:], s[n:]
    # rows g . v <= h in v = c + s * y become (g * s) . y <= h - g . c
    Gc, hc = _unit_rows(C * s, d - C @ c)
    state_only = np.abs(Gc[:, n:]).max(axis=1, initial=0.0) == 0.0
    Gx, hx = Gc[state_only, :n], hc[state_only]
    T = ph.target
    Gt, ht = _unit_rows(np.asarray(T.A) * sx, np.asarray(T.b) - np.asarray(T.A) @ cx)
    modes = []
    for name in ph.modes:
        md = problem.mode(name)
        A = np.asarray(md.A, dtype=np.float64)
        B = np.asarray(md.B, dtype=np.float64).reshape(n, m)
        f = np.asarray(md.f, dtype=np.float64).reshape(n)
        Az = A * sx[None, :] / sx[:, None]
        Bz = B * su[None, :] / sx[:, None]
        fz = (A @ cx + B @ cu + f - cx) / sx
        D = md.domain
        Gd, hd = _unit_rows(np.asarray(D.A) * sx, np.asarray(D.b) - np.asarray(D.A) @ cx)
        modes.append((name, Az, Bz, fz, Gd, hd))
    return PhaseModel(n, m, cx, sx, cu, su, tuple(modes), Gc, hc, Gx, hx, Gt, ht)


@dataclass(frozen=True)
class MinSteps:
    """The oracle's answer: ``steps`` (None: the target is not reachable within the
    horizon), the optimal modes, inputs and states (user units), and the replayed depth."""

    steps: int | None
    modes: tuple = ()
    u: np.ndarray | None = None
    x: np.ndarray | None = None
    depth: float = float("nan")


class _Rows:
    """Sparse constraint rows ``lo <= a . v <= hi`` collected one by one."""

    def __init__(self):
        self.r, self.c, self.v, self.lo, self.hi = [], [], [], [], []

    def add(self, cols, vals, lo, hi):
        k = len(self.lo)
        for j, a in zip(cols, vals):
            if a != 0.0:
                self.r.append(k)
                self.c.append(j)
                self.v.append(float(a))
        self.lo.append(lo)
        self.hi.append(hi)

    def constraint(self, nvar):
        A = coo_matrix((self.v, (self.r, self.c)), shape=(len(self.lo), nvar)).tocsr()
        return LinearConstraint(A, np.array(self.lo), np.array(self.hi))


def _row_max(g):
    """Largest value of ``g . y`` over the box ``y in [-1, 1]``."""
    return float(np.abs(g).sum())


def min_steps_big_m(model: PhaseModel, x0, max_steps: int, depth: float = 0.0) -> MinSteps:
    """Fewest steps from ``x0`` into the target within ``max_steps``: the big-M formulation
    of the module docstring."""
    n, m, N = model.n, model.m, int(max_steps)
    z0 = model.scale(x0)
    if np.any(np.abs(z0) > 1.0 + 1e-9):
        return MinSteps(None)  # outside the phase's box, so outside X
    nm = len(model.modes)
    # variable layout: z_0..z_N, w_0..w_{N-1}, t_0..t_N, d_{k,i}
    iz = lambda k: k * n  # noqa: E731
    iw = lambda k: (N + 1) * n + k * m  # noqa: E731
    it = lambda k: (N + 1) * n + N * m + k  # noqa: E731
    idl = lambda k, i: (N + 1) * n + N * m + (N + 1) + k * nm + i  # noqa: E731
    nvar = idl(N, 0)
    lb, ub = np.full(nvar, -1.0), np.full(nvar, 1.0)
    lb[it(0):], ub[it(0):] = 0.0, 1.0
    lb[iz(0):iz(0) + n] = ub[iz(0):iz(0) + n] = np.clip(z0, -1.0, 1.0)
    integrality = np.zeros(nvar)
    integrality[it(0):] = 1
    rows = _Rows()
    rows.add([it(k) for k in range(N + 1)], [1.0] * (N + 1), 1.0, 1.0)
    for k in range(N + 1):
        dk = depth if k > 0 else 0.0
        zc = list(range(iz(k), iz(k) + n))
        for g, h in zip(model.Gt, model.ht):  # target when t_k = 1
            M = max(_row_max(g) - (h - dk), 0.0)
            rows.add(zc + [it(k)], list(g) + [M], -np.inf, h - dk + M)
        before = [it(j) for j in range(k)]
        for g, h in zip(model.Gx, model.hx):  # X, depth dk inside, until the target is reached
            if k > 0:
                M = max(_row_max(g) - (h - dk), 0.0)
                rows.add(zc + before, list(g) + [-M] * len(before), -np.inf, h - dk)
        if k == N:
            break
        wc = list(range(iw(k), iw(k) + m))
        done = [it(j) for j in range(k + 1)]
        # sum_i d_{k,i} + sum_{j<=k} t_j = 1
        rows.add([idl(k, i) for i in range(nm)] + done, [1.0] * (nm + len(done)), 1.0, 1.0)
        # joint constraints while active: g . (z, w) <= h + M (sum_{j<=k} t_j)
        for g, h in zip(model.Gc, model.hc):
            M = max(_row_max(g) - h, 0.0)
            rows.add(zc + wc + done, list(g) + [-M] * len(done), -np.inf, h)
        zn = list(range(iz(k + 1), iz(k + 1) + n))
        for i, (_, Az, Bz, fz, Gd, hd) in enumerate(model.modes):
            di = idl(k, i)
            for g, h in zip(Gd, hd):  # the domain at z_k
                M = max(_row_max(g) - (h - dk), 0.0)
                rows.add(zc + [di], list(g) + [M], -np.inf, h - dk + M)
            for r in range(n):  # z_{k+1,r} - Az_r z_k - Bz_r w_k = fz_r when d = 1
                coef = [1.0] + list(-Az[r]) + list(-Bz[r])
                span = _row_max(np.array(coef))
                Mhi, Mlo = span - fz[r], span + fz[r]
                cols = [zn[r]] + zc + wc
                rows.add(cols + [di], coef + [Mhi], -np.inf, fz[r] + Mhi)
                rows.add(cols + [di], coef + [-Mlo], fz[r] - Mlo, np.inf)
    cost = np.zeros(nvar)
    cost[it(0):it(0) + N + 1] = np.arange(N + 1, dtype=np.float64)
    res = _solve(cost, rows, nvar, integrality, lb, ub, x0)
    if res is None:
        return MinSteps(None)
    v = res.x
    steps = int(round(float(np.dot(np.arange(N + 1), v[it(0):it(0) + N + 1]))))
    modes = tuple(int(np.argmax(v[idl(k, 0):idl(k, 0) + nm])) for k in range(steps))
    Z = v[:(N + 1) * n].reshape(N + 1, n)[:steps + 1]
    W = v[iw(0):iw(0) + N * m].reshape(N, m)[:steps]
    got = replay_depth(model, x0, modes, depth)
    if not got[0] >= -REPLAY_TOL:
        raise RuntimeError(f"MILP from x0 = {np.asarray(x0).tolist()}: its mode sequence "
                           f"{modes} replays {got[0]:.3g} outside the constraints")
    return MinSteps(steps, tuple(model.modes[i][0] for i in modes),
                    model.cu + model.su * W, model.cx + model.sx * Z, got[0])


def min_steps(model: PhaseModel, x0, max_steps: int, depth: float = 0.0) -> MinSteps:
    """Fewest steps from ``x0`` into the target within ``max_steps``: the convex-hull
    formulation (the default; :func:`min_steps_big_m` is the big-M one, same answers).

    Each step k < N chooses one of the phase's modes or *stay* (``s_k``, allowed only in the
    target, nondecreasing in k: once there, the state stays).  The state splits into one
    copy per choice, ``z_k = sum_i z_k^i + z_k^s``, each copy and its input inside
    ``[-d, d]`` and inside its mode's domain and the joint constraints scaled by its binary
    ``d_{k,i}`` (``G z^i <= h d``), and ``z_{k+1} = sum_i (Az_i z_k^i + Bz_i w_k^i + fz_i
    d_{k,i}) + z_k^s``.  Its LP relaxation is the convex hull of each step's disjunction
    (no big-M, so no slack that scales with M); the objective ``sum_k (1 - s_k)`` counts
    the steps before the target.
    """
    n, m, N = model.n, model.m, int(max_steps)
    z0 = model.scale(x0)
    if np.any(np.abs(z0) > 1.0 + 1e-9):
        return MinSteps(None)  # outside the phase's box, so outside X
    if np.all(model.Gt @ z0 <= model.ht + 1e-9):
        return MinSteps(0, (), np.zeros((0, m)), np.asarray(x0, float)[None, :],
                        float(np.min(model.ht - model.Gt @ z0)))
    if N == 0:
        return MinSteps(None)
    nm = len(model.modes)
    per = nm * (n + m + 1) + n + 1  # one step's copies, inputs, binaries, stay copy, s_k
    base = (N + 1) * n
    iz = lambda k: k * n  # noqa: E731
    icz = lambda k, i: base + k * per + i * (n + m + 1)  # noqa: E731  copy z^i, then w^i
    icd = lambda k, i: icz(k, i) + n + m  # noqa: E731
    isz = lambda k: base + k * per + nm * (n + m + 1)  # noqa: E731
    iss = lambda k: isz(k) + n  # noqa: E731
    nvar = base + N * per
    lb, ub = np.full(nvar, -1.0), np.full(nvar, 1.0)
    lb[iz(0):iz(0) + n] = ub[iz(0):iz(0) + n] = np.clip(z0, -1.0, 1.0)
    integrality = np.zeros(nvar)
    rows = _Rows()
    for k in range(N):
        dk = depth if k > 0 else 0.0
        zk = list(range(iz(k), iz(k) + n))
        zn = list(range(iz(k + 1), iz(k + 1) + n))
        ds = [icd(k, i) for i in range(nm)]
        for j in ds + [iss(k)]:
            lb[j], ub[j], integrality[j] = 0.0, 1.0, 1
        rows.add(ds + [iss(k)], [1.0] * (nm + 1), 1.0, 1.0)
        if k + 1 < N:
            rows.add([iss(k), iss(k + 1)], [1.0, -1.0], -np.inf, 0.0)  # s_k <= s_{k+1}
        for r in range(n):  # z_k = sum of the copies
            rows.add([zk[r]] + [icz(k, i) + r for i in range(nm)] + [isz(k) + r],
                     [1.0] + [-1.0] * (nm + 1), 0.0, 0.0)
        for i, (_, Az, Bz, fz, Gd, hd) in enumerate(model.modes):
            cz = list(range(icz(k, i), icz(k, i) + n))
            cw = list(range(icz(k, i) + n, icz(k, i) + n + m))
            d = icd(k, i)
            for c in cz + cw:  # |copy| <= d
                rows.add([c, d], [1.0, -1.0], -np.inf, 0.0)
                rows.add([c, d], [1.0, 1.0], 0.0, np.inf)
            for g, h in zip(Gd, hd):
                rows.add(cz + [d], list(g) + [-(h - dk)], -np.inf, 0.0)
            for g, h in zip(model.Gc, model.hc):
                state_only = not np.any(g[n:] != 0)
                hh = h - (dk if state_only else 0.0)
                rows.add(cz + cw + [d], list(g) + [-hh], -np.inf, 0.0)
        sz = list(range(isz(k), isz(k) + n))
        for c in sz:
            rows.add([c, iss(k)], [1.0, -1.0], -np.inf, 0.0)
            rows.add([c, iss(k)], [1.0, 1.0], 0.0, np.inf)
        for g, h in zip(model.Gt, model.ht):  # stay only in the target
            rows.add(sz + [iss(k)], list(g) + [-(h - dk)], -np.inf, 0.0)
        for r in range(n):  # z_{k+1} = sum_i (Az z^i + Bz w^i + fz d_i) + z^s
            cols, vals = [zn[r]], [1.0]
            for i, (_, Az, Bz, fz, _, _) in enumerate(model.modes):
                cols += list(range(icz(k, i), icz(k, i) + n + m)) + [icd(k, i)]
                vals += list(-Az[r]) + list(-Bz[r]) + [-fz[r]]
            cols.append(isz(k) + r)
            vals.append(-1.0)
            rows.add(cols, vals, 0.0, 0.0)
    zN = list(range(iz(N), iz(N) + n))
    for g, h in zip(model.Gt, model.ht):
        rows.add(zN, list(g), -np.inf, h - depth)
    cost = np.zeros(nvar)
    for k in range(N):
        for i in range(nm):
            cost[icd(k, i)] = 1.0
    res = _solve(cost, rows, nvar, integrality, lb, ub, x0)
    if res is None:
        return MinSteps(None)
    v = res.x
    steps = int(round(float(res.fun)))
    modes = tuple(int(np.argmax([v[icd(k, i)] for i in range(nm)])) for k in range(steps))
    Z = v[:(N + 1) * n].reshape(N + 1, n)[:steps + 1]
    W = np.array([v[icz(k, modes[k]) + n:icz(k, modes[k]) + n + m] for k in range(steps)])
    got = replay_depth(model, x0, modes, depth)
    if not got[0] >= -REPLAY_TOL:
        raise RuntimeError(f"MILP from x0 = {np.asarray(x0).tolist()}: its mode sequence "
                           f"{modes} replays {got[0]:.3g} outside the constraints")
    return MinSteps(steps, tuple(model.modes[i][0] for i in modes),
                    model.cu + model.su * W.reshape(steps, m), model.cx + model.sx * Z, got[0])


def replay_depth(model: PhaseModel, x0, modes, depth: float = 0.0):
    """``(e, z)``: the largest ``e`` (capped at 1) such that a trajectory from ``x0`` under
    the mode indices ``modes`` (exact dynamics, no big-M) keeps every later state at least
    ``depth + e`` inside its mode's domain, X and (the last state) the target, and every
    input ``e`` inside the input rows.  ``x0`` itself is given: its rows are checked to
    ``REPLAY_TOL`` instead (``-inf`` when they fail).  An LP (HiGHS)."""
    n, m, N = model.n, model.m, len(modes)
    z0 = model.scale(x0)
    if N and np.max(model.modes[modes[0]][4] @ z0 - model.modes[modes[0]][5],
                    initial=-np.inf) > REPLAY_TOL:
        return -np.inf, None
    if np.max(model.Gx @ z0 - model.hx, initial=-np.inf) > REPLAY_TOL:
        return -np.inf, None
    # variables: z_1..z_N, w_0..w_{N-1}, e
    nz, nvar = N * n, N * n + N * m + 1
    ie = nvar - 1
    Aub, bub, Aeq, beq = [], [], [], []

    def ineq(k, g, h, gw=None):  # g . z_k + gw . w_k + e <= h (k >= 1 or an input row)
        a = np.zeros(nvar)
        c0 = 0.0
        if k == 0:
            c0 = float(g @ z0)
        else:
            a[(k - 1) * n:k * n] = g
        if gw is not None:
            a[nz + k * m:nz + (k + 1) * m] = gw
        a[ie] = 1.0
        Aub.append(a)
        bub.append(h - c0)

    for k, i in enumerate(modes):
        _, Az, Bz, fz, Gd, hd = model.modes[i]
        if k > 0:
            for g, h in zip(Gd, hd):
                ineq(k, g, h - depth)
            for g, h in zip(model.Gx, model.hx):
                ineq(k, g, h - depth)
        for g, h in zip(model.Gc, model.hc):
            if np.any(g[n:] != 0):
                ineq(k, g[:n], h, g[n:])
        for r in range(n):  # z_{k+1} = Az z_k + Bz w_k + fz
            a = np.zeros(nvar)
            a[k * n + r] = 1.0
            a[nz + k * m:nz + (k + 1) * m] = -Bz[r]
            rhs = fz[r]
            if k == 0:
                rhs += float(Az[r] @ z0)
            else:
                a[(k - 1) * n:k * n] -= Az[r]
            Aeq.append(a)
            beq.append(rhs)
    if N == 0:
        return -float(np.max(model.Gt @ z0 - model.ht)), np.zeros((0, n))
    for g, h in zip(model.Gt, model.ht):
        ineq(N, g, h - depth)
    c = np.zeros(nvar)
    c[ie] = -1.0
    bounds = [(None, None)] * (nvar - 1) + [(None, 1.0)]
    res = linprog(c, A_ub=np.array(Aub), b_ub=np.array(bub), A_eq=np.array(Aeq),
                  b_eq=np.array(beq), bounds=bounds, method="highs")
    if res.status == 2:
        return -np.inf, None
    if res.status != 0:
        raise RuntimeError(f"replay LP: status {res.status} ({res.message})")
    return float(res.x[ie]), res.x[:nz].reshape(N, n)


# -- the powertrain's sampled states (issue 24) ------------------------------------------

def first_layer(layers, x, tol=1e-9):
    """Index of the first layer with a piece containing ``x`` (user units), or None."""
    x = np.asarray(x, dtype=np.float64)
    for j, layer in enumerate(layers):
        for p in layer:
            P = p.polytope
            if np.all(np.asarray(P.A) @ x <= np.asarray(P.b) + tol):
                return j
    return None


def tip_in_state(problem, omega_l, T_m, dtheta=0.0, dw=0.0, mode="co-"):
    """A widened quasi-steady negative-contact state of the powertrain.

    Solved on the compiled *continuous* model of ``mode`` (``Ac x + Bc u + fc``): the load
    speed is ``omega_l``, the input is held at ``u = T_m`` and the rates of theta_d, of the
    relative speed ``r = Ac[theta_d] . x`` (theta_d's rate row) and of T_m vanish.  Then
    theta_d is shifted by ``dtheta`` and omega_m so that ``r`` grows by ``dw``."""
    names = list(problem.states)
    iwm, iwl, ith, itm = (names.index(s) for s in ("omega_m", "omega_l", "theta_d", "T_m"))
    md = problem.mode(mode)
    Ac, Bc, fc = (np.asarray(a, dtype=np.float64) for a in (md.Ac, md.Bc, md.fc))
    Bc = Bc.reshape(len(names), -1)[:, 0]
    rel = Ac[ith]  # r = rel . x
    # rate of c . x is c (Ac x + Bc u + fc); rows: theta_d, r, T_m
    C = np.array([np.eye(len(names))[ith], rel, np.eye(len(names))[itm]])
    free = [iwm, ith, itm]
    x = np.zeros(len(names))
    x[iwl] = omega_l
    u = float(T_m)
    lhs = (C @ Ac)[:, free]
    rhs = -(C @ (Ac @ x + Bc * u + fc))
    x[free] = np.linalg.solve(lhs, rhs)
    x[ith] += dtheta
    x[iwm] += dw / rel[iwm]
    return x


#: The tip-in envelope of issue 24: (omega_l, T_m) box and the widening half-widths.
ENVELOPE = {"omega_l": (15.0, 45.0), "T_m": (-20.0, 10.0), "dtheta": 0.004, "dw": 0.3}


def envelope_vertices(problem):
    """The 16 vertices of the envelope, in the order the spec lists its hull."""
    E = ENVELOPE
    return np.array([tip_in_state(problem, w, t, dth, dw)
                     for w in E["omega_l"] for t in E["T_m"]
                     for dw in (-E["dw"], E["dw"]) for dth in (-E["dtheta"], E["dtheta"])])


def envelope_samples(problem, count, seed=0):
    """Seeded uniform samples of the envelope's parameters, mapped to states."""
    E = ENVELOPE
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        out.append(tip_in_state(problem, rng.uniform(*E["omega_l"]), rng.uniform(*E["T_m"]),
                                rng.uniform(-E["dtheta"], E["dtheta"]),
                                rng.uniform(-E["dw"], E["dw"])))
    return np.array(out)


def approach_target_samples(problem, count, seed=0):
    """Seeded uniform samples of the approach target (26)-(28) with omega_l in the phase's
    10..50 rad/s band (the target is a box in (omega_l, relative speed, theta_d, T_m));
    every sample is checked to lie in the compiled target."""
    p = problem.parameters
    rng = np.random.default_rng(seed)
    T = problem.phase("approach").target
    out = []
    for _ in range(count):
        wl = rng.uniform(10.0, 50.0)
        wd = rng.uniform(p["w_diff_min1"], p["w_diff_max1"])
        th = rng.uniform(p["theta_d_min1"], p["theta_d_max1"])
        tm = rng.uniform(p["T_m_min1"], p["T_m_max1"])
        x = np.array([p["i"] * (wl + wd), wl, th, tm])
        if not np.all(np.asarray(T.A) @ x <= np.asarray(T.b) + 1e-9):
            raise AssertionError(f"sample {x} outside the approach target")
        out.append(x)
    return np.array(out)


def min_steps_checked(model: PhaseModel, x0, max_steps: int, depth: float = 0.0):
    """``(MinSteps, agreed)``: both formulations, the big-M one within the hull one's answer.

    HiGHS can claim infeasibility wrongly on these problems (seen: the hull MILP at depth
    0 "infeasible" where the same state has a replayed 14-step trajectory at depth 5e-6),
    so one solver claim is not an answer.  A finite answer is always certified as an
    upper bound by its replay (:func:`replay_depth`); when the two disagree the smaller
    certified one is returned with ``agreed = False``.
    """
    a = min_steps(model, x0, max_steps, depth)
    b = min_steps_big_m(model, x0, max_steps if a.steps is None else a.steps, depth)
    if a.steps == b.steps:
        return a, True
    found = [r for r in (a, b) if r.steps is not None]
    return min(found, key=lambda r: r.steps), False
