"""Shared pieces of the delay-compensator family: delay estimates, history buffers, predictors.

* :func:`resolve_delay` turns the user's estimate (``tau=``) or an identified model (``model=``,
  through :func:`model_loop_delay`) into the delay a compensator is tuned for.
* :class:`History`: a preallocated ring buffer of past samples (Python floats, O(1) per sample),
  with :meth:`History.fir` for the FIR predictors; :func:`node_spacing` for their node spacing.
* :func:`lagrange_extrapolation` and :func:`least_squares_extrapolation`: FIR coefficients that
  predict a signal ``b`` node spacings ahead from equally spaced past samples (Horiuchi et al.
  1996; Wallace, Wagg & Neild 2005).
* :class:`ResidualDelayEstimator`: an online estimate of the lag of the measured displacement
  behind the desired one, from the error and the desired velocity (Darby, Williams &
  Blakeborough 2002; Ahmadizadeh, Mosqueda & Reinhorn 2008); :class:`AdaptiveHorizon` lets a
  predictor's horizon follow it.
"""

from __future__ import annotations

import math

import numpy as np

#: Equivalent delay (s) used when a compensator is built with neither ``tau`` nor a model: the
#: benchmark plant's phase delay at the first structural mode (23.7 ms at 3.61 Hz, Silva et al.
#: 2020 plant with the released code's values) plus about 1.5 samples at 4096 Hz.  Designs for a
#: comparison take the identified model's delay instead (:func:`model_loop_delay`).
BENCHMARK_DELAY_S = 0.0240

def model_loop_delay(model, dt: float | None = None) -> float:
    """Equivalent delay (s) from command to measurement that the loop sees, from a model.

    The phase slope of the identified continuous model over 0.5-5 Hz, where earthquake-type
    trajectories carry most of their energy (``model.delay_estimate_s()``),
    plus half a sample for the D/A's zero-order hold, whose
    response ``(1 - exp(-s T))/(s T)`` is a pure delay of ``T/2`` at low frequency (Franklin,
    Powell & Workman, *Digital Control of Dynamic Systems*, 3rd ed. 1998, section 6.3.1).

    Parameters
    ----------
    model : IdentifiedModel
        Has ``delay_estimate_s()``.
    dt : float, optional
        Sample period of the loop (s); None leaves the hold out.
    """
    est = getattr(model, "delay_estimate_s", None)
    if est is None:
        raise ValueError("model has no delay_estimate_s(); pass tau= (seconds) instead")
    tau = float(est())
    return tau + (0.5 * float(dt) if dt is not None else 0.0)


def resolve_delay(tau: float | None, model=None, *, dt: float | None = None,
                  default: float = BENCHMARK_DELAY_S) -> float:
    """The delay (s) a compensator is designed for.

    Parameters
    ----------
    tau : float or None
        The user's estimate in seconds; wins when given.
    model : object, optional
        An identified transfer-system model with ``delay_estimate_s()`` (see
        :mod:`rths.identification.siso`); used when ``tau`` is None, through
        :func:`model_loop_delay`.
    dt : float, optional
        The loop's sample period, for the hold's half sample of :func:`model_loop_delay`.
    default : float
        Used when neither is given: the benchmark plant's equivalent delay.
    """
    if tau is None and model is not None:
        tau = model_loop_delay(model, dt)
    if tau is None:
        tau = default
    tau = float(tau)
    if not (math.isfinite(tau) and 0.0 <= tau < 1.0):
        raise ValueError(f"tau must be a delay in seconds in [0, 1), got {tau!r}")
    return tau


def positive_int(value, field: str, minimum: int = 1) -> int:
    """``int(value)`` checked to be at least ``minimum``; ValueError names the field."""
    try:
        out = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be an integer >= {minimum}, got {value!r}") from None
    if out != value or out < minimum:
        raise ValueError(f"{field} must be an integer >= {minimum}, got {value!r}")
    return out


class History:
    """Ring buffer of the last ``length`` samples; ``lag(0)`` is the newest.

    Preallocated, so ``push`` and ``lag`` cost a list store/load and a modulo.
    """

    __slots__ = ("buf", "n", "head")

    def __init__(self, length: int, fill: float = 0.0) -> None:
        self.n = positive_int(length, "history length")
        self.buf = [fill] * self.n
        self.head = 0

    def reset(self, fill: float = 0.0) -> None:
        self.buf = [fill] * self.n
        self.head = 0

    def push(self, x) -> None:
        h = self.head + 1
        if h == self.n:
            h = 0
        self.head = h
        self.buf[h] = x

    def lag(self, j: int):
        return self.buf[(self.head - j) % self.n]

    def fir(self, coeffs, lags) -> float:
        """``sum_j coeffs[j] * lag(lags[j])``, accumulated in that order (one FIR output)."""
        buf, head, n = self.buf, self.head, self.n
        u = 0.0
        for c, j in zip(coeffs, lags):
            u = u + c * buf[(head - j) % n]
        return u


def node_spacing(spacing, tau: float, dt: float, per_delay: int) -> int:
    """Node spacing in samples: given, or ``tau / per_delay`` rounded (at least one sample)."""
    if spacing is None:
        return max(1, int(round(tau / dt / per_delay)))
    return positive_int(spacing, "spacing")


def lagrange_extrapolation(order: int, b: float) -> list[float]:
    """Coefficients ``c_j`` of the Lagrange polynomial through ``order + 1`` past samples.

    The nodes are at ``s = 0, -1, ..., -order`` (in units of the node spacing) and the
    prediction is at ``s = b``: ``x(t + b h) ~ sum_j c_j x(t - j h)`` with
    ``c_j = prod_{m != j} (b + m) / (m - j)``.  For ``order = 3`` this is Horiuchi et al.
    (1996)'s third-order predictor ``c0..c3``; exact on polynomials of degree ``order``.
    """
    order = positive_int(order, "order", minimum=0)
    coeffs = []
    for j in range(order + 1):
        c = 1.0
        for m in range(order + 1):
            if m != j:
                c *= (b + m) / (m - j)
        coeffs.append(c)
    return coeffs


def least_squares_basis(order: int, n_points: int) -> np.ndarray:
    """Rows ``P_m`` such that ``x(t + b h) ~ sum_m b**m (P_m @ window)``.

    ``window[j] = x(t - j h)``, ``j = 0..n_points-1``; the polynomial of degree ``order`` is
    fitted by least squares (Wallace, Wagg & Neild 2005): ``P = pinv(V)`` with the Vandermonde
    matrix ``V[j, m] = (-j)**m``.
    """
    order = positive_int(order, "order", minimum=0)
    n_points = positive_int(n_points, "points", minimum=order + 1)
    s = -np.arange(n_points, dtype=float)
    V = np.vander(s, order + 1, increasing=True)
    return np.linalg.pinv(V)


def least_squares_extrapolation(order: int, n_points: int, b: float) -> list[float]:
    """FIR coefficients of the least-squares polynomial predictor ``b`` spacings ahead."""
    P = least_squares_basis(order, n_points)
    powers = np.array([b**m for m in range(P.shape[0])])
    return [float(v) for v in powers @ P]


class ResidualDelayEstimator:
    """Online estimate of how far the measured displacement lags the desired one.

    For a small lag ``d``, ``x_m(t) ~ x_d(t - d) ~ x_d(t) - d v_d(t)``, so the error
    ``e = x_d - x_m`` is ``d v_d`` and ``d`` follows by exponentially weighted least squares,
    ``d = sum(lambda^i e v) / sum(lambda^i v^2)`` (the delay-estimation idea of Darby et al.
    2002 and Ahmadizadeh et al. 2008, written as a regression so that it does not depend on the
    signal amplitude).  ``min_speed`` (m/s) gates samples where the velocity is too small to
    carry information about the delay.

    Parameters
    ----------
    dt : float
        Sample period (s).
    memory_s : float
        Time constant of the exponential forgetting (s).
    min_speed : float
        Samples with ``|v_d|`` below this (m/s) are skipped.
    """

    __slots__ = ("lam", "num", "den", "min_speed", "min_den")

    def __init__(self, dt: float, memory_s: float = 0.5, min_speed: float = 1e-3) -> None:
        if not memory_s > 0:
            raise ValueError(f"memory_s must be a positive time in seconds, got {memory_s!r}")
        self.lam = math.exp(-dt / memory_s)
        self.min_speed = float(min_speed)
        self.min_den = (min_speed**2) * memory_s / dt
        self.reset()

    def reset(self) -> None:
        self.num = 0.0
        self.den = 0.0

    def update(self, error: float, speed: float) -> float | None:
        """Add one sample; return the current lag estimate (s) or None while uninformed."""
        lam = self.lam
        if abs(speed) >= self.min_speed:
            self.num = lam * self.num + error * speed
            self.den = lam * self.den + speed * speed
        if self.den < self.min_den:
            return None
        return self.num / self.den


class AdaptiveHorizon:
    """Mixin: a prediction horizon ``tau`` that follows the measured lag (Darby et al. 2002).

    Each sample the residual lag ``d`` of ``x_m`` behind the target of the sample it measures
    is estimated (:class:`ResidualDelayEstimator`) and integrated, ``tau += rate d dt``, within
    ``tau_bounds``; every 8 samples (2 ms at 4096 Hz) the predictor is refreshed.  The host
    class sets ``dt``, ``tau0`` and ``hist`` (the target history) and defines
    ``_refresh_predictor()``, which rebuilds its coefficients from ``tau``.
    """

    def _init_horizon(self, rate: float, tau_bounds: tuple[float, float],
                      memory_s: float = 0.5) -> None:
        """Check and keep the adaptation rate (1/s) and the bounds (s) that bracket ``tau0``."""
        if not rate >= 0:
            raise ValueError(f"rate must be a non-negative adaptation rate in 1/s, got {rate!r}")
        self.rate = float(rate)
        lo, hi = tau_bounds
        if not 0 <= lo <= self.tau0 <= hi:
            raise ValueError(f"tau_bounds must bracket tau={self.tau0}: got {tau_bounds!r}")
        self.tau_bounds = (float(lo), float(hi))
        self.estimator = ResidualDelayEstimator(self.dt, memory_s=memory_s)

    def _reset_horizon(self) -> None:
        """Back to ``tau0``, with a fresh estimator and predictor."""
        self.estimator.reset()
        self.tau = self.tau0
        self._k = 0
        self._refresh_predictor()

    def _refresh_predictor(self) -> None:
        raise NotImplementedError

    def internals(self) -> dict:
        """The prediction horizon (s) the adaptation has reached."""
        return {"tau_s": self.tau}

    def _adapt_horizon(self, xm) -> None:
        """One sample of adaptation; call before pushing the new target into ``hist``."""
        h = self.hist
        prev = h.lag(0)  # the target of the sample whose end xm measures
        d = self.estimator.update(prev - xm, (prev - h.lag(1)) / self.dt)
        if d is not None:
            lo, hi = self.tau_bounds
            self.tau = min(hi, max(lo, self.tau + self.rate * d * self.dt))
        self._k += 1
        if self._k & 7 == 0:  # refresh the predictor every 8 samples (2 ms)
            self._refresh_predictor()
