"""Schemes of the first-order form: classical Runge-Kutta 4 and Tustin (bilinear)."""

from __future__ import annotations

import numpy as np

from rths.structures.integrators.base import Array, Integrator


# --------------------------------------------------------------------------------------------
# first-order form
# --------------------------------------------------------------------------------------------
class _FirstOrder(Integrator):
    """Schemes on ``z = [x; v]``, ``z' = A z + b(t)``, ``A = [[0, I], [-M^-1 K_t, -M^-1 C]]``.

    ``K_t = K + K_exp`` and ``b(t) = [0; M^-1 (p(t) - r_k + K_exp x_k)]``: the measured force
    is held over the step, corrected by ``K_exp`` (operator splitting).
    """

    explicit = False

    def _prepare(self) -> None:
        n = self.ndof
        Z, I = np.zeros((n, n)), np.eye(n)
        self._A = np.block([[Z, I], [-self._Minv @ (self.K + self.K_exp), -self._Minv @ self.C]])

    def _b(self, p_t: Array, x: Array, r: Array) -> Array:
        return np.concatenate([np.zeros(self.ndof), self._Minv @ (p_t - r + self.K_exp @ x)])

    def _finish(self, z1, x, p_next, r):
        n = self.ndof
        x1, v1 = z1[:n], z1[n:]
        return x1, v1, self._trial_accel(x1, v1, p_next, x, r), []


class RungeKutta4(_FirstOrder):
    """Classic fourth-order Runge-Kutta on the first-order form.

    Stages at t_k, t_k + dt/2 (twice) and t_{k+1}; the load is interpolated linearly between
    p_k and p_{k+1}; the measured force is held (``r_k + K_exp (x - x_k)``).  Implicit in the
    sense of the splitting (cannot use ``r_{k+1}``).  Fourth order for free vibration and for
    loads linear within a step; a sampled curved load, interpolated linearly, limits the forced
    response to second order.  This is the benchmark package's integrator (fixed-step RK4).

    References
    ----------
    Kutta (1901); Butcher, Numerical Methods for Ordinary Differential Equations (2016), 23;
    Silva et al. (2020), MSSP 134:106331 (benchmark: RK4 at 4096 Hz).
    """

    name = "rk4"
    order = 4
    reference = "Kutta (1901); Silva et al. (2020) MSSP 134:106331 (benchmark RK4 at 4096 Hz)"
    stability = "conditional: |R(lambda dt)| <= 1, omega*dt <= 2 sqrt(2) on the imaginary axis"
    numerical_damping = "small: |R(i Omega)|^2 = 1 - Omega^6/72 + Omega^8/576"

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt, A = self.dt, self._A
        z = np.concatenate([x, v])
        b0, bh, b1 = (self._b(q, x, r) for q in (p, 0.5 * (p + p_next), p_next))
        k1 = A @ z + b0
        k2 = A @ (z + 0.5 * dt * k1) + bh
        k3 = A @ (z + 0.5 * dt * k2) + bh
        k4 = A @ (z + dt * k3) + b1
        z1 = z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return self._finish(z1, x, p_next, r)


class Tustin(_FirstOrder):
    """Tustin (bilinear) discrete state space of the first-order form.

        z_{k+1} = (I - dt/2 A)^-1 [(I + dt/2 A) z_k + dt/2 (b_k + b_{k+1})]

    the trapezoidal rule, i.e. the bilinear map ``s = (2/dt)(z - 1)/(z + 1)``.  On linear
    systems its displacements are those of the constant average acceleration method.

    References
    ----------
    Tustin, A. (1947), J. IEE 94(IIA):130-146; Franklin, Powell & Workman, Digital Control of
    Dynamic Systems (1998), 6.3.
    """

    name = "tustin"
    order = 2
    reference = "Tustin (1947) J. IEE 94(IIA):130-146 (bilinear transform)"
    stability = "unconditional (A-stable)"
    numerical_damping = "none: omega_bar*dt = 2 arctan(omega*dt/2)"

    def _prepare(self) -> None:
        super()._prepare()
        h = 0.5 * self.dt
        I = np.eye(2 * self.ndof)
        self._L = np.linalg.inv(I - h * self._A)
        self._R = I + h * self._A

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        z = np.concatenate([x, v])
        b = self._b(p, x, r) + self._b(p_next, x, r)
        z1 = self._L @ (self._R @ z + 0.5 * self.dt * b)
        return self._finish(z1, x, p_next, r)
