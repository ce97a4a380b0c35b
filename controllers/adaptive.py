"""Adaptive delay and dynamics compensators.

* ``adaptive-delay``: polynomial extrapolation over a delay that is estimated online (Darby,
  Williams & Blakeborough, "Stability and delay compensation for real-time substructure
  testing", J. Eng. Mech. 128(12), 2002; Ahmadizadeh, Mosqueda & Reinhorn, "Compensation of
  actuator delay and dynamics for real-time hybrid structural simulation", EESD 37, 2008).
* ``ats``: adaptive time series compensation (Chae, Kazemibidokhti & Ricles, "Adaptive time
  series compensator for delay compensation of servo-hydraulic actuator systems for real-time
  hybrid simulation", EESD 42, 2013): ``x_c = a0 x_d + a1 v_d + a2 a_d`` with ``a_k`` from a
  moving-window least-squares fit of the command against the measured response.
* ``amb``: adaptive model-based compensation (Fermandois; the benchmark application in
  Palacio-Betancur & Gutierrez Soto, MSSP 2019 and the FermandoisLab ``RobustAMBCvRTHS``
  scripts): ``x_c = sum_k a_k d^k x_d/dt^k`` (k = 0..3, backward differences) with ``a_k``
  adapted by a gradient law on low-pass filtered signals.

All three are single-actuator (Python floats) and declare ``needs_model = True``: ``rths benchmark
vrths`` identifies the nominal plant first and passes ``model=`` (the initial delay, or for
``amb`` the initial coefficients, come from it); constructed directly, the model is optional and
the benchmark defaults apply.  The measurement passed at step k ends the sample
commanded at step k-1, so every regression pairs ``x_m,k`` with ``x_c,k-1`` and ``x_d,k-1``.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from rths.controllers.base import Controller, DiscreteSISO, register
from rths.controllers.delay import (
    AdaptiveHorizon,
    History,
    lagrange_extrapolation,
    node_spacing,
    positive_int,
    resolve_delay,
)


def butterworth(order: int, cutoff_hz: float, dt: float) -> DiscreteSISO:
    """Digital Butterworth low-pass (:func:`scipy.signal.butter`) as a hot-loop filter."""
    nyq = 0.5 / dt
    if not 0 < cutoff_hz < nyq:
        raise ValueError(f"filter cutoff must be in (0, {nyq}) Hz, got {cutoff_hz!r}")
    b, a = signal.butter(order, cutoff_hz / nyq)
    return DiscreteSISO(b, a)


@register
class AdaptiveDelay(AdaptiveHorizon, Controller):
    """Polynomial extrapolation over an online-estimated delay (Darby 2002; Ahmadizadeh 2008).

    Each sample the residual lag ``d`` of ``x_m`` behind ``x_d`` is estimated
    (:class:`~rths.controllers.delay.ResidualDelayEstimator`: ``e = x_d - x_m ~ d v_d``) and the
    prediction horizon integrates it, ``tau += rate d dt``
    (:class:`~rths.controllers.delay.AdaptiveHorizon`); the target is then extrapolated
    ``tau`` ahead by a Lagrange polynomial of order ``order`` (nodes ``spacing`` samples apart).

    Parameters
    ----------
    dt : float
        Sample period (s).
    tau : float, optional
        Initial delay estimate (s); default from ``model`` or 24 ms.
    model : IdentifiedModel, optional
        Source of the initial estimate when ``tau`` is not given.
    order : int
        Extrapolation order (default 2).
    spacing : int, optional
        Samples between nodes (default ``tau0 / (4 dt)``).
    rate : float
        Adaptation rate (1/s) of the horizon (default 2).
    memory_s : float
        Forgetting time of the lag estimator (default 0.5 s).
    tau_bounds : (float, float)
        Limits of the horizon (s), default (0, 0.06).
    """

    name = "adaptive-delay"
    description = "polynomial extrapolation over an online-estimated delay (Darby 2002, Ahmadizadeh 2008)"
    needs_model = True

    def __init__(self, dt: float, tau: float | None = None, model=None, order: int = 2,
                 spacing: int | None = None, rate: float = 2.0, memory_s: float = 0.5,
                 tau_bounds: tuple[float, float] = (0.0, 0.06)) -> None:
        super().__init__(dt)
        self.tau0 = resolve_delay(tau, model, dt=self.dt)
        self.order = positive_int(order, "order", minimum=0)
        self.spacing = node_spacing(spacing, self.tau0, self.dt, 4)
        self._init_horizon(rate, tau_bounds, memory_s)
        self.lags = [j * self.spacing for j in range(self.order + 1)]
        self.hist = History(self.order * self.spacing + 2)
        self.reset()

    def reset(self) -> None:
        self.hist.reset()
        self._reset_horizon()

    def _refresh_predictor(self) -> None:
        self.coeffs = lagrange_extrapolation(self.order, self.tau / (self.spacing * self.dt))

    def step(self, xd, xm, fm, vd=None, ad=None):
        self._adapt_horizon(xm)
        self.hist.push(xd)
        return self.hist.fir(self.coeffs, self.lags)


def _solve3(m, r):
    """Solve the symmetric 3x3 system ``m a = r`` by Cramer's rule; None when singular."""
    (a, b, c), (_, e, f), (_, _, i) = m
    d, g, h = b, c, f
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    scale = abs(a * e * i) + 1e-300
    if abs(det) < 1e-10 * scale:
        return None
    r0, r1, r2 = r
    x0 = (r0 * (e * i - f * h) - b * (r1 * i - f * r2) + c * (r1 * h - e * r2)) / det
    x1 = (a * (r1 * i - f * r2) - r0 * (d * i - f * g) + c * (d * r2 - r1 * g)) / det
    x2 = (a * (e * r2 - r1 * h) - b * (d * r2 - r1 * g) + r0 * (d * h - e * g)) / det
    return x0, x1, x2


@register
class AdaptiveTimeSeries(Controller):
    """Adaptive time series compensator (Chae, Kazemibidokhti & Ricles 2013).

    ``x_c = a0 x_d + a1 v_d + a2 a_d``.  The coefficients come from a moving-window least-squares
    fit of ``x_c,k-1 ~ a0 x_m,k + a1 v_m,k + a2 a_m,k`` (the actuator's inverse, on the measured
    response), solved every ``update_every`` samples from running sums and clipped to the
    published bounds.  Measured and commanded signals pass through the same low-pass filter before
    the fit (which leaves an LTI relation between them unchanged) and the derivatives of both
    the measured and the desired displacement are the same backward differences, so the fit and
    its use agree.

    Parameters
    ----------
    dt : float
        Sample period (s).
    tau : float, optional
        Delay estimate (s) for the initial coefficients ``[1, tau, tau^2/6]``; default from
        ``model`` or 24 ms (Chae et al. start from ``[1, 20 ms, (20 ms)^2/2]``; the inverse of
        the benchmark plant is ``1 + 0.0249 s + 1.0e-4 s^2 + ...``, whose ``a2`` is about
        ``tau^2/6``).
    model : IdentifiedModel, optional
        Source of the delay estimate when ``tau`` is not given.
    window_s : float
        Length of the moving window (default 1 s).
    update_every : int
        Samples between coefficient updates (default 64).
    bounds : sequence of 3 (lo, hi)
        Coefficient bounds; default ``(0.9, 1.1), (0, 0.060), (0, 2e-4)``.  Chae et al. bound
        ``a2`` by 0.0032 s^2; on the benchmark plant ``a2`` above about 2e-4 s^2 gives the
        command so much gain at the 67 Hz specimen resonance that the loop goes unstable
        through the measured force (``a2 = 2.9e-4`` voids case 1), hence the tighter bound.
    cutoff_hz : float
        Low-pass cutoff of the fit's signals (default 20 Hz, 4th-order Butterworth).
    min_rms_velocity : float
        The fit is skipped while the window's RMS measured velocity is below this (m/s;
        default 2e-3).
    """

    name = "ats"
    description = "adaptive time series: a0 x + a1 v + a2 a, moving-window least squares (Chae 2013)"
    needs_model = True

    def __init__(self, dt: float, tau: float | None = None, model=None, window_s: float = 1.0,
                 update_every: int = 64, bounds=((0.9, 1.1), (0.0, 0.060), (0.0, 2e-4)),
                 cutoff_hz: float = 20.0, min_rms_velocity: float = 2e-3) -> None:
        super().__init__(dt)
        tau = resolve_delay(tau, model, dt=self.dt)
        self.window = positive_int(int(round(window_s / self.dt)), "window_s / dt", minimum=16)
        self.update_every = positive_int(update_every, "update_every")
        self.bounds = [(float(lo), float(hi)) for lo, hi in bounds]
        if len(self.bounds) != 3 or any(lo > hi for lo, hi in self.bounds):
            raise ValueError(f"bounds must be three (lo, hi) pairs with lo <= hi, got {bounds!r}")
        self.a_init = self._clip((1.0, tau, tau * tau / 6.0))
        self.cutoff_hz = float(cutoff_hz)
        self.fx = butterworth(4, cutoff_hz, self.dt)
        self.fu = butterworth(4, cutoff_hz, self.dt)
        self.min_v2 = float(min_rms_velocity) ** 2
        self.rows = History(self.window)
        self.reset()

    def _clip(self, a):
        return tuple(min(hi, max(lo, v)) for v, (lo, hi) in zip(a, self.bounds))

    def reset(self) -> None:
        self.a = self.a_init
        self.fx.reset()
        self.fu.reset()
        self.rows.reset(None)
        self.S = [0.0] * 9  # xx xv xa vv va aa xu vu au
        self.count = 0
        self.k = 0
        self.xm1 = self.xm2 = 0.0
        self.xd1 = self.xd2 = 0.0
        self.u_prev = 0.0

    def _accumulate(self, row, sign: float) -> None:
        x, v, a, u = row
        S = self.S
        S[0] += sign * x * x; S[1] += sign * x * v; S[2] += sign * x * a  # noqa: E702
        S[3] += sign * v * v; S[4] += sign * v * a; S[5] += sign * a * a  # noqa: E702
        S[6] += sign * x * u; S[7] += sign * v * u; S[8] += sign * a * u  # noqa: E702

    def _fit(self) -> None:
        S = self.S
        if self.count < self.window or S[3] < self.min_v2 * self.window:
            return
        sol = _solve3(((S[0], S[1], S[2]), (S[1], S[3], S[4]), (S[2], S[4], S[5])), (S[6], S[7], S[8]))
        if sol is not None:
            self.a = self._clip(sol)

    def step(self, xd, xm, fm, vd=None, ad=None):
        idt = 1.0 / self.dt
        x = self.fx.step(xm)
        uf = self.fu.step(self.u_prev)
        row = (x, (x - self.xm1) * idt, (x - 2.0 * self.xm1 + self.xm2) * idt * idt, uf)
        self.xm2, self.xm1 = self.xm1, x
        rows = self.rows
        oldest = rows.lag(rows.n - 1)
        if oldest is not None:
            self._accumulate(oldest, -1.0)
        else:
            self.count += 1
        rows.push(row)
        self._accumulate(row, 1.0)
        self.k += 1
        if self.k % self.update_every == 0:
            self._fit()
        a0, a1, a2 = self.a
        v = (xd - self.xd1) * idt
        acc = (xd - 2.0 * self.xd1 + self.xd2) * idt * idt
        self.xd2, self.xd1 = self.xd1, xd
        u = a0 * xd + a1 * v + a2 * acc
        self.u_prev = u
        return u

    def internals(self) -> dict:
        """The adapted inverse coefficients."""
        return {"a": list(self.a)}


def inverse_polynomial_fit(model, order: int = 3, f_max: float = 20.0, n: int = 80,
                           hold_dt: float | None = None) -> list[float]:
    """Real ``a_k`` with ``sum_k a_k (j w)^k ~ 1/G(j w)`` up to ``f_max`` (least squares).

    ``G`` is ``model.frequency_response(f_hz)`` (an identified model), times the half-sample
    delay ``exp(-j w hold_dt / 2)`` of the D/A's zero-order hold when ``hold_dt`` is given.
    This is the initial compensator of adaptive model-based compensation: the inverse of a
    low-order all-pole fit.
    """
    f = np.linspace(f_max / n, f_max, n)
    w = 2 * np.pi * f
    G = np.asarray(model.frequency_response(f), dtype=complex)
    if hold_dt is not None:
        G = G * np.exp(-0.5j * w * hold_dt)
    target = 1.0 / G
    V = np.column_stack([(1j * w) ** k for k in range(order + 1)])
    A = np.vstack([V.real, V.imag])
    y = np.concatenate([target.real, target.imag])
    scale = np.abs(A).max(axis=0)
    a = np.linalg.lstsq(A / scale, y, rcond=None)[0] / scale
    return [float(v) for v in a]


@register
class AdaptiveModelBased(Controller):
    """Adaptive model-based compensation (Fermandois; Palacio-Betancur & Gutierrez Soto 2019).

    Feedforward ``x_c = a0 x_d + a1 D x_d + a2 D^2 x_d + a3 D^3 x_d`` with backward differences
    ``D = [1 -1]/dt, D^2 = [1 -2 1]/dt^2, D^3 = [1 -3 3 -1]/dt^3`` (Phillips & Spencer 2011).  Adaptation:
    with ``phi`` the same differences of the low-pass filtered measurement and ``x_c,f`` the
    filtered command, ``e = x_c,f - a . phi`` and ``a += dt Gamma phi e / (1 + dt phi' Gamma phi)``,
    ``0 <= a_k <= a_max``.  The normalisation (not in the published law, which it equals when
    ``dt phi' Gamma phi << 1``) keeps the discrete gradient step stable: with the published gains
    and the benchmark's millimetre motion ``dt phi' Gamma phi`` reaches about 2, the stability
    limit of the unnormalised update.  Measured on case 1 (El Centro, scale 0.4): unnormalised and
    unbounded, ``a2`` diverged and the run went void at 7.4 s; unnormalised with ``a_max``,
    J2 = 6.0 %; normalised with ``a_max`` (this class), J2 = 2.6 %.

    Parameters
    ----------
    dt : float
        Sample period (s).
    model : IdentifiedModel, optional
        Initial ``a_k`` from a least-squares inverse fit of ``model.frequency_response``
        (:func:`inverse_polynomial_fit`).
    tau : float, optional
        Without a model: initial ``a = [1, tau, tau^2/6, tau^3/40]``, default 24 ms: the shape
        of the benchmark plant's inverse (``1 + 0.0249 s + 1.0e-4 s^2 + 3.7e-7 s^3`` fitted up
        to 10 Hz).  The Taylor series of ``exp(s tau)`` (``tau^2/2, tau^3/6``) is far too
        aggressive for this plant.
    a_max : sequence of 4 floats
        Upper bounds of ``a0..a3`` (default ``1.5, 0.06, 2e-4, 2e-6``; see :class:`AdaptiveTimeSeries`
        for why ``a2`` must stay below about 2e-4 on the benchmark).
    a0 : sequence of 4 floats, optional
        Initial coefficients directly.
    gains : sequence of 4 floats
        Diagonal of ``Gamma``; default ``10**[8.4, 6.2, 2.1, 0.8]`` (calibrated for the benchmark
        by Fermandois' group).
    cutoff_hz : float
        Cutoff of the 4th-order Butterworth on the adaptation signals (default 20 Hz).
    adapt : bool
        Adapt the coefficients (default True).
    """

    name = "amb"
    description = "adaptive model-based compensation, gradient-adapted sum a_k d^k x_d (Fermandois)"
    needs_model = True

    def __init__(self, dt: float, model=None, tau: float | None = None, a0=None,
                 gains=(10**8.4, 10**6.2, 10**2.1, 10**0.8), cutoff_hz: float = 20.0,
                 adapt: bool = True, a_max=(1.5, 0.06, 2e-4, 2e-6)) -> None:
        super().__init__(dt)
        if a0 is None:
            if model is not None and hasattr(model, "frequency_response") and tau is None:
                a0 = inverse_polynomial_fit(model, hold_dt=self.dt)
            else:
                t = resolve_delay(tau, model, dt=self.dt)
                a0 = [1.0, t, t * t / 6.0, t**3 / 40.0]
        if len(a0) != 4 or len(gains) != 4:
            raise ValueError("a0 and gains must have 4 entries (a0..a3)")
        self.a_init = [max(0.0, float(v)) for v in a0]
        self.gains = [float(g) * self.dt for g in gains]
        if len(a_max) != 4:
            raise ValueError("a_max must have 4 entries (upper bounds of a0..a3)")
        self.a_max = [float(v) for v in a_max]
        self.adapt = bool(adapt)
        self.fx = butterworth(4, cutoff_hz, self.dt)
        self.fu = butterworth(4, cutoff_hz, self.dt)
        self.reset()

    def reset(self) -> None:
        self.a = list(self.a_init)
        self.fx.reset()
        self.fu.reset()
        self.xd_h = [0.0, 0.0, 0.0]
        self.xf_h = [0.0, 0.0, 0.0]
        self.u_prev = 0.0

    @staticmethod
    def _bounded(v, hi):
        """A coefficient kept in ``[0, hi]`` (the batched twin clips element-wise)."""
        return 0.0 if v < 0.0 else (hi if v > hi else v)

    @staticmethod
    def _diffs(x, h, idt):
        x1, x2, x3 = h
        return (x, (x - x1) * idt, (x - 2.0 * x1 + x2) * idt * idt,
                (x - 3.0 * x1 + 3.0 * x2 - x3) * idt * idt * idt)

    def step(self, xd, xm, fm, vd=None, ad=None):
        idt = 1.0 / self.dt
        a = self.a
        if self.adapt:
            xf = self.fx.step(xm)
            uf = self.fu.step(self.u_prev)
            phi = self._diffs(xf, self.xf_h, idt)
            self.xf_h = [xf, self.xf_h[0], self.xf_h[1]]
            e = uf - (a[0] * phi[0] + a[1] * phi[1] + a[2] * phi[2] + a[3] * phi[3])
            g = self.gains
            norm = 1.0 + (g[0] * phi[0] * phi[0] + g[1] * phi[1] * phi[1] + g[2] * phi[2] * phi[2]
                          + g[3] * phi[3] * phi[3])
            e = e / norm
            hi, bounded = self.a_max, self._bounded
            for k in range(4):
                a[k] = bounded(a[k] + g[k] * phi[k] * e, hi[k])
        d = self._diffs(xd, self.xd_h, idt)
        self.xd_h = [xd, self.xd_h[0], self.xd_h[1]]
        u = a[0] * d[0] + a[1] * d[1] + a[2] * d[2] + a[3] * d[3]
        self.u_prev = u
        return u

    def internals(self) -> dict:
        """The adapted inverse coefficients."""
        return {"a": list(self.a)}
