"""Delay compensation by extrapolating the desired displacement ahead by the actuator delay.

* ``poly-extrapolation``: Lagrange polynomial through equally spaced past targets (Horiuchi,
  Inoue, Konno & Namita, "Real-time hybrid experimental system with actuator delay
  compensation and its application to a piping system with energy absorber", EESD 1999 /
  WCEE 1996), any order.
* ``linear-acceleration``: Taylor prediction with a linearly varying acceleration (Horiuchi &
  Konno, "A new method for compensating actuator delay in real-time hybrid experiments", Phil.
  Trans. R. Soc. A 359, 2001).
* ``ls-extrapolation``: least-squares polynomial fitted to a window of past targets, optionally
  with the forward-prediction time adapted online (Wallace, Wagg & Neild, "An adaptive
  polynomial based forward prediction algorithm for multi-actuator real-time dynamic
  substructuring", Proc. R. Soc. A 461, 2005).

Timing in the rths loop: ``step(xd, ...)`` gets the target for the end of the current sample and
the measurement from the end of the previous one; the command is held for one sample.  The delay
to compensate is therefore the plant's equivalent delay plus the hold's half sample
(:func:`~rths.controllers.delay.model_loop_delay`).  All three declare ``needs_model = True``:
``rths benchmark vrths`` hands them the identified model the other controllers of a comparison
are designed from, and they take its delay; built directly without ``tau`` or ``model`` they
fall back on :data:`~rths.controllers.delay.BENCHMARK_DELAY_S`.
"""

from __future__ import annotations

from rths.controllers.base import Controller, register
from rths.controllers.delay import (
    AdaptiveHorizon,
    History,
    lagrange_extrapolation,
    least_squares_basis,
    node_spacing,
    positive_int,
    resolve_delay,
)


def _lowpass(cutoff_hz, dt: float):
    """2nd-order Butterworth low-pass (or None), used to band-limit a prediction's correction."""
    if cutoff_hz is None:
        return None
    from rths.controllers.adaptive import butterworth

    return butterworth(2, cutoff_hz, dt)


@register
class PolynomialExtrapolation(Controller):
    """Lagrange polynomial extrapolation of the target over the delay (Horiuchi et al. 1996).

    ``u_k = sum_{j=0}^{n} c_j x_d(k - j s)``, ``c_j = prod_{m != j} (b + m)/(m - j)`` with
    ``b = tau / (s dt)`` (Horiuchi et al. 1996 give ``n = 3``); exact on polynomials of degree ``n``.

    Parameters
    ----------
    dt : float
        Sample period (s).
    order : int
        Polynomial order ``n`` (default 2).  Horiuchi's third order over a 24 ms horizon has so
        much gain above 30 Hz (the benchmark plant's 67 Hz specimen resonance) that case 1 goes
        unstable within 0.4 s; order 2 gives J2 = 7.7 %, order 1 9.6 % (El Centro, 0.4).
    tau : float, optional
        Delay to compensate (s); default from ``model`` or 24 ms (the benchmark plant).
    model : IdentifiedModel, optional
        Source of the delay (:func:`~rths.controllers.delay.model_loop_delay`) when ``tau`` is
        not given.
    spacing : int, optional
        Samples between the polynomial's nodes.  Horiuchi's nodes are integration steps; at
        4096 Hz one-sample nodes give ``b ~ 98`` and coefficients ~ b^n that amplify the force
        noise fed through the numerical substructure.  Default ``tau / (4 dt)`` (``b = 4``).
    """

    name = "poly-extrapolation"
    description = "Lagrange polynomial extrapolation of the target over the delay (Horiuchi 1996)"
    needs_model = True

    def __init__(self, dt: float, order: int = 2, tau: float | None = None, model=None,
                 spacing: int | None = None) -> None:
        super().__init__(dt)
        self.order = positive_int(order, "order", minimum=0)
        self.tau = resolve_delay(tau, model, dt=self.dt)
        self.spacing = node_spacing(spacing, self.tau, self.dt, 4)
        self.b = self.tau / (self.spacing * self.dt)
        self.coeffs = lagrange_extrapolation(self.order, self.b)
        self.lags = [j * self.spacing for j in range(self.order + 1)]
        self.hist = History(self.order * self.spacing + 1)

    def reset(self) -> None:
        self.hist.reset()

    def step(self, xd, xm, fm, vd=None, ad=None):
        self.hist.push(xd)
        return self.hist.fir(self.coeffs, self.lags)


@register
class LinearAcceleration(Controller):
    """Prediction with a linearly varying acceleration (Horiuchi & Konno 2001).

    ``u = x + tau v + tau^2/2 a + tau^3/6 j`` with the jerk ``j = (a_k - a_{k-s}) / (s dt)``:
    the target's velocity and acceleration come from the integrator (``vd``, ``ad``) when it
    supplies them, otherwise from backward differences of ``xd`` (which lag by 0.5 and 1
    sample).

    Parameters
    ----------
    dt : float
        Sample period (s).
    tau : float, optional
        Delay to compensate (s); default from ``model`` or 24 ms.
    model : IdentifiedModel, optional
        Source of the delay estimate when ``tau`` is not given.
    jerk_spacing : int
        Samples over which the acceleration slope is taken (default 16, ~4 ms: Horiuchi &
        Konno use one integration step of a few ms; one sample at 4096 Hz differentiates the
        force-sensor noise that reaches the integrator's acceleration).
    cutoff_hz : float or None
        Cutoff of a 2nd-order Butterworth low-pass on the correction ``u - x``, default 20 Hz
        (None: off).  Not in the paper: the full Taylor prediction over 24 ms has a gain above 50
        at the benchmark plant's 67 Hz specimen resonance and destabilises the loop through the
        measured force; the filter confines the prediction to the band where the delay model
        holds.
    """

    name = "linear-acceleration"
    description = "x_d + tau v + tau^2 a/2 + tau^3 jerk/6, band-limited to 20 Hz (Horiuchi & Konno 2001)"
    uses_trial_derivatives = True
    needs_model = True

    def __init__(self, dt: float, tau: float | None = None, model=None, jerk_spacing: int = 16,
                 cutoff_hz: float | None = 20.0) -> None:
        super().__init__(dt)
        self.lp = _lowpass(cutoff_hz, self.dt)
        self.tau = resolve_delay(tau, model, dt=self.dt)
        self.jerk_spacing = positive_int(jerk_spacing, "jerk_spacing")
        t = self.tau
        self.c1, self.c2 = t, t * t / 2.0
        self.c3 = t**3 / 6.0 / (self.jerk_spacing * self.dt)
        self.acc = History(self.jerk_spacing + 1)
        self.pos = History(3)

    def reset(self) -> None:
        self.acc.reset()
        self.pos.reset()
        if self.lp is not None:
            self.lp.reset()

    def step(self, xd, xm, fm, vd=None, ad=None):
        if vd is None or ad is None:
            p = self.pos
            p.push(xd)
            x1, x2 = p.lag(1), p.lag(2)
            idt = 1.0 / self.dt
            vd = (xd - x1) * idt
            ad = (xd - 2.0 * x1 + x2) * idt * idt
        a = self.acc
        a.push(ad)
        corr = self.c1 * vd + self.c2 * ad + self.c3 * (ad - a.lag(self.jerk_spacing))
        return xd + (self.lp.step(corr) if self.lp is not None else corr)


@register
class LeastSquaresExtrapolation(AdaptiveHorizon, Controller):
    """Least-squares polynomial forward prediction (Wallace, Wagg & Neild 2005).

    A polynomial of degree ``order`` is fitted by least squares to ``points`` past targets
    spaced ``spacing`` samples apart and evaluated ``tau`` ahead; the fit is linear in the data,
    so the predictor is an FIR filter ``u = sum_m b^m (P_m . window)`` with ``b = tau/(s dt)``.
    With ``adapt=True`` the forward-prediction time follows the measured lag (the adaptive
    forward prediction of Wallace et al.): ``tau += rate * d * dt`` with ``d`` the residual
    delay estimated by :class:`~rths.controllers.delay.ResidualDelayEstimator`
    (:class:`~rths.controllers.delay.AdaptiveHorizon`).

    Parameters
    ----------
    dt : float
        Sample period (s).
    order : int
        Polynomial degree (default 2).
    points : int
        Window length in nodes (default 8).
    spacing : int, optional
        Samples between nodes (default ``tau / (8 dt)``: an 8-node window of about one delay;
        ``tau / (4 dt)`` voided benchmark case 1).
    tau : float, optional
        (Initial) prediction time (s); default from ``model`` or 24 ms.
    model : IdentifiedModel, optional
        Source of the delay estimate when ``tau`` is not given.
    adapt : bool
        Adapt the prediction time online (default False).
    rate : float
        Adaptation rate (1/s) of the prediction time (default 2).
    tau_bounds : (float, float)
        Limits of the adapted prediction time (s), default (0, 0.06).
    """

    name = "ls-extrapolation"
    description = "least-squares polynomial forward prediction, optionally adaptive (Wallace 2005)"
    needs_model = True

    def __init__(self, dt: float, order: int = 2, points: int = 8, spacing: int | None = None,
                 tau: float | None = None, model=None, adapt: bool = False, rate: float = 2.0,
                 tau_bounds: tuple[float, float] = (0.0, 0.06)) -> None:
        super().__init__(dt)
        self.order = positive_int(order, "order", minimum=0)
        self.points = positive_int(points, "points", minimum=self.order + 1)
        self.tau0 = resolve_delay(tau, model, dt=self.dt)
        self.spacing = node_spacing(spacing, self.tau0, self.dt, 8)
        self.P = [list(map(float, row)) for row in least_squares_basis(self.order, self.points)]
        self.lags = [j * self.spacing for j in range(self.points)]
        self.hist = History((self.points - 1) * self.spacing + 1)
        self.adapt = bool(adapt)
        self._init_horizon(rate, tau_bounds)
        self.reset()

    def reset(self) -> None:
        self.hist.reset()
        self._reset_horizon()

    def _refresh_predictor(self) -> None:
        b = self.tau / (self.spacing * self.dt)
        self.coeffs = [sum(b**m * self.P[m][j] for m in range(self.order + 1)) for j in range(self.points)]

    def step(self, xd, xm, fm, vd=None, ad=None):
        if self.adapt:
            self._adapt_horizon(xm)
        self.hist.push(xd)
        return self.hist.fir(self.coeffs, self.lags)
