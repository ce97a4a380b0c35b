"""Inverse compensation of a discrete first-order actuator model, fixed and adaptive.

* ``cr-inverse``: Chen & Ricles, "Analysis of actuator delay compensation methods for
  real-time testing", Engineering Structures 31, 2009.  The actuator is modelled as reaching a
  command in ``alpha`` steps, ``x_m,i = x_m,i-1 + (x_c,i - x_m,i-1)/alpha``, i.e.
  ``G_a(z) = z / (alpha z - (alpha - 1))``; the compensator is its inverse,
  ``G_c(z) = (alpha z - (alpha - 1))/z``: ``x_c,i = alpha x_d,i - (alpha - 1) x_d,i-1``.
* ``adaptive-inverse``: Chen & Ricles, "Tracking error-based servohydraulic actuator adaptive
  compensation for real-time hybrid simulation", J. Struct. Eng. 136(4), 2010: ``alpha`` is
  adapted by a PI law on the tracking indicator of Mercan & Ricles ("Stability and accuracy
  analysis of outer loop dynamics in real-time pseudodynamic testing of SDOF systems", EESD
  36, 2007).

Note on the form often quoted for Chen & Ricles (2009): it writes the inverse as
``x_c,i = alpha x_d,i - (alpha - 1) x_m,i-1``, with the *measured* displacement.  That is not
the inverse of ``G_a``; it is a proportional feedback ``x_d + (alpha - 1)(x_d - x_m)`` with gain
``alpha - 1 ~ 95`` around a plant with ~24 ms of delay, and it makes the benchmark loop
unstable (``tests/controllers/test_inverse.py`` computes the closed-loop poles).  This module
follows the model inverse, on the desired displacement.
"""

from __future__ import annotations

from rths.controllers.base import Controller, register
from rths.controllers.delay import resolve_delay


def _alpha(alpha, tau, model, dt: float) -> float:
    if alpha is None:
        alpha = resolve_delay(tau, model, dt=dt) / dt
    alpha = float(alpha)
    if not alpha >= 1.0:
        raise ValueError(f"alpha must be >= 1 (tau >= dt), got {alpha!r}")
    return alpha


@register
class ChenRiclesInverse(Controller):
    """Inverse compensation ``x_c,i = alpha x_d,i - (alpha - 1) x_d,i-1`` (Chen & Ricles 2009).

    Parameters
    ----------
    dt : float
        Sample period (s).
    tau : float, optional
        Actuator delay (s); ``alpha = tau / dt``.  Default from ``model`` or 24 ms.
    model : IdentifiedModel, optional
        Source of the delay estimate when ``tau`` is not given.
    alpha : float, optional
        The compensation parameter directly (overrides ``tau``).
    """

    name = "cr-inverse"
    description = "inverse of the discrete first-order delay model, alpha = tau/dt (Chen & Ricles 2009)"
    needs_model = True

    def __init__(self, dt: float, tau: float | None = None, model=None, alpha: float | None = None) -> None:
        super().__init__(dt)
        self.alpha = _alpha(alpha, tau, model, self.dt)
        self.prev = 0.0

    def reset(self) -> None:
        self.prev = 0.0

    def step(self, xd, xm, fm, vd=None, ad=None):
        a = self.alpha
        u = a * xd - (a - 1.0) * self.prev
        self.prev = xd
        return u


class TrackingIndicator:
    """Tracking indicator of Mercan & Ricles (2007): the area enclosed in the x_d-x_m plane.

    ``A_i = A_{i-1} + (x_d,i + x_d,i-1)(x_m,i - x_m,i-1)/2``,
    ``TA_i = TA_{i-1} + (x_m,i + x_m,i-1)(x_d,i - x_d,i-1)/2``, ``TI_i = (A_i - TA_i)/2``.
    ``TI`` grows when the measured displacement lags the desired one and falls when it leads:
    over one cycle of ``x_d = X sin(w t)``, ``x_m = X sin(w t - phi)`` it grows by
    ``pi X^2 sin(phi)`` (the trapezoidal sums integrate ``(x_d dx_m - x_m dx_d)/2``).
    """

    __slots__ = ("A", "TA", "xd", "xm")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.A = self.TA = 0.0
        self.xd = self.xm = 0.0

    def update(self, xd: float, xm: float) -> float:
        self.A += (xd + self.xd) * (xm - self.xm) * 0.5
        self.TA += (xm + self.xm) * (xd - self.xd) * 0.5
        self.xd, self.xm = xd, xm
        return 0.5 * (self.A - self.TA)


@register
class AdaptiveInverse(Controller):
    """Inverse compensation with ``alpha`` adapted from the tracking indicator (Chen & Ricles 2010).

    ``alpha_i = alpha_0 + kp TI_i + ki sum(TI) dt``, clipped to ``[1, alpha_max]``, and
    ``x_c,i = alpha_i x_d,i - (alpha_i - 1) x_d,i-1``.  The indicator pairs each measurement
    with the target of the sample it ends (the rths loop measures one sample late).
    ``needs_model = True``: ``rths benchmark vrths`` passes the identified nominal model, whose
    delay sets ``alpha_0``; constructed directly the model is optional.

    Parameters
    ----------
    dt : float
        Sample period (s).
    tau : float, optional
        Initial delay estimate (s); ``alpha_0 = tau/dt``.  Default from ``model`` or 24 ms.
    model : IdentifiedModel, optional
        Source of the delay estimate when ``tau`` is not given.
    kp : float
        Gain on the indicator, 1/m^2 (default 1e6: for millimetre motion at a few hertz a lag
        of 1 ms moves ``alpha`` by about 4 samples per second).
    ki : float
        Gain on the indicator's time integral, 1/(m^2 s) (default 0).
    alpha_max : float, optional
        Upper bound on ``alpha`` (default 3 alpha_0).
    """

    name = "adaptive-inverse"
    description = "inverse compensation with alpha adapted by the tracking indicator (Chen & Ricles 2010)"
    needs_model = True

    def __init__(self, dt: float, tau: float | None = None, model=None, kp: float = 1e6,
                 ki: float = 0.0, alpha_max: float | None = None) -> None:
        super().__init__(dt)
        self.alpha0 = _alpha(None, tau, model, self.dt)
        self.kp, self.ki = float(kp), float(ki)
        self.alpha_max = 3.0 * self.alpha0 if alpha_max is None else float(alpha_max)
        if not self.alpha_max >= self.alpha0:
            raise ValueError(f"alpha_max must be >= alpha_0 = {self.alpha0}, got {alpha_max!r}")
        self.ti = TrackingIndicator()
        self.reset()

    def reset(self) -> None:
        self.ti.reset()
        self.int_ti = 0.0
        self.alpha = self.alpha0
        self.prev = 0.0

    def step(self, xd, xm, fm, vd=None, ad=None):
        ti = self.ti.update(self.prev, xm)
        self.int_ti += ti * self.dt
        a = self.alpha0 + self.kp * ti + self.ki * self.int_ti
        a = 1.0 if a < 1.0 else (self.alpha_max if a > self.alpha_max else a)
        self.alpha = a
        u = a * xd - (a - 1.0) * self.prev
        self.prev = xd
        return u
