"""The condensed mp-QP of a linear MPC (the textbook explicit MPC).

Finite-horizon problem for ``x+ = A x + B u``::

    min  sum_{k=0}^{N-1} (x_k' Q x_k + u_k' R u_k) + x_N' P x_N
    s.t. umin <= u_k <= umax (k = 0..N-1),   xmin <= x_k <= xmax (k = 1..N),

with θ = x_0 and z = (u_0, ..., u_{N-1}).  Eliminating the states gives the
mp-QP ``min ½ z'Hz + (f + Fθ)'z  s.t.  A z <= b + Bθ`` of
:func:`pwactl.mpqp.solve_mpqp` (the cost above is ``½ z'Hz + θ'F'z`` plus
a term in θ alone).
"""

from __future__ import annotations

import numpy as np

from pwactl.geometry.polytope import Polytope

__all__ = ["condensed_mpqp", "prediction_matrices"]


def prediction_matrices(A, B, N):
    """``Sx`` (N n × n) and ``Su`` (N n × N m) with ``[x_1; ...; x_N] = Sx x_0 + Su U``."""
    A = np.atleast_2d(np.asarray(A, dtype=np.float64))
    B = np.asarray(B, dtype=np.float64).reshape(A.shape[0], -1)
    n, m = B.shape
    Sx = np.zeros((N * n, n))
    Su = np.zeros((N * n, N * m))
    Ak = np.eye(n)
    powers = []
    for k in range(N):
        powers.append(Ak)
        Ak = A @ Ak
        Sx[k * n:(k + 1) * n] = Ak
    for k in range(N):                 # x_{k+1} = sum_j A^{k-j} B u_j
        for j in range(k + 1):
            Su[k * n:(k + 1) * n, j * m:(j + 1) * m] = powers[k - j] @ B
    return Sx, Su


def _bounds(v, size, name):
    v = np.broadcast_to(np.asarray(v, dtype=np.float64), (size,)) if np.ndim(v) == 0 \
        else np.asarray(v, dtype=np.float64).reshape(-1)
    if v.size != size:
        raise ValueError(f"{name} must be a scalar or have {size} entries, got {v.size}")
    return v


def condensed_mpqp(A, B, Q, R, P, N, xmin, xmax, umin, umax):
    """Build the condensed explicit-MPC mp-QP.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    Q, P : array_like, shape (n, n)
        Stage and terminal state weights (symmetric positive semidefinite).
    R : array_like, shape (m, m) or scalar
        Input weight (positive definite).
    N : int
        Horizon (>= 1).
    xmin, xmax : array_like, shape (n,) or scalar
        State bounds on x_1..x_N; they also bound θ = x_0.  Entries may be
        infinite for θ's box only where the resulting Θ stays bounded.
    umin, umax : array_like, shape (m,) or scalar
        Input bounds on u_0..u_{N-1}.

    Returns
    -------
    H, f, F, A, b, B, theta_set
        The mp-QP of :func:`pwactl.mpqp.solve_mpqp`: ``H = 2 (Su'Q̄Su + R̄)``,
        ``f = 0``, ``F = 2 Su'Q̄Sx``; rows: input bounds, then upper and lower
        state bounds for k = 1..N (rows with infinite bounds are left out);
        ``theta_set`` = the box ``xmin <= x_0 <= xmax``.
    """
    A = np.atleast_2d(np.asarray(A, dtype=np.float64))
    n = A.shape[0]
    B = np.asarray(B, dtype=np.float64).reshape(n, -1)
    m = B.shape[1]
    N = int(N)
    if N < 1:
        raise ValueError(f"horizon N must be >= 1, got {N}")
    Q = np.asarray(Q, dtype=np.float64).reshape(n, n)
    P = np.asarray(P, dtype=np.float64).reshape(n, n)
    R = np.asarray(R, dtype=np.float64).reshape(m, m)
    xmin, xmax = _bounds(xmin, n, "xmin"), _bounds(xmax, n, "xmax")
    umin, umax = _bounds(umin, m, "umin"), _bounds(umax, m, "umax")
    Sx, Su = prediction_matrices(A, B, N)
    Qbar = np.zeros((N * n, N * n))
    for k in range(N):
        Qbar[k * n:(k + 1) * n, k * n:(k + 1) * n] = Q if k < N - 1 else P
    Rbar = np.kron(np.eye(N), R)
    H = 2.0 * (Su.T @ Qbar @ Su + Rbar)
    H = 0.5 * (H + H.T)
    F = 2.0 * Su.T @ Qbar @ Sx
    f = np.zeros(N * m)
    I = np.eye(N * m)
    rows, rhs, Bth = [], [], []
    for sign, bound in ((1.0, np.tile(umax, N)), (-1.0, -np.tile(umin, N))):
        ok = np.isfinite(bound)
        rows.append(sign * I[ok])
        rhs.append(bound[ok])
        Bth.append(np.zeros((ok.sum(), n)))
    for sign, bound in ((1.0, np.tile(xmax, N)), (-1.0, -np.tile(xmin, N))):
        ok = np.isfinite(bound)
        rows.append(sign * Su[ok])
        rhs.append(bound[ok])
        Bth.append(-sign * Sx[ok])
    Az = np.vstack(rows)
    b = np.concatenate(rhs)
    Bm = np.vstack(Bth)
    theta_set = Polytope.from_box(xmin, xmax)
    return H, f, F, Az, b, Bm, theta_set
