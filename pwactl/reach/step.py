"""One step of the backward reachability: layer j of a phase from the layers below it.

1. pre-set tasks for every (piece of L_{j-1}, mode of the phase): only the newest layer,
   since pre-sets of older pieces already lie in K_{j-1};
2. the full-dimensional results (*candidates*) are ordered by decreasing Chebyshev radius
   (ties: task index), an order that depends only on the results, never on completion
   order or worker count;
3. cover tasks drop a candidate covered by K_{j-1} (*pruned*) or by K_{j-1} together with
   the candidates before it (*absorbed*); by induction the kept pieces' union equals the
   candidates' union, so K_j is exact (up to lower-dimensional sets).

Everything is in scaled coordinates (:class:`pwactl.scaling.Scaling`).
"""

from __future__ import annotations

import dataclasses
from itertools import product

import numpy as np

from pwactl.geometry.operations import bounding_box, chebyshev_ball, intersect, minimal
from pwactl.geometry.polytope import Polytope
from pwactl.parallel import batches
from pwactl.results import StepRow

from .preset import decouple
from .simplify import default_max_rows
from .state import ZPiece
from .stop_rules import boxes_meet, drop_slivers
from .tasks import (COVER_ABSORBED, COVER_KEPT, COVER_PRUNED, PRESET_OK, ModeData, StepGeometry,
                    run_cover_batch, run_preset_batch)

__all__ = ["step_geometry", "robust_disturbance", "target_layer", "next_layer"]


def step_geometry(problem, phase, sc, fast_preset=True) -> StepGeometry:
    """What every pre-set task of ``phase`` needs: its modes, constraints and settings."""
    n = problem.n
    Xz = sc.state_set(phase.X)
    Cz = sc.joint_set(phase.constraints)
    Uz = Polytope(phase.U.A * sc.su, phase.U.b - phase.U.A @ sc.cu)
    ulo, uhi = bounding_box(Uz)
    modes = []
    for name in phase.modes:
        i = next(k for k, md in enumerate(problem.modes) if md.name == name)
        md = problem.modes[i]
        Az, Bz, fz = sc.dynamics(md.A, md.B, md.f)
        dom = minimal(intersect(sc.state_set(md.domain), Xz))
        if chebyshev_ball(dom)[1] <= 0:
            continue  # the mode cannot act inside X
        lo, hi = bounding_box(dom)
        # interval image of box(dom) x box(U) under z+ = Az z + Bz w + fz
        c_z, r_z = 0.5 * (lo + hi), 0.5 * (hi - lo)
        c_u, r_u = 0.5 * (ulo + uhi), 0.5 * (uhi - ulo)
        mid = Az @ c_z + Bz @ c_u + fz
        rad = np.abs(Az) @ r_z + np.abs(Bz) @ r_u
        dec = decouple(dom, Cz, n, problem.m) if fast_preset else None
        vertices = None
        if phase.uncertainty is not None:  # robust: every vertex model, scaled
            vertices = tuple(sc.dynamics(*v) for v in phase.uncertainty.vertex_models[i])
        modes.append(ModeData(i, Az, Bz, fz, dom, mid - rad, mid + rad, dec, vertices))
    rows = phase.synthesis.max_rows
    return StepGeometry(n, tuple(modes), Cz, default_max_rows(n) if rows is None else rows,
                        phase.synthesis.sliver_ratio, phase.synthesis.margin,
                        phase.synthesis.approx_depth, phase.synthesis.row_growth,
                        phase.synthesis.exact_steps, robust_disturbance(phase, sc))


def robust_disturbance(phase, sc):
    """The box ``W`` of a robust phase in scaled coordinates, ``(lo, hi)``; None for a
    nominal phase."""
    if phase.uncertainty is None:
        return None
    return phase.uncertainty.w_lo / sc.sx, phase.uncertainty.w_hi / sc.sx


def target_layer(problem, phase, sc) -> list:
    """Layer 0: the phase's target as one piece."""
    T = minimal(sc.state_set(phase.target))
    lo, hi = bounding_box(T)
    return [ZPiece(T, -1, -1, lo, hi, float(chebyshev_ball(T)[1]))]


def next_layer(geom: StepGeometry, layers, rules, run, work, workers=1):
    """Layer ``j = len(layers)`` and its diagnostics row.

    Parameters
    ----------
    geom : StepGeometry
        The phase's modes and constraints (:func:`step_geometry`).
    layers : sequence of list of ZPiece
        Layers ``0 .. j-1``.
    rules : PhaseRules
        For the slivers kept because they meet the ``until_covers`` set.
    run : callable
        ``run(fn, payloads, into)`` runs ``fn`` on every payload (a batch) and puts each
        item ``(key, value, lps)`` of the results into ``into[key] = (value, lps)``; it
        may raise to abandon the step (e.g. on a stop; ``work`` then holds what finished).
    work : StepWork
        Tasks already finished (a resumed partial step); filled in by ``run``.
    workers : int
        Sets the batch size.

    Returns
    -------
    (list of ZPiece, StepRow)
        The layer, and its row without ``volume_fraction``, ``volume_method`` and
        ``seconds``, which are the caller's.
    """
    n = geom.n
    if len(layers) <= geom.exact_steps:  # an early layer: every later one is built on it
        geom = dataclasses.replace(geom, max_rows=None)
    prev = layers[-1]
    tasks = list(product(range(len(prev)), range(len(geom.modes))))  # task t: (piece, slot)
    todo = [(t, slot, np.array(prev[s].polytope.A), np.array(prev[s].polytope.b), prev[s].lo,
             prev[s].hi) for t, (s, slot) in enumerate(tasks) if t not in work.presets]
    run(run_preset_batch, [(geom, b) for b in batches(todo, workers)], work.presets)

    outcome = {t: work.presets[t][0] for t in range(len(tasks))}
    cands = [t for t in range(len(tasks)) if outcome[t].status == PRESET_OK]
    order = sorted(cands, key=lambda t: (-outcome[t].radius, t))
    order, slivers = drop_slivers(order, work.presets, rules, geom.sliver_ratio)
    old = [p for layer in layers for p in layer]
    old_lo = np.array([p.lo for p in old]).reshape(-1, n)
    old_hi = np.array([p.hi for p in old]).reshape(-1, n)
    c_lo = np.array([outcome[t].lo for t in order]).reshape(-1, n)
    c_hi = np.array([outcome[t].hi for t in order]).reshape(-1, n)
    cover_tasks = []
    for pos, t in enumerate(order):
        if t in work.covers:
            continue
        res = outcome[t]
        meets_old = np.flatnonzero(boxes_meet(res.lo, res.hi, old_lo, old_hi))
        meets_earlier = np.flatnonzero(boxes_meet(res.lo, res.hi, c_lo[:pos], c_hi[:pos]))
        cover_tasks.append((t, res.A, res.b,
                            [(old[i].polytope.A, old[i].polytope.b) for i in meets_old],
                            [(outcome[order[i]].A, outcome[order[i]].b) for i in meets_earlier]))
    run(run_cover_batch, batches(cover_tasks, workers), work.covers)

    status = {t: work.covers[t][0] for t in order}
    kept = [t for t in order if status[t] == COVER_KEPT]
    layer = [ZPiece(Polytope(outcome[t].A, outcome[t].b, normalise=False),
                    geom.modes[tasks[t][1]].index, tasks[t][0], outcome[t].lo, outcome[t].hi,
                    outcome[t].radius) for t in kept]
    lps = sum(v[1] for v in work.presets.values()) + sum(v[1] for v in work.covers.values())
    row = StepRow(step=len(layers), generated=len(cands),
                  pruned=slivers + sum(1 for t in order if status[t] == COVER_PRUNED),
                  merged=sum(1 for t in order if status[t] == COVER_ABSORBED),
                  pieces=len(layer),
                  total_pieces=sum(len(L) for L in layers[1:]) + len(layer),
                  volume_fraction=float("nan"), volume_method="", lps=int(lps), seconds=0.0,
                  approx_loss=max((float(outcome[t].loss) for t in kept), default=0.0))
    return layer, row
