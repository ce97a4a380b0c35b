"""The Newmark/HHT family and the operator-splitting schemes (alpha-OS, KR-alpha), implicit on r."""

from __future__ import annotations

import numpy as np

from rths.structures.integrators.base import Integrator, check_range, predictor_acceleration
from rths.structures.integrators.explicit import ChenRicles


# --------------------------------------------------------------------------------------------
# Newmark / HHT family (implicit, operator splitting on r)
# --------------------------------------------------------------------------------------------
class HHTAlpha(Integrator):
    """HHT-alpha (Hilber, Hughes & Taylor), implicit, with the measured force split::

        M a_{k+1} + (1+alpha)(C v_{k+1} + K x_{k+1} + r_{k+1})
                  - alpha (C v_k + K x_k + r_k) = (1+alpha) p_{k+1} - alpha p_k
        x_{k+1} = x_k + dt v_k + dt^2 ((1/2 - beta) a_k + beta a_{k+1})
        v_{k+1} = v_k + dt ((1 - gamma) a_k + gamma a_{k+1})
        beta = (1 - alpha)^2 / 4,  gamma = (1 - 2 alpha) / 2,  alpha in [-1/3, 0]

    with ``r_{k+1} ~ r_k + K_exp (x_{k+1} - x_k)``.  ``alpha = 0`` is the constant average
    acceleration method.  Implicit in displacement; one constant matrix solve per step.

    References
    ----------
    Hilber, Hughes & Taylor (1977), Improved numerical dissipation for time integration
    algorithms in structural dynamics, EESD 5:283-292.
    """

    name = "hht-alpha"
    explicit = False
    order = 2
    reference = "Hilber, Hughes & Taylor (1977) EESD 5:283-292"
    stability = "unconditional (linear) for alpha in [-1/3, 0]"
    numerical_damping = "high-frequency dissipation; rho_inf = (1 + alpha)/(1 - alpha)"
    params = {"alpha": -0.05}

    def _check_params(self) -> None:
        check_range("alpha", self.alpha, -1.0 / 3.0, 0.0)
        self.beta = 0.25 * (1.0 - self.alpha) ** 2
        self.gamma = 0.5 - self.alpha

    def _prepare(self) -> None:
        dt, al, be, ga = self.dt, self.alpha, self.beta, self.gamma
        Meff = self.M + (1 + al) * (ga * dt * self.C + be * dt**2 * (self.K + self.K_exp))
        self._Meff_inv = np.linalg.inv(Meff)

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt, al, be, ga = self.dt, self.alpha, self.beta, self.gamma
        C, K = self.C, self.K
        xt = x + dt * v + dt**2 * (0.5 - be) * a
        vt = v + dt * (1 - ga) * a
        rhs = ((1 + al) * p_next - al * p
               - (1 + al) * (C @ vt + K @ xt + r + self.K_exp @ (xt - x))
               + al * (C @ v + K @ x + r))
        a1 = self._Meff_inv @ rhs
        return xt + be * dt**2 * a1, vt + ga * dt * a1, a1, []


class Newmark(HHTAlpha):
    """Newmark-beta method, general ``beta`` and ``gamma``, with the measured force split.

        M a_{k+1} + C v_{k+1} + K x_{k+1} + r_{k+1} = p_{k+1},
        r_{k+1} ~ r_k + K_exp (x_{k+1} - x_k)
        x_{k+1} = x_k + dt v_k + dt^2 ((1/2 - beta) a_k + beta a_{k+1})
        v_{k+1} = v_k + dt ((1 - gamma) a_k + gamma a_{k+1})

    Implicit in displacement for ``beta > 0``.  Second order only for ``gamma = 1/2``.
    Unconditionally stable for ``2 beta >= gamma >= 1/2``; otherwise stable for
    ``omega dt <= 1/sqrt(gamma/2 - beta)``.  ``gamma > 1/2`` adds numerical damping.

    References
    ----------
    Newmark, N. M. (1959), A method of computation for structural dynamics,
    J. Eng. Mech. Div. 85(EM3):67-94.
    """

    name = "newmark"
    explicit = False
    order = 2
    reference = "Newmark (1959) J. Eng. Mech. Div. 85(EM3):67-94"
    stability = ("unconditional for 2 beta >= gamma >= 1/2; else omega*dt <= "
                 "1/sqrt(gamma/2 - beta)")
    numerical_damping = "none for gamma = 1/2; dissipative for gamma > 1/2 (first order)"
    params = {"beta": 0.25, "gamma": 0.5}

    def _check_params(self) -> None:
        check_range("beta", self.beta, 0.0, 1.0)
        check_range("gamma", self.gamma, 0.5, 1.5)
        self.alpha = 0.0
        self.explicit = self.beta == 0.0  # type: ignore[misc]
        self.order = 2 if self.gamma == 0.5 else 1  # type: ignore[misc]

    def __repr__(self) -> str:
        return (f"Newmark(ndof={self.ndof}, dt={self.dt:g}, beta={self.beta:g}, "
                f"gamma={self.gamma:g})")


class ConstantAverageAcceleration(Newmark):
    """Constant average acceleration method (CAAM): Newmark with beta = 1/4, gamma = 1/2.

    Implicit in displacement, unconditionally stable, no numerical damping,
    ``omega_bar dt = 2 arctan(omega dt / 2)``.  The measured force is split as in
    :class:`Newmark`.

    References
    ----------
    Newmark (1959), J. Eng. Mech. Div. 85(EM3):67-94; Hilber & Hughes (1978).
    """

    name = "caam"
    explicit = False
    order = 2
    reference = "Newmark (1959) trapezoidal rule beta = 1/4, gamma = 1/2"
    stability = "unconditional"
    numerical_damping = "none: omega_bar*dt = 2 arctan(omega*dt/2)"
    params = {}

    def _check_params(self) -> None:
        self.beta, self.gamma, self.alpha = 0.25, 0.5, 0.0

    def __repr__(self) -> str:
        return f"ConstantAverageAcceleration(ndof={self.ndof}, dt={self.dt:g})"


class AlphaOS(Integrator):
    """alpha-OS: HHT-alpha with operator splitting (predictor-corrector, explicit target).

    Predictor (the displacement sent to the actuator, explicit)::

        x~_{k+1} = x_k + dt v_k + dt^2 (1/2 - beta) a_k,   v~_{k+1} = v_k + dt (1 - gamma) a_k

    after which r~_{k+1} is measured at x~_{k+1}; corrector (one constant solve)::

        [M + (1+alpha)(gamma dt C + beta dt^2 K_I)] a_{k+1} = (1+alpha) p_{k+1} - alpha p_k
            - (1+alpha)(C v~_{k+1} + K x~_{k+1} + r~_{k+1}) + alpha (C v_k + R_k)
        x_{k+1} = x~_{k+1} + beta dt^2 a_{k+1},   v_{k+1} = v~_{k+1} + gamma dt a_{k+1}

    with ``K_I = K + K_exp`` and the corrected total restoring force
    ``R_k = K x_k + r~_k + K_exp (x_k - x~_k)``; ``beta, gamma`` as in HHT.  The returned
    target and the trial ``x`` are the predictor ``x~_{k+1}``; the trial velocity is
    ``v~_{k+1} + gamma dt a_{k+1}`` with the corrector's acceleration estimated from the force
    predicted at the target (``a``); ``r`` passed to ``step`` is the force measured at the last
    returned target.  On linear numerical systems identical to HHT-alpha.
    This is the OpenFresco / UI-SimCor baseline.  The predictor carries
    ``dt^2 (1/2 - beta) a_k``: a structure started displaced in a mode it cannot resolve
    (``omega dt >> 1``) gets a first target of order ``(omega dt)^2`` times that displacement;
    start from rest or from static equilibrium.

    References
    ----------
    Nakashima, Ishii, Kamagata, Tsutsumi & Ando (1990), Feasibility of pseudo dynamic test
    using substructuring techniques, Proc. 4th U.S. NCEE; Combescure & Pegon (1997),
    alpha-Operator splitting time integration technique for pseudodynamic testing, Soil Dyn.
    Earthq. Eng. 16:427-443.
    """

    name = "alpha-os"
    explicit = True
    order = 2
    reference = ("Nakashima et al. (1990) Proc. 4th U.S. NCEE; Combescure & Pegon (1997) "
                 "Soil Dyn. Earthq. Eng. 16:427-443")
    stability = "unconditional for linear and softening experimental substructures (K_I >= K_t)"
    numerical_damping = "as HHT: rho_inf = (1 + alpha)/(1 - alpha)"
    params = {"alpha": -0.05}
    n_extra = 1  # h_{k-1} = alpha (C v_{k-1} + R_{k-1} - p_{k-1})
    special_first = True

    # alpha's range, beta, gamma and the corrector's effective mass are HHT-alpha's
    _check_params = HHTAlpha._check_params
    _prepare = HHTAlpha._prepare

    def _initial_extra(self, x0, v0, a0, p0, r0):
        return [self.alpha * (self.C @ v0 + self.K @ x0 + r0 - p0)]

    def _correct(self, xt, vt, p, h_prev, r):
        rhs = (1 + self.alpha) * (p - self.C @ vt - self.K @ xt - r) + h_prev
        return self._Meff_inv @ rhs

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt, be, ga = self.dt, self.beta, self.gamma
        h_prev = extra[0]
        if first:  # the state at t_0 is exact: plain equilibrium
            a_k = self._Minv @ (p - self.C @ v - self.K @ x - r)
            x_k, v_k = x, v
        else:
            vt = v - ga * dt * a  # the trial velocity carries gamma dt a_est; take it back out
            a_k = self._correct(x, vt, p, h_prev, r)
            x_k, v_k = x + be * dt**2 * a_k, vt + ga * dt * a_k
        R_k = self.K @ x_k + r + self.K_exp @ (x_k - x)
        h_k = self.alpha * (self.C @ v_k + R_k - p)
        x1 = x_k + dt * v_k + dt**2 * (0.5 - be) * a_k
        v1 = v_k + dt * (1 - ga) * a_k
        # trial acceleration: the corrector with the force predicted at x1
        a1 = self._correct(x1, v1, p_next, h_k, r + self.K_exp @ (x1 - x))
        return x1, v1 + ga * dt * a1, a1, [h_k]


class KRAlpha(Integrator):
    """KR-alpha: explicit, unconditionally stable, with controllable numerical dissipation.

        M ((I - A3) a_{k+1} + A3 a_k) + C v_{k+1-af} + K x_{k+1-af} + r_{k+1-af} = p_{k+1-af}
        x_{k+1} = x_k + dt v_k + dt^2 A2 a_k,   v_{k+1} = v_k + dt A1 a_k
        A1 = D^-1 M,  A2 = (1/2 + gamma) A1,  A3 = D^-1 (am M + af (gamma dt C + beta dt^2 K0))
        D = M + gamma dt C + beta dt^2 K0,  ( )_{k+1-af} = (1 - af)( )_{k+1} + af ( )_k
        am = (2 rho_inf - 1)/(rho_inf + 1),  af = rho_inf/(rho_inf + 1),
        gamma = 1/2 - am + af,  beta = (1 - am + af)^2 / 4

    with ``C0 = C``, ``K0 = K + K_exp``.  Explicit in displacement and velocity; the
    measured ``r_{k+1}`` closes equilibrium at the start of the next step.

    Start-up and reported velocity: as for CR (see :class:`ChenRicles`), the algorithm's
    ``v_k`` behaves as the Newmark predictor ``v(t_k) - gamma dt a(t_k)``; rths starts it with
    ``v_0 - gamma dt A1 a_0`` (second order, no high-frequency overshoot; the published start
    when ``a_0 = 0``) and reports ``v_k + gamma dt a_k`` with ``a_k`` from equilibrium with it.

    References
    ----------
    Kolay, C. & Ricles, J. M. (2014), Development of a family of unconditionally stable
    explicit direct integration algorithms with controllable numerical energy dissipation,
    EESD 43:1361-1380.
    """

    name = "kr-alpha"
    explicit = True
    order = 2
    reference = "Kolay & Ricles (2014) EESD 43:1361-1380"
    stability = "unconditional for linear and softening systems"
    numerical_damping = "controllable: spectral radius at infinity = rho_inf"
    params = {"rho_inf": 1.0}
    n_extra = 1  # g_k = af (p_k - C v_k - K x_k - r_k) - M A3 a_k (the t_k part of the balance)

    def _check_params(self) -> None:
        rho = check_range("rho_inf", self.rho_inf, 0.0, 1.0)
        self.alpha_m = (2 * rho - 1) / (rho + 1)
        self.alpha_f = rho / (rho + 1)
        self.gamma = 0.5 - self.alpha_m + self.alpha_f
        self.beta = 0.25 * (1 - self.alpha_m + self.alpha_f) ** 2

    def _prepare(self) -> None:
        dt, M, C = self.dt, self.M, self.C
        sk = self.gamma * dt * C + self.beta * dt**2 * (self.K + self.K_exp)
        D = M + sk
        self._A1 = self._A = np.linalg.solve(D, M)
        self._A2 = (0.5 + self.gamma) * self._A1
        self._A3 = np.linalg.solve(D, self.alpha_m * M + self.alpha_f * sk)
        self._Mhat_inv = np.linalg.inv(M @ (np.eye(self.ndof) - self._A3))
        self._MA3 = M @ self._A3
        self._Gc = np.linalg.inv(M + self.gamma * dt * C)
        self._gamma = self.gamma

    _initial_velocity = ChenRicles._initial_velocity
    v = ChenRicles.v

    def _old_part(self, x, v, a, p, r):
        """The t_k terms of the balance at t_{k+1-af}."""
        return self.alpha_f * (p - self.C @ v - self.K @ x - r) - self._MA3 @ a

    def _initial_extra(self, x0, v0, a0, p0, r0):
        return [self._old_part(x0, v0, a0, p0, r0)]

    def _close(self, x, v, p, r, g_prev):
        w = 1.0 - self.alpha_f
        return self._Mhat_inv @ (w * (p - self.C @ v - self.K @ x - r) + g_prev)

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        dt = self.dt
        a_k = self._close(x, v, p, r, extra[0])
        g_k = self._old_part(x, v, a_k, p, r)
        x1 = x + dt * v + dt**2 * (self._A2 @ a_k)
        v1 = v + dt * (self._A1 @ a_k)
        a1 = predictor_acceleration(self, self._Gc, x1, v1, p_next, x, r)
        return x1, v1, a1, [g_k]
