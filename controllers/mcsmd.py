"""Minimal control synthesis with modified demand (MCSmd).

Lim, Neild, Stoten, Drury & Taylor, "Adaptive control strategy for dynamic substructuring
tests", J. Eng. Mech. 133(8), 2007; the MCS algorithm is Stoten & Benchoubane, "Empirical
studies of an MRAC algorithm with minimal controller synthesis", Int. J. Control 51, 1990.

MCS drives the plant output ``y`` to follow a reference model ``y_m`` with adaptive gains::

    u = K y + K_R r'
    K   = alpha * integral(y_e y) dt + beta * y_e y
    K_R = alpha * integral(y_e r') dt + beta * y_e r'          (K_R(0) = kr0)
    y_e = y_m - y

Here the plant is treated as first order (its state is the measured displacement, the benchmark
plant's dominant pole is a 20.7 ms lag) and the reference model is the first-order lag
``tau_m y_m' = -y_m + r'``, discretised exactly.  The *modified demand* feeds the reference model
with ``r' = r + tau_m dr/dt`` (``r = x_d``, its derivative from the integrator or a backward
difference): the reference model's output then equals the demand itself, so MCS removes the
lag instead of reproducing it.  With ``kr0 = 1`` the controller starts as derivative feedforward
and the adaptive gains absorb what that leaves.  Single actuator.  ``needs_model = True``:
``rths benchmark vrths`` passes the identified nominal model, whose delay sets ``tau_m``;
constructed directly the model is optional.
"""

from __future__ import annotations

import math

from rths.controllers.base import Controller, register
from rths.controllers.delay import resolve_delay


@register
class MCSModifiedDemand(Controller):
    """Minimal control synthesis with modified demand (Lim et al. 2007).

    Parameters
    ----------
    dt : float
        Sample period (s).
    tau : float, optional
        Reference-model time constant ``tau_m`` (s); default from ``model`` or 24 ms.
    model : IdentifiedModel, optional
        Source of the delay estimate when ``tau`` is not given.
    alpha : float
        Integral adaptive weight, 1/(m^2 s) (default 1e6).  Benchmark case 1 (El Centro, 0.4):
        J2 = 5.7 % at 2e4 (the gains barely move), 3.4 % at 1e6, 3.1 % at 5e6, unstable at
        2e7.
    beta : float
        Proportional adaptive weight, 1/m^2 (default 0).
    kr0 : float
        Initial demand gain ``K_R`` (default 1).
    gain_limit : float
        ``|K|`` and ``|K_R - kr0|`` are clipped to this (default 2).
    """

    name = "mcsmd"
    description = "minimal control synthesis with modified demand, adaptive gains (Lim 2007)"
    needs_model = True
    uses_trial_derivatives = True

    def __init__(self, dt: float, tau: float | None = None, model=None, alpha: float = 1e6,
                 beta: float = 0.0, kr0: float = 1.0, gain_limit: float = 2.0) -> None:
        super().__init__(dt)
        self.tau_m = resolve_delay(tau, model, dt=self.dt)
        if not self.tau_m > 0:
            raise ValueError("tau must be > 0 for the MCS reference model")
        if not (alpha >= 0 and beta >= 0):
            raise ValueError(f"alpha and beta must be >= 0, got {alpha!r}, {beta!r}")
        self.alpha, self.beta, self.kr0 = float(alpha), float(beta), float(kr0)
        self.gain_limit = float(gain_limit)
        self.p = math.exp(-self.dt / self.tau_m)
        self.reset()

    def reset(self) -> None:
        self.ym = 0.0
        self.int_k = 0.0
        self.int_kr = 0.0
        self.K = 0.0
        self.KR = self.kr0
        self.r_prev = 0.0   # modified demand of the previous sample
        self.xd_prev = 0.0

    @staticmethod
    def _bounded(v, lim):
        """A gain kept in ``[-lim, lim]`` (the batched twin clips element-wise)."""
        return max(-lim, min(lim, v))

    def step(self, xd, xm, fm, vd=None, ad=None):
        if vd is None:
            vd = (xd - self.xd_prev) / self.dt
        self.xd_prev = xd
        # error of the sample that xm ends: reference-model output for that sample vs xm
        ye = self.ym - xm
        rp = self.r_prev
        a_dt = self.alpha * self.dt
        lim, bounded = self.gain_limit, self._bounded
        self.int_k = bounded(self.int_k + a_dt * ye * xm, lim)
        self.int_kr = bounded(self.int_kr + a_dt * ye * rp, lim)
        k = self.int_k + self.beta * ye * xm
        kr = self.int_kr + self.beta * ye * rp
        self.K = bounded(k, lim)
        self.KR = self.kr0 + bounded(kr, lim)
        r = xd + self.tau_m * vd
        self.ym = self.p * self.ym + (1.0 - self.p) * r
        self.r_prev = r
        return self.K * xm + self.KR * r
