"""Explicit schemes: central difference (and its RST form), explicit Newmark, Chang, Chen-Ricles."""

from __future__ import annotations

import numpy as np

from rths.structures.integrators.base import Array, Integrator, predictor_acceleration


# --------------------------------------------------------------------------------------------
# explicit schemes
# --------------------------------------------------------------------------------------------
class CentralDifference(Integrator):
    """Central difference method (CDM), two-step displacement form.

    ``M (x_{k+1} - 2x_k + x_{k-1})/dt^2 + C (x_{k+1} - x_{k-1})/(2 dt) + K x_k + r_k = p_k``,
    started with ``x_{-1} = x_0 - dt v_0 + dt^2 a_0 / 2``.  Explicit in displacement (the
    matrix ``M/dt^2 + C/(2dt)`` is constant); the velocity at t_k is central, hence only known
    one step later.  The trial velocity at t_{k+1} is the backward difference
    ``(3x_{k+1} - 4x_k + x_{k-1})/(2dt)``.  On linear systems identical to Newmark explicit.

    References
    ----------
    Newmark (1959); Hilber & Hughes (1978), EESD 6:99-117 (spectral analysis);
    the pseudodynamic-test standard, e.g. Shing & Mahin (1984).
    """

    name = "cdm"
    explicit = True
    order = 2
    reference = "Central difference method; Newmark (1959); Hilber & Hughes (1978) EESD 6:99-117"
    stability = "conditional: omega_max*dt <= 2 (undamped)"
    numerical_damping = "none: omega_bar*dt = 2 arcsin(omega*dt/2), no amplitude decay"
    n_extra = 1  # x_{k-1}

    def _prepare(self) -> None:
        dt, M, C = self.dt, self.M, self.C
        self._G = np.linalg.inv(M / dt**2 + C / (2 * dt))

    def _initial_extra(self, x0, v0, a0, p0, r0):
        return [x0 - self.dt * v0 + 0.5 * self.dt**2 * a0]

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt, M, C, K = self.dt, self.M, self.C, self.K
        x_prev = extra[0]
        x1 = self._G @ (p - r - (K - 2 * M / dt**2) @ x - (M / dt**2 - C / (2 * dt)) @ x_prev)
        v1 = (3 * x1 - 4 * x + x_prev) / (2 * dt)
        a1 = self._trial_accel(x1, v1, p_next, x, r)
        return x1, v1, a1, [x]


class CentralDifferenceRST(Integrator):
    """CDM for real-time substructure testing: leapfrog form with an explicit target velocity.

    Real-time tests need the target *velocity* as well as the displacement (the specimen's
    force depends on it), which the standard CDM does not give explicitly (Wu, Bao, Ou & Tian
    2005; Nakashima, Kato & Takaoka 1992 drive the actuator with CDM in real time).  The
    half-step (leapfrog) form used here, with the velocity in the damping force taken from the
    last explicit estimate:

        v_k      = v_{k-1/2} + dt/2 a_{k-1}                       (explicit velocity at t_k)
        a_k      = M^-1 (p_k - C v_k - K x_k - r_k)
        v_{k+1/2} = v_{k-1/2} + dt a_k
        x_{k+1}  = x_k + dt v_{k+1/2}

    The target velocity sent with ``x_{k+1}`` is ``v_{k+1} = v_{k+1/2} + dt/2 a_k``.  Undamped
    it is exactly CDM; with damping the explicit velocity makes it fully explicit (no matrix
    solve) at the price of a lower stability limit (omega dt = 1.81 at 5 % damping, 1.35 at
    20 %; spectral radius of the amplification matrix).  Note: the papers' own equations
    could not be retrieved while writing this; this is the documented fallback form.

    References
    ----------
    Nakashima, Kato & Takaoka (1992), Development of real-time pseudo dynamic testing,
    EESD 21:79-92; Wu, Bao, Ou & Tian (2005), Stability and accuracy
    analysis of the central difference method for real-time substructure testing,
    EESD 34:705-718.
    """

    name = "cdm-rst"
    explicit = True
    order = 2
    reference = ("Nakashima, Kato & Takaoka (1992) EESD 21:79-92; "
                 "Wu, Bao, Ou & Tian (2005) EESD 34:705-718 (leapfrog form, explicit velocity)")
    stability = "conditional: omega*dt <= 2 undamped; 1.81 at 5 % damping, 1.35 at 20 %"
    numerical_damping = "none undamped (as CDM); damping term explicit"
    n_extra = 1  # a_{k-1} (closed)

    def _initial_extra(self, x0, v0, a0, p0, r0):
        return [a0]

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt = self.dt
        a_prev = extra[0]
        a_k = self._Minv @ (p - self.C @ v - self.K @ x - r)
        v_half = v - 0.5 * dt * a_prev + dt * a_k
        x1 = x + dt * v_half
        v1 = v_half + 0.5 * dt * a_k
        a1 = self._trial_accel(x1, v1, p_next, x, r)
        return x1, v1, a1, [a_k]


class NewmarkExplicit(Integrator):
    """Newmark explicit (beta = 0, gamma = 1/2), the classic pseudodynamic scheme.

        a_k     = (M + dt/2 C)^-1 (p_k - r_k - K x_k - C (v_{k-1} + dt/2 a_{k-1}))
        v_k     = v_{k-1} + dt/2 (a_{k-1} + a_k)
        x_{k+1} = x_k + dt v_k + dt^2/2 a_k

    Explicit in displacement, implicit in velocity through the (constant) ``M + dt/2 C``.
    Algebraically the central difference method on linear systems.

    References
    ----------
    Newmark (1959), J. Eng. Mech. Div. 85(EM3):67-94; Shing & Mahin (1984).
    """

    name = "newmark-explicit"
    explicit = True
    order = 2
    reference = "Newmark (1959) J. Eng. Mech. Div. 85(EM3):67-94, beta = 0, gamma = 1/2"
    stability = "conditional: omega_max*dt <= 2 (undamped)"
    numerical_damping = "none: omega_bar*dt = 2 arcsin(omega*dt/2)"

    def _prepare(self) -> None:
        self._Gm = np.linalg.inv(self.M + 0.5 * self.dt * self.C)

    def _close(self, x, vt, p, r):
        return self._Gm @ (p - r - self.K @ x - self.C @ vt)

    def _positions(self, x, v_k, a_k):
        return x + self.dt * v_k + 0.5 * self.dt**2 * a_k

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        h = 0.5 * self.dt
        vt = v - h * a                       # v_{k-1} + dt/2 a_{k-1}
        a_k = self._close(x, vt, p, r)
        v_k = vt + h * a_k
        x1 = self._positions(x, v_k, a_k)
        vt1 = v_k + h * a_k
        a1 = self._Gm @ (p_next - r - self.K_exp @ (x1 - x) - self.K @ x1 - self.C @ vt1)
        return x1, vt1 + h * a1, a1, []


class Chang(NewmarkExplicit):
    """Chang's explicit unconditionally stable pseudodynamic algorithm.

        x_{k+1} = x_k + B1 dt v_k + B2 dt^2 a_k
        v_{k+1} = v_k + dt/2 (a_k + a_{k+1})
        B1 = D^-1 (M + dt/2 C0),  B2 = D^-1 M / 2,  D = M + dt/2 C0 + dt^2/4 K0

    with the initial ``C0 = C`` and ``K0 = K + K_exp``.  Explicit in displacement, implicit in
    velocity (constant ``M + dt/2 C``).  On linear systems its characteristic equation is the
    constant average acceleration method's.

    References
    ----------
    Chang, S.-Y. (2002), Explicit pseudodynamic algorithm with unconditional stability,
    J. Eng. Mech. 128(9):935-947.
    """

    name = "chang"
    explicit = True
    order = 2
    reference = "Chang (2002) J. Eng. Mech. 128(9):935-947"
    stability = "unconditional for linear and softening systems (K0 >= tangent)"
    numerical_damping = "none on linear systems: omega_bar*dt = 2 arctan(omega*dt/2)"

    def _prepare(self) -> None:
        super()._prepare()
        dt, M, C0 = self.dt, self.M, self.C
        D = M + 0.5 * dt * C0 + 0.25 * dt**2 * (self.K + self.K_exp)
        self._B1 = np.linalg.solve(D, M + 0.5 * dt * C0)
        self._B2 = np.linalg.solve(D, 0.5 * M)

    def _positions(self, x, v_k, a_k):
        return x + self.dt * (self._B1 @ v_k) + self.dt**2 * (self._B2 @ a_k)


class ChenRicles(Integrator):
    """CR integration algorithm (Chen & Ricles), explicit in displacement and velocity.

        v_{k+1} = v_k + dt A1 a_k
        x_{k+1} = x_k + dt v_k + dt^2 A2 a_k
        M a_{k+1} = p_{k+1} - C v_{k+1} - K x_{k+1} - r_{k+1}
        A1 = A2 = (4M + 2 dt C0 + dt^2 K0)^-1 4M

    with the initial ``C0 = C``, ``K0 = K + K_exp``.  Designed with discrete control theory to
    place the poles of the constant average acceleration method.

    Start-up and reported velocity (found by this project's convergence tests): the
    algorithm's ``v_k`` behaves as the Newmark predictor ``v(t_k) - dt/2 a(t_k)``.  Started
    with the true ``v_0`` and a nonzero ``a_0`` the response carries a global O(dt) error (the
    order-2 claim rests on the characteristic equation, which is unaffected), and unresolved
    modes overshoot by about ``omega dt / 2`` in a free vibration.  rths starts it with
    ``v_0 - dt/2 A1 a_0``: second order, and no overshoot at any ``omega dt`` (``A1`` filters
    the correction out of unresolved modes).  From rest (``a_0 = 0``, the RTHS case) this is
    the published start.  The trial velocity reported is ``v_k + dt/2 a_k``, with ``a_k``
    from equilibrium with it (not the algorithmic acceleration); both second order.

    References
    ----------
    Chen, C. & Ricles, J. M. (2008), Development of direct integration algorithms for
    structural dynamics using discrete control theory, J. Eng. Mech. 134(8):676-683.
    """

    name = "cr"
    explicit = True
    order = 2
    reference = "Chen & Ricles (2008) J. Eng. Mech. 134(8):676-683"
    stability = "unconditional for linear and softening systems"
    numerical_damping = "none on linear systems: omega_bar*dt = 2 arctan(omega*dt/2)"

    def _prepare(self) -> None:
        dt, M = self.dt, self.M
        D = 4 * M + 2 * dt * self.C + dt**2 * (self.K + self.K_exp)
        self._A = np.linalg.solve(D, 4 * M)
        self._Gc = np.linalg.inv(M + 0.5 * dt * self.C)
        self._gamma = 0.5

    def _initial_velocity(self, v0, a0):
        return v0 - self._gamma * self.dt * (self._A @ a0)

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt = self.dt
        a_k = self._Minv @ (p - self.C @ v - self.K @ x - r)
        Aa = self._A @ a_k
        x1 = x + dt * v + dt**2 * Aa
        v1 = v + dt * Aa
        a1 = predictor_acceleration(self, self._Gc, x1, v1, p_next, x, r)
        return x1, v1, a1, []

    @property
    def v(self) -> Array:
        """Trial velocity: the algorithm's (predictor-like) velocity plus gamma dt a."""
        if self.k == 0:
            return self._v0.copy()
        n = self.ndof
        return self._s[n:2 * n] + (self._gamma * self.dt) * self._s[2 * n:3 * n]
