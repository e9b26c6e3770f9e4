"""What the checks look at: the problem, the laws and the layers, with per-region
quantities derived once (polytopes, closed-loop maps, bounding boxes).

Everything here is computed from the objects handed in (in practice: read
from the result file), never from a spec file on disk.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pwactl.geometry.lp import OPTIMAL, UNBOUNDED, solve_lp
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import LOCATE_BOX_MARGIN

__all__ = ["PhaseData", "VerifyContext", "support", "bbox", "certified_bbox", "union_tools"]


def union_tools():
    """The geometry engineer's ``(covers, uncovered_point)`` (imported lazily)."""
    from pwactl.geometry.setdiff import covers, uncovered_point

    return covers, uncovered_point


def support(P: Polytope, a):
    """``max a'x`` over ``P``: (value, maximiser).  ``+inf`` (maximiser None) when
    unbounded, ``-inf`` when ``P`` is empty."""
    res = solve_lp(-np.asarray(a, dtype=np.float64), P.A, P.b)
    if res.status == OPTIMAL:
        return -res.fun, res.x
    if res.status == UNBOUNDED:
        return np.inf, None
    return -np.inf, None


def bbox(P: Polytope):
    """Axis box ``(lo, hi)`` of ``P`` by 2n LPs (±inf where unbounded)."""
    n = P.dim
    lo, hi = np.empty(n), np.empty(n)
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        hi[j] = support(P, e)[0]
        lo[j] = -support(P, -e)[0]
    return lo, hi


def certified_bbox(P: Polytope):
    """Axis box of ``P`` by 2n fast LPs, plus an outer box certified by weak duality.

    Returns
    -------
    lo, hi : numpy.ndarray
        The fast LPs' optima (±inf where unbounded).
    olo, ohi : numpy.ndarray
        ``olo <= lo``, ``ohi >= hi``: each bound is the dual bound of its LP
        (:func:`pwactl.verify.exact._dual_bound`, the certificate verify's exact
        checks accept for a passing row), so ``P ⊆ [olo, ohi]`` whatever the
        fast LP's round-off; ±inf where no certificate is available.
    """
    from .exact import _dual_bound

    n = P.dim
    lo, hi = np.empty(n), np.empty(n)
    olo, ohi = np.full(n, -np.inf), np.full(n, np.inf)
    results = []
    for j in range(n):
        for sign in (1.0, -1.0):
            e = np.zeros(n)
            e[j] = sign
            res = solve_lp(-e, P.A, P.b)
            results.append((j, sign, e, res))
            if res.status == OPTIMAL:
                v = -res.fun
            else:
                v = np.inf if res.status == UNBOUNDED else -np.inf
            if sign > 0:
                hi[j] = v
            else:
                lo[j] = -v
    if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)):
        for j, sign, e, res in results:
            if res.status != OPTIMAL:
                continue
            ub = _dual_bound(P, e, res, (lo, hi))
            if sign > 0:
                ohi[j] = max(ub, hi[j])
            else:
                olo[j] = min(-ub, lo[j])
    return lo, hi, olo, ohi


@dataclass
class PhaseData:
    """One phase of the result as the checks see it.

    Attributes
    ----------
    name : str
    phase : pwactl.model.Phase
    law : pwactl.law.table.PiecewiseAffineLaw
    layers : pwactl.results.PhaseLayers or None
    polys : list of Polytope
        The law's regions.
    M, t : numpy.ndarray
        Closed loop of region r: ``x+ = M[r] x + t[r]`` with
        ``M = A + B F``, ``t = B G + f`` of the region's mode.  For a clipped
        law (``law.bounds`` set) this is the loop of the unclipped gain only;
        its checks (:mod:`pwactl.verify.clipped`) do not use it.
    lo, hi : numpy.ndarray, shape (R, n)
        Bounding boxes of the regions (computed here, not read).
    """

    name: str
    phase: object
    law: object
    layers: object
    polys: list
    M: np.ndarray
    t: np.ndarray
    lo: np.ndarray = None
    hi: np.ndarray = None
    samples: np.ndarray = None
    sample_region: np.ndarray = None
    olo: np.ndarray = None
    ohi: np.ndarray = None
    _own: dict = field(default=None, repr=False)
    _piece_boxes: dict = field(default=None, repr=False)
    _inputs: object = field(default=None, repr=False)
    _urows: tuple = field(default=None, repr=False)
    plant_seed: tuple = None

    def pieces(self, layer):
        """The stored layer pieces of ``layer`` (empty when unknown)."""
        if self.layers is None or layer < 0 or layer >= len(self.layers.layers):
            return ()
        return self.layers.layers[layer]

    def successor_set(self, r):
        """The stored piece region ``r`` claims to map into, or None when the
        stored indices do not name one."""
        j = int(self.law.layer[r]) - 1
        s = int(self.law.successor[r])
        pcs = self.pieces(j)
        if 0 <= s < len(pcs):
            return pcs[s].polytope
        return None

    def outer(self, r):
        """Certified outer box ``(olo, ohi)`` of region ``r`` (see :func:`certified_bbox`)."""
        return None if self.olo is None else (self.olo[r], self.ohi[r])

    def box(self, r):
        """Bounding box ``(lo, hi)`` of region ``r`` (None before :meth:`VerifyContext.compute_boxes`)."""
        return None if self.lo is None else (self.lo[r], self.hi[r])

    def own_regions(self, layer, piece):
        """Indices of the law regions computed for stored piece ``piece`` of ``layer``."""
        if self._own is None:
            own = {}
            for r, key in enumerate(zip(np.asarray(self.law.layer).tolist(),
                                        np.asarray(self.law.piece).tolist())):
                own.setdefault(key, []).append(r)
            self._own = {key: np.asarray(v, dtype=np.int64) for key, v in own.items()}
        return self._own.get((int(layer), int(piece)), np.zeros(0, dtype=np.int64))

    def lower_pieces(self, layer, lo, hi):
        """``(j, k)`` of the stored pieces of layers ``1 .. layer-1`` whose box meets
        ``[lo, hi]`` (piece boxes by fast LPs, computed once per process, widened by
        ``LOCATE_BOX_MARGIN``: they only pick candidates)."""
        if self._piece_boxes is None:
            self._piece_boxes = {}
        out = []
        w = LOCATE_BOX_MARGIN
        for j in range(1, min(layer, len(self.layers.layers) if self.layers else 0)):
            if j not in self._piece_boxes:
                bx = [bbox(pc.polytope) for pc in self.layers.layers[j]]
                self._piece_boxes[j] = (np.array([b[0] for b in bx]).reshape(len(bx), -1),
                                        np.array([b[1] for b in bx]).reshape(len(bx), -1))
            plo, phi = self._piece_boxes[j]
            ok = np.all((plo <= hi + w) & (phi >= lo - w), axis=1)
            out.extend((j, int(k)) for k in np.flatnonzero(ok))
        return out

    def lower(self, layer):
        """Indices of law regions with layer strictly below ``layer``."""
        return np.flatnonzero(np.asarray(self.law.layer) < layer)

    def boxes_overlapping(self, lo, hi, candidates=None):
        """Indices (among ``candidates``) of regions whose box meets ``[lo, hi]``."""
        idx = np.arange(len(self.polys)) if candidates is None else np.asarray(candidates)
        if idx.size == 0:
            return idx
        w = LOCATE_BOX_MARGIN  # boxes come from fast LPs: widen them, never miss a neighbour
        ok = np.all((self.lo[idx] <= hi + w) & (self.hi[idx] >= lo - w), axis=1)
        return idx[ok]


@dataclass
class VerifyContext:
    """Problem, laws and layers of a result, with derived per-region data.

    Build it with :meth:`build`, which scales the coordinates.

    Parameters
    ----------
    problem : pwactl.model.Problem
    laws : dict
        phase name -> PiecewiseAffineLaw.
    layers : dict
        phase name -> PhaseLayers (may lack phases; coverage then has nothing to check).
    source : str
        Where the result came from (for the report).
    """

    problem: object
    laws: dict
    layers: dict
    source: str = "<memory>"
    phases: dict = field(default_factory=dict)
    raw_problem: object = None
    raw_laws: dict = None
    raw_layers: dict = None
    scaling: object = None

    @classmethod
    def build(cls, problem, laws, layers, source="<memory>"):
        """Derive everything the checks need; the checks see ``problem``, ``laws``
        and ``layers`` in scaled coordinates (:mod:`pwactl.verify.scaled`), the
        originals stay in ``raw_problem``, ``raw_laws``, ``raw_layers``."""
        from .scaled import scaled_objects

        sc, pz, lz, yz = scaled_objects(problem, laws, layers)
        ctx = cls(pz, lz, yz, source, raw_problem=problem, raw_laws=dict(laws),
                  raw_layers=dict(layers or {}), scaling=sc)
        problem = pz
        for ph in problem.phases:
            if ph.name not in ctx.laws:
                continue
            law = ctx.laws[ph.name]
            polys = list(law.regions)
            R, n = len(polys), problem.n
            M = np.empty((R, n, n))
            t = np.empty((R, n))
            for r in range(R):
                i = int(law.mode[r])
                if 0 <= i < len(problem.modes):
                    md = problem.modes[i]
                    M[r] = md.A + md.B @ law.F[r]
                    t[r] = md.B @ law.G[r] + md.f
                else:  # reported by the containment check; keep the arrays defined
                    M[r] = np.nan
                    t[r] = np.nan
            ctx.phases[ph.name] = PhaseData(ph.name, ph, law, ctx.layers.get(ph.name), polys, M, t)
        return ctx

    @property
    def phase_names(self):
        return [p.name for p in self.problem.phases if p.name in self.phases]

    def compute_boxes(self, progress=None):
        """Bounding boxes of every region (2n LPs each) and their certified outer boxes."""
        for pd in self.phases.values():
            R, n = len(pd.polys), self.problem.n
            pd.lo, pd.hi = np.empty((R, n)), np.empty((R, n))
            pd.olo, pd.ohi = np.empty((R, n)), np.empty((R, n))
            for r, P in enumerate(pd.polys):
                pd.lo[r], pd.hi[r], pd.olo[r], pd.ohi[r] = certified_bbox(P)
                if progress is not None:
                    progress(1)
