"""The acceleration controller: discrete LQ with integral action on the acceleration error.

Designed on one mode's discrete model (the contact mode ``co+`` of the powertrain)
augmented with the integrator ``z[k+1] = z[k] + Ts (a_ref - a[k])``, where the tracked
acceleration is ``a = r * d(x_s)/dt`` computed from the same mode's *continuous*
dynamics (the paper's eq. 30: ``a_l = r * omega_l'``).

The integral of an acceleration error is an uncontrollable mode at exactly ``z = 1``
(the DC gain from torque to acceleration is zero), so the Riccati equation is solved
with the integrator leaking by ``LQ_INTEGRATOR_LEAK`` in the design model only; the
gain converges as the leak goes to zero and the controller runs the exact integrator.
In closed loop the integrator then acts as a speed error against the ramp
``v0 + a_ref t``, which is what makes the acceleration settle at ``a_ref``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from pwactl.errors import SimulationError
from pwactl.geometry.tolerances import LQ_INTEGRATOR_LEAK

__all__ = ["AccelerationLQ"]


class AccelerationLQ:
    """Discrete LQ state feedback ``u = -Kx x - Kz z`` with an acceleration integrator.

    Parameters
    ----------
    mode : pwactl.model.Mode
        The design mode (needs ``A, B`` and the continuous ``Ac, Bc, fc``).
    Ts : float
        Sample time.
    acc_index : int
        Index of the state whose derivative is the tracked acceleration.
    scale : float
        ``a = scale * d(x[acc_index])/dt`` (the wheel radius for the powertrain).
    Q, R : array_like
        State (n x n) and input (m x m) weights.
    Qi : float
        Weight of the integrator state.

    Attributes
    ----------
    Kx : numpy.ndarray, shape (m, n)
    Kz : numpy.ndarray, shape (m, 1)
    z : float
        The integrator state (set by :meth:`reset_bumpless`).
    """

    def __init__(self, mode, Ts, acc_index, scale, Q, R, Qi):
        A, B = np.asarray(mode.A, float), np.asarray(mode.B, float)
        n, m = B.shape
        Q = np.asarray(Q, float)
        R = np.atleast_2d(np.asarray(R, float))
        if Q.shape != (n, n) or R.shape != (m, m):
            raise SimulationError(f"simulation.lq: Q must be {n}x{n} and R {m}x{m}; got {Q.shape}, {R.shape}")
        self.Ts = float(Ts)
        self.C = scale * np.asarray(mode.Ac, float)[acc_index]       # a = C x + D u + d
        self.D = scale * np.asarray(mode.Bc, float)[acc_index]
        self.d = float(scale * np.asarray(mode.fc, float).reshape(-1)[acc_index])
        Aa = np.zeros((n + 1, n + 1))
        Aa[:n, :n] = A
        Aa[n, :n] = -self.Ts * self.C
        Aa[n, n] = 1.0 - LQ_INTEGRATOR_LEAK
        Ba = np.vstack([B, -self.Ts * self.D.reshape(1, m)])
        Qa = np.zeros((n + 1, n + 1))
        Qa[:n, :n] = Q
        Qa[n, n] = float(Qi)
        try:
            P = solve_discrete_are(Aa, Ba, Qa, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise SimulationError(f"simulation.lq: the Riccati equation of the back-up LQ has no "
                                  f"stabilising solution on mode {mode.name} ({exc})") from exc
        K = np.linalg.solve(R + Ba.T @ P @ Ba, Ba.T @ P @ Aa)
        self.Kx, self.Kz = K[:, :n], K[:, n:]
        Aa[n, n] = 1.0
        self.closed_loop_eigenvalues = np.linalg.eigvals(Aa - Ba @ K)
        self.a_ref = 0.0
        self.z = 0.0

    def acceleration(self, x, u):
        """The tracked acceleration ``a = C x + D u + d`` (design mode's dynamics)."""
        return float(self.C @ x + self.D @ np.asarray(u, float).reshape(-1) + self.d)

    def unsaturated(self, x):
        """``-Kx x - Kz z`` at the current integrator state."""
        return -(self.Kx @ x) - self.Kz[:, 0] * self.z

    def reset_bumpless(self, x, u_prev):
        """Set the integrator so that the next output at ``x`` equals ``u_prev``."""
        rhs = -np.asarray(u_prev, float).reshape(-1) - self.Kx @ x
        self.z = float(np.linalg.lstsq(self.Kz, rhs, rcond=None)[0][0])

    def control(self, x, saturate):
        """One sample: the (saturated) input at ``x``, then the integrator update.

        ``saturate`` maps an input to the admissible set.  When it clips, the
        integrator is recomputed so that the unsaturated law equals the applied
        input (back-calculation anti-windup).
        """
        x = np.asarray(x, float)
        u_raw = self.unsaturated(x)
        u = saturate(u_raw)
        if not np.allclose(u, u_raw, rtol=0.0, atol=0.0):
            self.reset_bumpless(x, u)
        self.z += self.Ts * (self.a_ref - self.acceleration(x, u))
        return u
