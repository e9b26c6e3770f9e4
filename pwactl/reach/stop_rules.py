"""When a phase stops, and the hand-over check between phases.

Rules, checked after every completed step in this order (the first that
fires names the stop reason):

``converged``
    the step produced no new piece: ``K_j = K_{j-1}`` is the maximal
    controllable set (always stops; nothing more can be found);
``covers``
    the phase's ``until_covers`` set lies in ``K_j`` — points: every point
    in some piece; box, set or hull: the whole polytope is covered (exact
    covering test); phase: the *other* phase's target is covered (this is
    what the hand-over ``X_set,other ⊂ K_N,this`` needs);
``max_regions``
    the phase has at least this many pieces (layers 1..j; the key keeps its
    historic name, it does not count law regions); the command line's
    ``--max-regions`` overrides the spec;
``max_steps``
    j reached the limit (``--max-steps`` overrides the spec);
``time_limit``
    the phase's own time limit (spec) or the run's ``--time-limit`` (all
    phases, counted across resumes) ran out — checked also *inside* a step,
    whose unfinished work is then dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import MIN_RADIUS

__all__ = ["PhaseRules", "phase_rules", "covered", "covered_by", "cover_candidates",
           "uncovered_witness", "covers_reached",
           "boxes_meet", "drop_slivers", "meets_cover"]


@dataclass(frozen=True)
class PhaseRules:
    """The effective rules of one phase (scaled coordinates for cover sets)."""

    max_steps: int | None
    max_regions: int | None
    time_limit: float | None
    until_converged: bool
    cover_points: np.ndarray | None  # scaled, k x n
    cover_set: Polytope | None  # scaled box or other phase's target
    cover_label: str | None

    def to_dict(self):
        return {"max_steps": self.max_steps, "max_regions": self.max_regions,
                "time_limit": self.time_limit, "until_converged": self.until_converged,
                "until_covers": self.cover_label}


def phase_rules(problem, phase, scaling, max_steps=None, max_regions=None) -> PhaseRules:
    """Combine a phase's spec rules with command-line overrides."""
    st = phase.stop
    pts = box = label = None
    cov = st.until_covers
    if cov is not None:
        if cov.points is not None:
            pts = scaling.points(np.asarray(cov.points, dtype=np.float64).reshape(-1, problem.n))
            label = f"points ({pts.shape[0]})"
        elif cov.box is not None:
            box, label = scaling.state_set(cov.box), "box"
        elif cov.polytope is not None:
            box = scaling.state_set(cov.polytope)
            label = "set" if cov.hull_points is None else \
                f"hull of {len(cov.hull_points)} points"
        elif cov.phase is not None:
            box = scaling.state_set(problem.phase(cov.phase).target)
            label = f"target of phase {cov.phase}"
    return PhaseRules(
        max_steps=max_steps if max_steps is not None else st.max_steps,
        max_regions=max_regions if max_regions is not None else st.max_regions,
        time_limit=st.time_limit, until_converged=st.until_converged,
        cover_points=pts, cover_set=box, cover_label=label)


def boxes_meet(lo, hi, los, his):
    """Mask over boxes ``(los[k], his[k])`` that meet the box ``(lo, hi)`` (within MIN_RADIUS)."""
    if len(los) == 0:
        return np.zeros(0, dtype=bool)
    return np.all(los <= hi + MIN_RADIUS, axis=1) & np.all(his >= lo - MIN_RADIUS, axis=1)


def cover_candidates(P, pieces):
    """The polytopes of ``pieces`` whose boxes meet ``P``'s (what :func:`covered_by` needs)."""
    from pwactl.geometry.operations import bounding_box

    lo, hi = bounding_box(P)
    los = np.array([p.lo for p in pieces]).reshape(-1, P.dim)
    his = np.array([p.hi for p in pieces]).reshape(-1, P.dim)
    mask = boxes_meet(lo, hi, los, his)
    return [pieces[k].polytope for k in np.flatnonzero(mask)]


def covered(P, pieces) -> bool:
    """``P ⊆ ∪ pieces`` (pieces carry ``polytope``, ``lo``, ``hi``)."""
    return covered_by(P, cover_candidates(P, pieces))


def covered_by(P, polytopes) -> bool:
    """``P ⊆ ∪ polytopes``: a sampled witness outside them first, then the exact test."""
    from pwactl.geometry.operations import chebyshev_ball
    from pwactl.geometry.setdiff import covers

    from .sampling import has_uncovered_sample

    centre, r = chebyshev_ball(P)
    if np.isfinite(r) and r > MIN_RADIUS and has_uncovered_sample(P.A, P.b, centre, polytopes):
        return False
    return covers(P, polytopes)


def uncovered_witness(P, pieces):
    """A point of ``P`` outside ``∪ pieces``, or None."""
    from pwactl.geometry.setdiff import uncovered_point

    return uncovered_point(P, cover_candidates(P, pieces))


def covers_reached(rules: PhaseRules, pieces) -> bool:
    """Has ``K_j`` (the union of ``pieces``) reached the phase's ``until_covers`` set?"""
    if rules.cover_points is not None:
        inside = np.zeros(rules.cover_points.shape[0], dtype=bool)
        for p in pieces:
            inside |= p.polytope.contains_points(rules.cover_points)
            if inside.all():
                return True
        return bool(inside.all())
    if rules.cover_set is not None:
        return covered(rules.cover_set, pieces)
    return False


def meets_cover(P, rules: PhaseRules) -> bool:
    """Does the piece ``P`` contain a cover point, or meet the cover set with interior?"""
    from pwactl.geometry.operations import chebyshev_ball, intersect

    if rules.cover_points is not None:
        return bool(P.contains_points(rules.cover_points).any())
    if rules.cover_set is not None:
        return chebyshev_ball(intersect(P, rules.cover_set))[1] > MIN_RADIUS
    return False


def drop_slivers(order, results, rules: PhaseRules, ratio: float):
    """Drop the step's thin candidates: ``(kept order, number dropped)``.

    ``order`` lists candidate ids by decreasing Chebyshev radius;
    ``results[t][0]`` is the pre-set task's :class:`~pwactl.reach.tasks.PresetOutcome`.
    A candidate whose radius is below ``ratio`` times the step's largest is
    dropped unless it meets the phase's ``until_covers`` set (those are what
    the stop rule needs).  Dropping only shrinks ``K_j``, so every kept piece
    is still steerable into its successor: the layers stay sound, and states
    of dropped slivers are found in a later layer or not at all.
    """
    if ratio <= 0.0 or not order:
        return list(order), 0
    rmax = results[order[0]][0].radius
    kept = []
    for t in order:
        res = results[t][0]
        if res.radius >= ratio * rmax or meets_cover(Polytope(res.A, res.b, normalise=False), rules):
            kept.append(t)
    return kept, len(order) - len(kept)
