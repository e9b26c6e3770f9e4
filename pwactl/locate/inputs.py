"""The admissible inputs at a state, and the law's input brought into them.

A state accepted by point location may lie up to ``CONTAIN_TOL`` (scaled units)
outside its region, where the region's affine law is extrapolated and can leave
the input constraints (by ``|F| CONTAIN_TOL``: large for thin regions with large
gains).  So the returned input is the law's input ``u`` when it is admissible,
and otherwise its projection onto the admissible set of the phase at ``x``,

    U(x) = {u : C_x x + C_u u <= c}     (the rows of ``phase.constraints`` with an input part),

Euclidean in the scaled inputs ``w = (u - cu) / su``:

- when every input row is a bound on one input (a box), the projection is the
  clipping to the box, exact in the user's units;
- otherwise it is computed exactly by enumerating candidate active sets ``S``
  (at most ``m`` rows with independent input parts, by size then index), each
  with its precomputed inverse Gram matrix: ``w = w0 - A_S' lam``,
  ``lam = G_S^-1 (A_S w0 - beta_S)``; the first ``S`` with ``lam >= -FEAS_TOL``
  and every row within ``FEAS_TOL`` is the projection (KKT), and the result is
  clipped to the bounds.  No ``S`` qualifies only when ``U(x)`` is empty: the
  state is then reported outside the phase (no admissible input exists).

The exported C code (:mod:`pwactl.export.c_code`) runs the same tables the same way.
"""

from __future__ import annotations

import itertools

import numpy as np

from pwactl.geometry.tolerances import FEAS_TOL, LICQ_TOL, ZERO_ROW_TOL

__all__ = ["AdmissibleInputs"]


class AdmissibleInputs:
    """The admissible-input map ``x -> U(x)`` of one phase, and the projection onto it.

    Parameters
    ----------
    constraints : Polytope
        The phase's joint ``(x, u)`` constraints (dimension ``n + m``).
    n, m : int
    scaling : pwactl.scaling.Scaling
        Its ``cx, sx`` must be those of the point-location frame.

    Attributes
    ----------
    lo, hi : numpy.ndarray, shape (m,)
        The bounds (user units) given by rows on one input alone (±inf where none).
    general : bool
        Whether some input row couples inputs or involves the state (then the
        enumeration runs where the law's input violates a row).
    rows_z, rows_w, rows_b : numpy.ndarray
        Every row with an input part, unit-norm in ``(z, w)``:
        ``rows_z z + rows_w w <= rows_b``.
    subsets : list of tuple of int
        Candidate active sets (indices into the rows), in the order they are tried.
    ginv : numpy.ndarray, shape (len(subsets), m, m)
        ``G_S^-1 = (A_S A_S')^-1`` of each, zero-padded to ``m x m``.
    """

    def __init__(self, constraints, n, m, scaling):
        A = np.asarray(constraints.A, dtype=np.float64).reshape(-1, n + m)
        b = np.asarray(constraints.b, dtype=np.float64).reshape(-1)
        Ax, Au = A[:, :n], A[:, n:]
        unorm = np.linalg.norm(Au, axis=1)
        involves = unorm > ZERO_ROW_TOL * np.maximum(np.linalg.norm(A, axis=1), 1.0)
        single = np.count_nonzero(Au, axis=1) == 1
        box = involves & single & np.all(Ax == 0.0, axis=1)
        self.n, self.m = n, m
        self.lo, self.hi = np.full(m, -np.inf), np.full(m, np.inf)
        for k in np.flatnonzero(box):
            j = int(np.flatnonzero(Au[k])[0])
            bound = b[k] / Au[k, j]
            if Au[k, j] > 0:
                self.hi[j] = min(self.hi[j], bound)
            else:
                self.lo[j] = max(self.lo[j], bound)
        self.general = bool(np.any(involves & ~box))
        s = np.concatenate([scaling.sx, scaling.su])
        c = np.concatenate([scaling.cx, scaling.cu])
        self.cu = np.asarray(scaling.cu, dtype=np.float64)
        self.su = np.asarray(scaling.su, dtype=np.float64)
        Aj = A[involves] * s
        bj = b[involves] - A[involves] @ c
        nrm = np.linalg.norm(Aj, axis=1)
        self.rows_z = np.ascontiguousarray(Aj[:, :n] / nrm[:, None])
        self.rows_w = np.ascontiguousarray(Aj[:, n:] / nrm[:, None])
        self.rows_b = bj / nrm
        self.subsets, ginv = [], []
        if self.general:
            p = self.rows_b.size
            for k in range(1, min(m, p) + 1):
                for S in itertools.combinations(range(p), k):
                    Aw = self.rows_w[list(S)]
                    wn = Aw / np.linalg.norm(Aw, axis=1)[:, None]
                    if np.linalg.eigvalsh(wn @ wn.T).min() <= LICQ_TOL:
                        continue  # dependent input parts: never a vertex of the projection
                    g = np.zeros((m, m))
                    g[:k, :k] = np.linalg.inv(Aw @ Aw.T)
                    self.subsets.append(S)
                    ginv.append(g)
        self.ginv = np.array(ginv).reshape(-1, m, m)

    def project(self, Z, U):
        """The admissible input nearest to the law's ``U`` at the states whose frame
        coordinates are ``Z`` (rows where ``U`` is admissible unchanged).

        Returns
        -------
        U : numpy.ndarray, shape (N, m)
        ok : numpy.ndarray of bool, shape (N,)
            False where ``U(x)`` is empty (no admissible input; the row of ``U`` is NaN).
        """
        U = np.array(U, dtype=np.float64, copy=True).reshape(-1, self.m)
        ok = np.ones(U.shape[0], dtype=bool)
        if not self.general:
            return np.minimum(np.maximum(U, self.lo), self.hi), ok
        W0 = (U - self.cu) / self.su
        beta = self.rows_b - Z @ self.rows_z.T
        bad = np.flatnonzero(np.any(W0 @ self.rows_w.T - beta > 0.0, axis=1))
        if bad.size == 0:
            return U, ok
        Wb, Bb = W0[bad], beta[bad]
        out = np.full((bad.size, self.m), np.nan)
        todo = np.ones(bad.size, dtype=bool)
        for S, g in zip(self.subsets, self.ginv):
            if not todo.any():
                break
            I = list(S)
            k = len(I)
            Aw = self.rows_w[I]
            r = Wb @ Aw.T - Bb[:, I]
            lam = r @ g[:k, :k].T
            W = Wb - lam @ Aw
            good = todo & np.all(lam >= -FEAS_TOL, axis=1) \
                & np.all(W @ self.rows_w.T - Bb <= FEAS_TOL, axis=1)
            out[good] = W[good]
            todo &= ~good
        Ub = self.cu + self.su * out
        U[bad] = np.minimum(np.maximum(Ub, self.lo), self.hi)
        ok[bad[todo]] = False
        U[bad[todo]] = np.nan
        return U, ok

    def violation(self, Z, U):
        """Largest row violation ``rows_z z + rows_w w - rows_b`` (scaled units) per state
        (``-inf`` without input rows); the box bounds are in it too."""
        if self.rows_b.size == 0:
            return np.full(np.atleast_2d(U).shape[0], -np.inf)
        W = (np.atleast_2d(U) - self.cu) / self.su
        return np.max(W @ self.rows_w.T + Z @ self.rows_z.T - self.rows_b, axis=1)
