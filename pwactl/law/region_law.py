"""The explicit law of one phase: a one-step mp-QP per synthesized piece.

For a piece ``S`` of layer ``j`` (mode ``i``, successor piece ``P`` of layer
``j - 1``) the law on ``S`` is the solution of

    min_u  (x+ - x_ref)' P_w (x+ - x_ref) + (u - u_ref)' R (u - u_ref)
    s.t.   x+ = A_i x + B_i u + f_i ∈ P,   (x, u) ∈ phase.constraints

parametrised by ``θ = x ∈ S`` (``P_w = phase.cost.P``).  Written in the
solver's form ``min_z ½ z'Hz + (f + Fθ)'z  s.t.  A z <= b + Bθ`` with
``z = u``:

    H = 2 (B'P_w B + R)                 F = 2 B'P_w A
    f = 2 (B'P_w (f_i - x_ref) - R u_ref)
    A = [H_P B; C_u]   b = [k_P - H_P f_i; c]   B = [-H_P A; -C_x]

where ``H_P x <= k_P`` is the successor piece and ``C_x x + C_u u <= c`` the
phase constraints.  For a robust phase (``phase.uncertainty``) the landing
rows are stacked for every vertex model ``(A_v, B_v, f_v)`` and ``P`` is first
eroded by the disturbance box ``W`` (the cost stays the nominal model's), so
one input lands every model of the hull, plus any disturbance, in ``P``.
Constraint rows with no ``u`` part restrict θ only; they
are moved into the parameter set.  The critical regions partition the piece
(they lie in the parameter set); full-dimensional ones become regions of the
law, ordered by layer (ascending), then by piece, then in the solver's order.

Scaling
-------
The mp-QP is built and solved in the scaled coordinates of
:class:`pwactl.scaling.Scaling` (``x = cx + sx z``, ``u = cu + su w``: every
phase's X and U box becomes ``[-1, 1]``, the coordinates the synthesis and
``pwactl verify`` work in), so the solver's tolerances mean the same thing on
every axis; regions and laws are mapped back to the user's units at the end.
The critical regions already lie in the parameter set (the piece), so they
are used as the solver returns them (minimal, with every defining row kept),
never intersected or re-reduced in badly scaled physical units.
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.operations import chebyshev_ball, erode_by_box, inset_rhs, intersect
from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.geometry.tolerances import ACCEPT_SLACK, CONTAIN_TOL, MIN_RADIUS, ZERO_ROW_TOL
from pwactl.law.clipped_law import clipped_piece_law
from pwactl.law.table import InputBounds, PiecewiseAffineLaw, region_geometry
from pwactl.scaling import Scaling

__all__ = ["explicit_law", "explicit_laws", "one_step_mpqp", "scaled_one_step_mpqp"]


def one_step_mpqp(problem, phase, mode_index: int, successor: Polytope, piece: Polytope):
    """The one-step mp-QP of a piece in the solver's form, in the user's units.

    Parameters
    ----------
    problem : pwactl.model.Problem
    phase : pwactl.model.Phase
    mode_index : int
        Index into ``problem.modes``.
    successor : Polytope
        The piece ``x+`` must land in (dimension n); moved in by the phase's
        ``synthesis.margin`` (scaled coordinates), as the synthesis did.
    piece : Polytope
        The parameter set (states the law is computed for).

    Returns
    -------
    H, f, F, A, b, B : numpy.ndarray
        ``min_z ½ z'Hz + (f + Fθ)'z  s.t.  A z <= b + Bθ`` with ``z = u``, ``θ = x``.
    theta_set : Polytope
        ``piece`` intersected with the constraint rows that involve no input.
    """
    n, m = problem.n, problem.m
    md = problem.modes[mode_index]
    cost = phase.cost
    if phase.synthesis.margin > 0.0:  # the margin is a distance in scaled coordinates
        successor = Polytope(successor.A, inset_rhs(successor.A, successor.b,
                                                    phase.synthesis.margin,
                                                    Scaling.from_problem(problem).sx),
                             normalise=False)
    models = None
    if phase.uncertainty is not None:
        successor = Polytope(successor.A, erode_by_box(successor.A, successor.b,
                                                       phase.uncertainty.w_lo,
                                                       phase.uncertainty.w_hi), normalise=False)
        models = [(A, np.asarray(B).reshape(n, m), np.asarray(f).reshape(n))
                  for A, B, f in phase.uncertainty.vertex_models[mode_index]]
    return _one_step(md.A, md.B.reshape(n, m), md.f.reshape(n), cost.P, cost.R, cost.x_ref,
                     cost.u_ref, phase.constraints, successor, piece, n, models)


def scaled_one_step_mpqp(problem, phase, mode_index: int, successor: Polytope, piece: Polytope,
                         scaling: Scaling):
    """The one-step mp-QP of a piece in scaled coordinates ``x = cx + sx θ``, ``u = cu + su z``.

    Same problem as :func:`one_step_mpqp` (same optimiser, mapped), with the
    dynamics, cost, constraints, successor and piece expressed in the
    coordinates of ``scaling``.  Returns ``(H, f, F, A, b, B, theta_set)`` with
    ``z = w`` (scaled input) and ``θ = z`` (scaled state).
    """
    n, m = problem.n, problem.m
    md = problem.modes[mode_index]
    sc = scaling
    Az, Bz, fz = sc.dynamics(md.A, md.B.reshape(n, m), md.f.reshape(n))
    cost = phase.cost
    Pz = sc.sx[:, None] * cost.P * sc.sx[None, :]
    Rz = sc.su[:, None] * cost.R * sc.su[None, :]
    xr = (np.asarray(cost.x_ref, dtype=np.float64) - sc.cx) / sc.sx
    ur = (np.asarray(cost.u_ref, dtype=np.float64) - sc.cu) / sc.su
    Sz = sc.state_set(successor)
    Sz = Polytope(Sz.A, inset_rhs(Sz.A, Sz.b, phase.synthesis.margin), normalise=False)
    models = None
    if phase.uncertainty is not None:  # robust: every vertex model, the successor eroded
        unc = phase.uncertainty
        Sz = Polytope(Sz.A, erode_by_box(Sz.A, Sz.b, unc.w_lo / sc.sx, unc.w_hi / sc.sx),
                      normalise=False)
        models = [sc.dynamics(*v) for v in unc.vertex_models[mode_index]]
    return _one_step(Az, Bz, fz, Pz, Rz, xr, ur, sc.joint_set(phase.constraints),
                     Sz, sc.state_set(piece), n, models)


def _one_step(Am, Bm, fm, Pw, R, x_ref, u_ref, C, successor, piece, n, models=None):
    """The solver's form; the cost is the nominal model's, the landing rows are those of
    every model of ``models`` (robust; None: the nominal model's alone)."""
    H = 2.0 * (Bm.T @ Pw @ Bm + R)
    H = 0.5 * (H + H.T)
    f = 2.0 * (Bm.T @ Pw @ (fm - x_ref) - R @ u_ref)
    F = 2.0 * Bm.T @ Pw @ Am
    Cx, Cu, c = C.A[:, :n], C.A[:, n:], C.b
    models = [(Am, Bm, fm)] if models is None else models
    A = np.vstack([successor.A @ Bv for _, Bv, _ in models] + [Cu])
    b = np.concatenate([successor.b - successor.A @ fv for _, _, fv in models] + [c])
    Bth = np.vstack([-successor.A @ Av for Av, _, _ in models] + [-Cx])
    scale = np.linalg.norm(np.hstack([A, Bth]), axis=1)
    state_only = np.linalg.norm(A, axis=1) <= ZERO_ROW_TOL * np.maximum(scale, 1.0)
    theta_set = piece
    if np.any(state_only):  # 0 <= b + Bθ  <=>  -Bθ <= b
        theta_set = intersect(piece, Polytope(-Bth[state_only], b[state_only]))
    keep = ~state_only
    s = scale[keep]
    return (H, f, F, A[keep] / s[:, None], b[keep] / s, Bth[keep] / s[:, None], theta_set)


def _law_to_units(sc: Scaling, K, k):
    """``w = K z + k`` to ``u = F x + G``."""
    F = sc.su[:, None] * K / sc.sx[None, :]
    G = sc.cu + sc.su * (k - K @ (sc.cx / sc.sx))
    return F, G


def stored_region(P: Polytope, sc: Scaling, slack: float = ACCEPT_SLACK) -> Polytope:
    """``P`` with every row moved inward by ``CONTAIN_TOL - slack`` (scaled units).

    ``eval``, ``ctrl.evaluate`` and the C code accept a state up to ``CONTAIN_TOL`` outside
    a stored region, so the region is stored that much smaller: what they accept is the
    computed region, over which the law was solved, relaxed by ``slack`` for round-off
    (``pwactl.geometry.tolerances``, ``ACCEPT_SLACK``).  ``pwactl verify`` checks that
    accepted set."""
    inset = CONTAIN_TOL - slack
    return Polytope(P.A, P.b - inset * np.linalg.norm(P.A * sc.sx, axis=1), normalise=False)


def _piece_regions(problem, phase, sc, piece, succ, solve):
    """The law regions of one piece: list of ``(Polytope in x, F, G, centre, radius, lo,
    hi, bounds)`` (centre to hi: :func:`~pwactl.law.table.region_geometry` of the polytope,
    which the result file stores; computed here, where the pieces are solved in parallel;
    ``bounds``: a clipped law's ``(F_b, G_b, side)`` in user units, else None)."""
    n, m = problem.n, problem.m
    H, f, F, A, b, B, theta = scaled_one_step_mpqp(problem, phase, piece.mode, succ,
                                                   piece.polytope, sc)
    if phase.synthesis.law == "clipped":  # the whole piece is the region (one input)
        K, k, (coef, const, side), region = clipped_piece_law(
            H, f, F, A, b, B, theta, sc.joint_set(phase.constraints), n)
        Fr, Gr = _law_to_units(sc, K, k)
        Fb, Gb = _law_to_units(sc, coef, const)  # each bound is an affine law of its own
        # the piece itself (its rows in the user's units, no round trip) unless state-only
        # rows (stacked onto theta), feasibility cuts or dropped redundant rows changed it
        untouched = region is theta and theta.n_rows == piece.polytope.n_rows
        P = piece.polytope if untouched else sc.unscale_set(region)
        P = stored_region(P, sc)
        return [(P, Fr, Gr, *region_geometry(P, sc.cx, sc.sx), (Fb, Gb, side))]
    sol = solve(H, f, F, A, b, B, theta)
    out = []
    for cr in sol.regions:
        # cr.polytope ⊆ theta ⊆ the scaled piece, minimal: used as is
        if chebyshev_ball(cr.polytope)[1] <= MIN_RADIUS:
            continue  # lower-dimensional or empty (scaled units): not a region of the law
        Fr, Gr = _law_to_units(sc, np.asarray(cr.K, dtype=np.float64).reshape(m, n),
                               np.asarray(cr.k, dtype=np.float64).reshape(m))
        P = stored_region(sc.unscale_set(cr.polytope), sc)
        out.append((P, Fr, Gr, *region_geometry(P, sc.cx, sc.sx), None))
    return out


def run_piece_batch(payload):
    """Worker entry point: ``(problem, phase name, [(key, piece, successor polytope)])`` ->
    ``[(key, regions)]`` with the default mp-QP solver (pure: same input, same output)."""
    from pwactl.mpqp import solve_mpqp

    problem, name, items = payload
    phase = problem.phase(name)
    sc = Scaling.from_problem(problem)
    return [(key, _piece_regions(problem, phase, sc, piece, succ, solve_mpqp))
            for key, piece, succ in items]


def _phase_items(phase_layers):
    """``[((j, p), piece, successor polytope)]`` of a phase's layers, in task order."""
    items = []
    for j in range(1, len(phase_layers.layers)):
        below = phase_layers.layers[j - 1]
        for p_idx, piece in enumerate(phase_layers.layers[j]):
            items.append(((j, p_idx), piece, below[piece.successor].polytope))
    return items


def _assemble(problem, phase, items, per_piece) -> PiecewiseAffineLaw:
    n, m = problem.n, problem.m
    polys, Fs, Gs, meta, geo, bnd = [], [], [], [], [], []
    for (j, p_idx), piece, _ in items:  # task order, not completion order
        for P, Fr, Gr, *g, b in per_piece[(j, p_idx)]:
            polys.append(P)
            Fs.append(Fr)
            Gs.append(Gr)
            geo.append(g)
            bnd.append(b)
            meta.append((piece.layer, piece.mode, p_idx, piece.successor))
    meta = np.array(meta, dtype=np.int64).reshape(-1, 4)
    order = np.argsort(meta[:, 0], kind="stable")  # pieces are already by layer; keep it so
    geometry = tuple(np.array([geo[k][i] for k in order], dtype=np.float64).reshape(
        (len(order),) + ((n,) if i != 1 else ())) for i in range(4))
    return PiecewiseAffineLaw(
        phase=phase.name,
        regions=PolytopeStack.from_list([polys[k] for k in order], dim=n),
        F=np.array([Fs[k] for k in order]).reshape(-1, m, n),
        G=np.array([Gs[k] for k in order]).reshape(-1, m),
        layer=meta[order, 0].copy(), mode=meta[order, 1].copy(), piece=meta[order, 2].copy(),
        successor=meta[order, 3].copy(), geometry=geometry,
        bounds=_bounds([bnd[k] for k in order], n) if phase.synthesis.law == "clipped" else None)


def _bounds(per_region, n):
    """The :class:`InputBounds` of a clipped law from each region's ``(F_b, G_b, side)``."""
    counts = [len(b[2]) for b in per_region]
    return InputBounds(
        F=np.concatenate([b[0].reshape(-1, n) for b in per_region] or [np.zeros((0, n))]),
        G=np.concatenate([b[1].reshape(-1) for b in per_region] or [np.zeros(0)]),
        side=np.concatenate([b[2].reshape(-1) for b in per_region]
                            or [np.zeros(0, np.int8)]).astype(np.int8),
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))


def _size(item):
    """Rows of a piece and of its successor: the cost estimate of its mp-QP."""
    return item[1].polytope.A.shape[0] + item[2].A.shape[0]


def _solve_parallel(problem, items, executor, should_stop):
    """``{phase: {key: regions}}`` for ``items`` (``{phase: [(key, piece, successor)]}``),
    solved on ``executor`` in batches of one phase each, the largest pieces first."""
    from pwactl.parallel import batches

    payloads = [(problem, name, b) for name, its in items.items()
                for b in batches(sorted(its, key=_size, reverse=True), executor.workers)]
    payloads.sort(key=lambda p: -max(_size(x) for x in p[2]))
    per_piece = {name: {} for name in items}
    with executor.queue() as q:
        for i, payload in enumerate(payloads):
            q.submit(i, run_piece_batch, payload)
        while len(q):
            i, out = q.next_done(should_stop)
            per_piece[payloads[i][1]].update(dict(out))
    return per_piece


def _unsolved(result, solved):
    solved = solved or {}
    return {pl.phase: [it for it in _phase_items(pl) if it[0] not in solved.get(pl.phase, {})]
            for pl in result.phases}


def unsolved_pieces(result, solved=None) -> int:
    """Pieces of ``result`` whose mp-QP is not in ``solved`` (``{phase: {key: regions}}``)."""
    return sum(len(v) for v in _unsolved(result, solved).values())


def explicit_laws(problem, result, executor=None, solved=None, should_stop=None) -> dict:
    """The explicit laws of every phase of a synthesis result, ``{phase: law}``.

    With a parallel ``executor`` the pieces of all phases are solved in one run,
    the largest first (rows of piece and successor as the estimate), so that no
    worker idles at the end of a phase; the laws are the same arrays as
    :func:`explicit_law` gives phase by phase, whatever runs them.  ``solved``
    (``{phase: {key: regions}}``, e.g. :attr:`LawDuringSynthesis.solved`) holds
    pieces already solved; only the others are.  ``should_stop()`` is polled between
    batches: when it turns true, :class:`pwactl.parallel.StopRequested` is raised.
    """
    from pwactl.parallel import StopRequested

    should_stop = should_stop or (lambda: False)
    items = {pl.phase: _phase_items(pl) for pl in result.phases}
    per_piece = {name: dict((solved or {}).get(name, {})) for name in items}
    todo = _unsolved(result, solved)
    if executor is not None and getattr(executor, "workers", 1) > 1:
        for name, got in _solve_parallel(problem, todo, executor, should_stop).items():
            per_piece[name].update(got)
    elif any(todo.values()):
        from pwactl.mpqp import solve_mpqp

        sc = Scaling.from_problem(problem)
        for name, its in todo.items():
            phase = problem.phase(name)
            for key, piece, succ in its:
                if should_stop():
                    raise StopRequested
                per_piece[name][key] = _piece_regions(problem, phase, sc, piece, succ,
                                                      solve_mpqp)
    return {name: _assemble(problem, problem.phase(name), items[name], per_piece[name])
            for name in items}


class LawDuringSynthesis:
    """The law, computed while the synthesis runs (``side_work`` of
    :func:`pwactl.reach.synthesize`).

    As each layer is complete, the mp-QPs of its pieces are queued on the
    synthesis' workers, one piece per batch, the largest first, behind the
    synthesis' own batches: the workers fill the synthesis' idle moments with the
    law.  :func:`explicit_laws` then takes :attr:`solved` and solves only what is
    missing (pieces of layers loaded from a checkpoint, or lost to an interruption).
    Each piece is solved by the same pure function either way, so the laws are the
    same arrays.
    """

    #: what its tasks are (for progress lines)
    label = "mp-QPs of the law's pieces"

    def __init__(self):
        #: ``{phase: {(layer, piece index): regions}}``
        self.solved = {}

    def layer_done(self, problem, phase, j, layer, below):
        items = [((j, p_idx), piece, below[piece.successor].polytope)
                 for p_idx, piece in enumerate(layer)]
        return [(run_piece_batch, (problem, phase, [it]))
                for it in sorted(items, key=_size, reverse=True)]

    def collect(self, phase, result):
        self.solved.setdefault(phase, {}).update(dict(result))


def explicit_law(problem, phase_layers, solve=None, executor=None) -> PiecewiseAffineLaw:
    """The explicit law of one phase from its synthesized layers.

    Parameters
    ----------
    problem : pwactl.model.Problem
    phase_layers : pwactl.results.PhaseLayers
    solve : callable, optional
        The mp-QP solver, ``solve(H, f, F, A, b, B, theta_set) -> MPQPSolution``;
        default :func:`pwactl.mpqp.solve_mpqp`.  It is handed the problem
        in scaled coordinates (:func:`scaled_one_step_mpqp`).
    executor : optional
        An executor of :mod:`pwactl.parallel` (local processes or dask): the
        pieces' mp-QPs are solved there, in batches (default solver only).  The law
        is the same array for array, whatever runs it.

    Returns
    -------
    PiecewiseAffineLaw
        Regions in ascending layer order; ``piece`` is the index of the
        region's piece within its layer, ``successor`` the index of the
        target piece within the layer below.
    """
    phase = problem.phase(phase_layers.phase)
    sc = Scaling.from_problem(problem)
    items = _phase_items(phase_layers)
    per_piece = {}
    if executor is not None and solve is None and getattr(executor, "workers", 1) > 1:
        per_piece = _solve_parallel(problem, {phase.name: items}, executor,
                                    lambda: False)[phase.name]
    else:
        if solve is None:
            from pwactl.mpqp import solve_mpqp as solve
        for key, piece, succ in items:
            per_piece[key] = _piece_regions(problem, phase, sc, piece, succ, solve)
    return _assemble(problem, phase, items, per_piece)
