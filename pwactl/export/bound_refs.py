"""A clipped law's bounds as references to its successors' rows (``pwactl export``).

A bound of region ``r`` (mode ``i``, successor region ``P`` of the layer below) is the
input at which the successor meets one row ``a'z <= b`` of ``P`` moved in by an offset
``mu`` (the phase's margin, less the stored regions' inset)::

    a'(A_z z + B_z w + f_z) <= b - mu   <=>   w <= (b - mu - a'(A_z z + f_z)) / a'B_z

(``w >= ...`` where ``a'B_z < 0``), in the scaled coordinates of the synthesis
(``z = (x - cx)/sx``, ``w = (u - cu)/su``: :class:`pwactl.scaling.Scaling`, the frame of
the exported tables).  ``P``'s rows are already in the exported tables (they locate ``P``),
so such a bound needs only the row's hyperplane reference, one offset per region and each
mode's scaled dynamics, instead of ``n + 1`` doubles: on the powertrain the bound rows were
the largest table (625 kB of 1 MB with ``--float32``).

A bound is referenced only when the row found for it gives the stored bound within
:data:`~pwactl.geometry.tolerances.REF_TOL`, measured as the successor's row test
``a'z+ - b`` over the frame's box (the scale of the phase's margin, >= 1e-6, which the
law keeps between its successors and ``P``'s facets).  In that measure the bound is well
conditioned; its coefficients in ``u = F_b x + G_b`` reach 1e8 where ``a`` is nearly
orthogonal to ``B``.  Bounds of layer 1 (the successor is the target), bounds of a robust
law (several models, eroded rows) and rows with ``|a'B_z| < REF_MIN_SLOPE`` stay explicit.

With ``--float32`` the referenced rows are the rounded ones, so the exported law's bounds
are recomputed from them (:func:`bounds_from_rows`, in double); ``pwactl verify --float32``
proves that law (:mod:`pwactl.verify.float32`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pwactl.geometry.tolerances import ACCEPT_SLACK, CONTAIN_TOL, REF_MIN_SLOPE, REF_TOL
from pwactl.law.table import InputBounds

__all__ = ["BoundReferences", "reference_bounds", "bounds_from_rows", "merge_shift"]

#: ``|z|`` per axis over the regions (the frame maps the state constraints to [-1, 1]).
_REACH = 1.0 + 1e-3
#: The lowest offset a region's computed bounds may aim at: that of a law without margin,
#: whose successors land on the stored regions relaxed by ``CONTAIN_TOL - ACCEPT_SLACK``,
#: just inside what point location accepts.  A region whose offset would have to go below
#: it keeps its stored bounds.
_LOWEST_OFFSET = -(CONTAIN_TOL - ACCEPT_SLACK)


@dataclass(frozen=True, eq=False)
class BoundReferences:
    """Which bounds of a clipped law come from a successor row, and what evaluates them.

    Attributes
    ----------
    row : numpy.ndarray of int64, shape (K,)
        Per bound (``law.bounds`` order): the index of its row in the law's stacked region
        rows (``law.regions.rows``, frame coordinates), -1 for an explicit bound.
    offset : numpy.ndarray, shape (R,)
        ``mu`` of each region (0 where it has no referenced bound).
    error : numpy.ndarray, shape (K,)
        Per referenced bound: how far the row's bound (with the region's ``mu``) is from
        the stored one, as the successor's row test over the frame's box (<= ``REF_TOL``).
    dynamics : dict
        Mode index -> ``(A_z (n, n), B_z (n,), f_z (n,))``, scaled.
    cu, su : float
        The input's scaling ``u = cu + su w``.
    inv : numpy.ndarray, shape (K,), optional
        Per referenced bound, the stored reciprocal ``1 / a'B_z`` (rounded to float32 for
        ``--float32``; :func:`bounds_from_rows` sets it), so the code multiplies instead of
        computing ``a'B_z`` and dividing.
    """

    row: np.ndarray
    offset: np.ndarray
    error: np.ndarray
    dynamics: dict
    cu: float
    su: float
    inv: np.ndarray | None = None

    @property
    def count(self) -> int:
        return int(np.count_nonzero(self.row >= 0))


def _successor_index(law):
    key = {(int(l), int(p)): r for r, (l, p) in enumerate(zip(law.layer, law.piece))}
    return [key.get((int(l) - 1, int(s)), -1) for l, s in zip(law.layer, law.successor)]


def _scaled_bounds(F, G, frame, cu, su):
    """Bounds ``u <> F x + G`` as ``w <> c'z + d``."""
    c = F * frame.scale[None, :] / su
    d = (F @ frame.centre + G - cu) / su
    return c, d


def reference_bounds(law_z, problem, frame) -> BoundReferences | None:
    """The references of a clipped law whose regions are in ``frame``'s coordinates
    (``frame.stack``: unit rows in ``z``); None for a law without bounds, with more than
    one input, or robust.

    Each bound of a region of layer >= 2 is matched with the row of its successor whose
    bound has the same slope in ``z`` (within ``REF_TOL / 2`` as a row test over the box);
    the offsets ``mu`` the matched rows imply are taken by their median per region, and a
    bound stays referenced only within ``REF_TOL / 2`` of it."""
    from pwactl.locate.frame import problem_scaling

    B = law_z.bounds
    if B is None or law_z.G.shape[1] != 1 or problem is None:
        return None
    ph = next((p for p in problem.phases if p.name == law_z.phase), None)
    if ph is None or ph.uncertainty is not None:
        return None
    sc = problem_scaling(problem)
    cu, su = float(sc.cu[0]), float(sc.su[0])
    st = law_z.regions
    succ = _successor_index(law_z)
    rows = np.full(len(B.side), -1, dtype=np.int64)
    error = np.zeros(len(B.side), dtype=np.float64)
    offset = np.zeros(len(law_z), dtype=np.float64)
    dynamics = {}
    for r in range(len(law_z)):
        k0, k1 = int(B.offsets[r]), int(B.offsets[r + 1])
        P = succ[r]
        if k1 == k0 or P < 0 or st.offsets[P + 1] == st.offsets[P]:
            continue  # no bound, no successor region, or one without rows: stored rows
        i = int(law_z.mode[r])
        if i not in dynamics:
            md = problem.modes[i]
            Az, Bz, fz = sc.dynamics(md.A, md.B, md.f)
            dynamics[i] = (Az, Bz.reshape(-1), fz)
        Az, Bz, fz = dynamics[i]
        j0, j1 = int(st.offsets[P]), int(st.offsets[P + 1])
        a, b = st.rows[j0:j1], st.b[j0:j1]
        den, slope, e = a @ Bz, a @ Az, a @ fz
        c, d = _scaled_bounds(B.F[k0:k1], B.G[k0:k1], frame, cu, su)
        # |den_j (c_k - c~_j)|_1 with c~_j = -slope_j / den_j: the row test's slope error
        err = np.abs(den[None, :, None] * c[:, None, :] + slope[None, :, :]).sum(axis=2)
        ok = (np.sign(den)[None, :] == B.side[k0:k1, None]) & (np.abs(den) >= REF_MIN_SLOPE)[None, :]
        err = np.where(ok, err * _REACH, np.inf)
        best = np.argmin(err, axis=1) if a.shape[0] else np.zeros(k1 - k0, dtype=np.int64)
        slope_err = err[np.arange(k1 - k0), best]
        found = slope_err <= REF_TOL / 2
        if not np.any(found):
            continue
        mu = b[best] - e[best] - den[best] * d
        centre = float(np.median(mu[found]))
        found &= np.abs(mu - centre) <= REF_TOL / 2
        offset[r] = centre
        rows[k0:k1][found] = j0 + best[found]
        error[k0:k1][found] = slope_err[found] + np.abs(mu - centre)[found]
    if not np.any(rows >= 0):
        return None
    return BoundReferences(row=rows, offset=offset, error=error, dynamics=dynamics, cu=cu, su=su)


def bounds_from_rows(law_z, refs: BoundReferences, frame, exact=None, merge=0.0, float32=False):
    """``(bounds, refs)``: the bounds the export computes, in double, user units: every
    referenced one from the row it references in ``law_z``'s regions, the others as
    stored; and the references that remain (a rounded row whose slope ``a'B_z`` falls
    below ``REF_MIN_SLOPE`` or changes sign keeps its bound explicit).

    Each region's offset is lowered so that every row admits, at each state, every input
    the stored bound admitted: by the match's error (``refs.error``), by ``merge`` (what
    merging rows into the hyperplane table moved a row test:
    :func:`merge_shift`), by the double evaluation's error, and by the most any of its
    referenced rows moved from ``exact`` (the rows ``law_z``'s were rounded from:
    ``b - b32`` plus ``|a - a32|_1`` over the box; None: not rounded).  Where the stored
    bounds admit an input (the whole region, by its pair cuts), the computed ones then do
    too, and the successor stays within the lowered offset (~5e-6 on the powertrain,
    ~3e-7 less with ``--float32``) of its piece's facets.  Without the lowering a rounded
    row nearly parallel to ``B`` (most are) moved its bound by ~1e-4 of the input range,
    emptied the interval near the region's boundary, and the clip then left the successor
    by 2e-4.  A region whose offset cannot be lowered (a phase without margin: its law
    already steers onto the accepted sets' boundaries) keeps its stored bounds.

    The code evaluates a referenced bound as ``w = (b - mu - a'(A_z z + f_z)) * inv`` with
    the stored reciprocal ``inv = (1 + e) / a'B_z`` (``float32``: rounded to float32,
    ``|e| <= 2^-24``; else ``|e| <= 2^-53``), so the computed bound is that, and the offset
    is lowered by ``|e| / (1 - |e|)`` times the largest ``|b - mu - a'(A_z z + f_z)|`` over
    the box as well: ``(num + d)(1 + e) >= num`` then holds on either side."""
    B = law_z.bounds
    F, G = B.F.copy(), B.G.copy()
    row = refs.row.copy()
    offset = refs.offset.copy()
    st = law_z.regions
    n = st.rows.shape[1]
    moved = (n + 2) * 2.0 ** -53 * (np.abs(st.rows).sum(axis=1) * _REACH + np.abs(st.b)) + merge
    if exact is not None:
        moved = moved + exact.b - st.b + np.abs(exact.rows - st.rows).sum(axis=1) * _REACH
    inv = np.zeros(len(B.side))
    eps = (2.0 ** -24 if float32 else 2.0 ** -53) + 2.0 ** -52  # the reciprocal, the product
    for r in range(len(law_z)):
        k0, k1 = int(B.offsets[r]), int(B.offsets[r + 1])
        ks = np.arange(k0, k1)[row[k0:k1] >= 0]
        if ks.size == 0:
            continue
        Az, Bz, fz = refs.dynamics[int(law_z.mode[r])]
        a, b = st.rows[row[ks]], st.b[row[ks]]
        den = a @ Bz
        good = (np.sign(den) == B.side[ks]) & (np.abs(den) >= REF_MIN_SLOPE)
        row[ks[~good]] = -1
        ks, a, b, den = ks[good], a[good], b[good], den[good]
        if ks.size == 0:
            continue
        y_max = np.abs(Az).sum(axis=1) * _REACH + np.abs(fz)      # |A_z z + f_z| on the box
        num_max = np.abs(b) + abs(refs.offset[r]) + 1.0 + np.abs(a) @ y_max
        lowered = refs.offset[r] - float(np.max(moved[row[ks]] + refs.error[ks]
                                                + eps / (1.0 - eps) * num_max))
        if lowered < _LOWEST_OFFSET:  # no margin to lower into: keep the stored bounds
            row[ks] = -1
            continue
        offset[r] = lowered
        q = 1.0 / den
        q = q.astype(np.float32).astype(np.float64) if float32 else q
        inv[ks] = q
        c = -q[:, None] * (a @ Az)                        # w <> c'z + d
        d = q * (b - offset[r] - a @ fz)
        F[ks] = refs.su * c / frame.scale[None, :]        # u <> F x + G
        G[ks] = refs.cu + refs.su * d - F[ks] @ frame.centre
    out = InputBounds(F=F, G=G, side=B.side, offsets=B.offsets)
    return out, BoundReferences(row=row, offset=offset, error=refs.error, dynamics=refs.dynamics,
                                cu=refs.cu, su=refs.su, inv=inv)


def merge_shift(pool) -> float:
    """The most merging a row into ``pool`` (:func:`pwactl.locate.hyperplanes.pool_hyperplanes`)
    moved its row test over the frame's box."""
    n = pool.a.shape[1] if pool.a.ndim == 2 else 0
    return float(pool.max_normal_change * n * _REACH + pool.max_offset_change)
