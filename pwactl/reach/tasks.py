"""The independent work units of a synthesis step, run by any executor.

A step has two rounds of tasks:

1. **pre-set tasks**, one per (target piece, mode): a box test (interval
   image of the mode's domain box and the input box against the piece's
   box; disjoint means an empty pre-set, no LP), a lifted-emptiness LP, then
   the projection (:func:`pwactl.results.lifted_pre_set` +
   :func:`pwactl.geometry.projection.project`), the Chebyshev radius and the
   bounding box of the result;
2. **cover tasks**, one per new full-dimensional candidate: is it wholly
   covered by ``K_{j-1}`` (then *pruned*), or by ``K_{j-1}`` together with
   the layer's candidates ordered before it (then *absorbed*)?

Everything here is a pure function of its arguments, so results do not
depend on which process or in which order they run.  Functions take and
return plain picklable data (numpy arrays, tuples) and count their own LPs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pwactl.geometry.lp import lp_counts
from pwactl.geometry.operations import (bounding_box, chebyshev_ball, clear_box_cache,
                                        erode_by_box, inset_rhs)
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.projection import project
from pwactl.geometry.tolerances import EMPTY_TOL, MIN_RADIUS

from .preset import lifted_pre_set, robust_lifted_pre_set
from .preset import segment_pre_set
from .sampling import has_uncovered_sample
from .simplify import inner_simplify
from .stop_rules import covered_by

__all__ = ["ModeData", "StepGeometry", "PresetOutcome", "run_preset_batch", "run_cover_batch", "run_covers_check",
           "PRESET_OK", "PRESET_EMPTY", "PRESET_THIN", "COVER_KEPT", "COVER_PRUNED",
           "COVER_ABSORBED"]

PRESET_OK, PRESET_EMPTY, PRESET_THIN = 0, 1, 2
COVER_KEPT, COVER_PRUNED, COVER_ABSORBED = 0, 1, 2


@dataclass(frozen=True, eq=False)
class ModeData:
    """One mode of a phase in scaled coordinates.

    ``domain`` is ``D_i ∩ X`` (scaled); ``img_lo``/``img_hi`` bound
    ``Az z + Bz w + fz`` over the domain's box times the input box.
    """

    index: int
    A: np.ndarray
    B: np.ndarray
    f: np.ndarray
    domain: Polytope
    img_lo: np.ndarray
    img_hi: np.ndarray
    decoupled: object = None  # a preset.DecoupledInput: fast exact pre-set (m = 1)
    vertices: tuple | None = None  # robust phase: the scaled (A, B, f) vertex models


@dataclass(frozen=True, eq=False)
class StepGeometry:
    """What a worker needs for pre-set tasks of one phase (scaled coordinates).

    ``max_rows``: pieces with more rows are replaced by an inner approximation
    (:mod:`pwactl.reach.simplify`); None: always exact.  ``sliver_ratio``: see
    :func:`pwactl.reach.stop_rules.drop_slivers` (0: keep every candidate).
    """

    n: int
    modes: tuple
    constraints: Polytope
    max_rows: int | None = None
    sliver_ratio: float = 0.0
    margin: float = 0.0
    #: :func:`pwactl.reach.simplify.inner_simplify`'s ``depth`` and ``growth``
    approx_depth: float | None = None
    row_growth: float = 3.0
    #: layers 1..exact_steps keep the exact pre-sets (no row budget)
    exact_steps: int = 0
    #: robust phase: the scaled disturbance box ``(lo, hi)`` every target is eroded by
    disturbance: tuple | None = None


class PresetOutcome(NamedTuple):
    """A pre-set task's result; the arrays are empty unless ``status`` is ``PRESET_OK``.
    ``loss``: the estimated fraction of the exact pre-set given up by the inner
    approximation (0.0: exact)."""

    status: int
    A: np.ndarray
    b: np.ndarray
    radius: float
    lo: np.ndarray
    hi: np.ndarray
    loss: float = 0.0


def _lps():
    return sum(lp_counts().values())


def _box_disjoint(lo1, hi1, lo2, hi2):
    return bool(np.any(hi1 < lo2 - MIN_RADIUS) or np.any(hi2 < lo1 - MIN_RADIUS))


def preset_task(geom: StepGeometry, slot: int, A, b, lo, hi):
    """Pre-set of the piece ``{z : A z <= b}`` (box ``lo..hi``) under ``geom.modes[slot]``.

    Returns
    -------
    PresetOutcome
        With status ``PRESET_OK``, ``PRESET_EMPTY`` or ``PRESET_THIN`` (Chebyshev
        radius <= MIN_RADIUS).
    """
    n = geom.n
    none = (np.zeros((0, n)), np.zeros(0), -np.inf, np.zeros(n), np.zeros(n), 0.0)
    md = geom.modes[slot]
    if _box_disjoint(md.img_lo, md.img_hi, lo, hi):
        return PresetOutcome(PRESET_EMPTY, *none)
    if geom.margin > 0.0:  # steer that deep into the piece (SynthesisOptions.margin)
        b = inset_rhs(A, b, geom.margin)
    if geom.disturbance is not None:  # robust: whatever the disturbance, still inside
        b = erode_by_box(A, b, *geom.disturbance)
    target = Polytope(A, b, normalise=False)
    if md.vertices is not None:  # robust: one input for every vertex model
        lifted = robust_lifted_pre_set(md.vertices, md.domain, geom.constraints, target)
        if chebyshev_ball(lifted)[1] < -EMPTY_TOL:
            return PresetOutcome(PRESET_EMPTY, *none)
        Q = project(lifted, list(range(n)))
    elif md.decoupled is not None:
        tc, tr = chebyshev_ball(target)
        Q = segment_pre_set(md.A, md.B, md.f, md.decoupled, target, tc, tr)
    else:
        lifted = lifted_pre_set(md.A, md.B, md.f, md.domain, geom.constraints, target)
        if chebyshev_ball(lifted)[1] < -EMPTY_TOL:
            return PresetOutcome(PRESET_EMPTY, *none)
        Q = project(lifted, list(range(n)))
    centre, r = chebyshev_ball(Q)
    if not r > MIN_RADIUS:
        return PresetOutcome(PRESET_THIN if r > -EMPTY_TOL else PRESET_EMPTY, *none)
    loss = 0.0
    if geom.max_rows is not None and Q.n_rows > geom.max_rows:
        Q, loss = inner_simplify(Q, geom.max_rows, centre, geom.approx_depth, geom.row_growth)
        if loss > 0.0:
            r = chebyshev_ball(Q)[1]
            if not r > MIN_RADIUS:
                return PresetOutcome(PRESET_THIN, *none)
    qlo, qhi = bounding_box(Q)
    return PresetOutcome(PRESET_OK, np.array(Q.A), np.array(Q.b), float(r), qlo, qhi, float(loss))


def run_preset_batch(payload):
    """Run a batch of pre-set tasks.

    Parameters
    ----------
    payload : tuple
        ``(geom, tasks)`` with tasks ``(task_id, slot, A, b, lo, hi)``.

    Returns
    -------
    list of tuple
        ``(task_id, outcome, lps)`` per task (a :class:`PresetOutcome`).
    """
    geom, tasks = payload
    out = []
    for task_id, slot, A, b, lo, hi in tasks:
        clear_box_cache()  # LP counts of a task must not depend on the tasks before it
        before = _lps()
        res = preset_task(geom, slot, A, b, lo, hi)
        out.append((task_id, res, _lps() - before))
    return out


def cover_task(A, b, old, earlier, seed=0):
    """Classify a candidate ``{z : A z <= b}``.

    ``old`` are the (A, b) of the ``K_{j-1}`` pieces whose boxes meet the
    candidate's, ``earlier`` those of the layer's earlier candidates.
    Returns ``COVER_PRUNED`` (covered by ``old``), ``COVER_ABSORBED`` (covered
    by ``old`` and ``earlier`` together) or ``COVER_KEPT``.  A sampled witness
    (:mod:`pwactl.reach.sampling`, seeded with ``seed``) short-cuts the
    exact covering test when the candidate is clearly not covered.
    """
    from pwactl.geometry.setdiff import covers

    Q = Polytope(A, b, normalise=False)
    centre = chebyshev_ball(Q)[0]
    olds = [Polytope(a, c, normalise=False) for a, c in old]
    if olds and not has_uncovered_sample(Q.A, Q.b, centre, olds, seed=seed) and covers(Q, olds):
        return COVER_PRUNED
    if earlier:
        both = olds + [Polytope(a, c, normalise=False) for a, c in earlier]
        if not has_uncovered_sample(Q.A, Q.b, centre, both, seed=seed) and covers(Q, both):
            return COVER_ABSORBED
    return COVER_KEPT


def run_cover_batch(tasks):
    """Run a batch of cover tasks ``(cand_id, A, b, old, earlier)``; returns ``(cand_id, status, lps)``."""
    out = []
    for cand_id, A, b, old, earlier in tasks:
        clear_box_cache()  # LP counts of a task must not depend on the tasks before it
        before = _lps()
        status = cover_task(A, b, old, earlier, seed=cand_id)
        out.append((cand_id, status, _lps() - before))
    return out


def run_covers_check(payload):
    """The ``until_covers`` stop rule's test as a task: is ``{z : A z <= b}`` covered by the
    pieces ``[(A_i, b_i)]`` (those whose boxes meet it)?  ``payload`` is
    ``(key, A, b, pieces)``; returns ``[(key, covered, lps)]``."""
    key, A, b, pieces = payload
    clear_box_cache()
    before = _lps()
    ok = covered_by(Polytope(A, b, normalise=False),
                    [Polytope(a, c, normalise=False) for a, c in pieces])
    return [(key, bool(ok), _lps() - before)]
