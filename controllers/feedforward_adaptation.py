"""Online adaptation of a model-based feedforward to the plant actually in the lab.

A model-based feedforward ``P`` inverts the identified model ``G_m``; on the real plant ``G`` it
leaves the error ``(G P - 1) x_d``, which for a servo-hydraulic actuator is mostly a gain and a
delay error that vary smoothly with frequency (a leakage or a specimen stiffness that differ from
the identification).  The adaptation corrects the feedforward's *input*::

    u_ff = P (x_d + theta . psi),   psi = [x_d, tau D x_d, tau^2 D^2 x_d]

with ``D`` the backward difference and ``tau = 1/(2 pi f_a)`` a scale that gives the three
regressors similar sizes at the frequency ``f_a``.  Because ``G_m P ~ 1`` in the band, the
displacement responds as ``x ~ (1 + delta)(x_d + theta . psi)``, so the error is linear in
``theta`` with the regressors themselves, and a normalised least-mean-squares step::

    theta <- theta - mu psi e_ff / (eps^2 + |psi|^2)

drives ``theta . psi`` to ``-delta x_d``.  The feedback of a feedforward-feedback controller
hides part of that error (its sensitivity has a phase of up to +90 degrees at low frequency,
enough to turn a plain gradient step around), so the error used is the *feedforward* error
``e_ff = x_m - x_d - G_m u_fb``: the measured deviation minus what the feedback command
``u_fb`` moved, predicted by the model.  The sensor noise enters ``e_ff`` uncorrelated with
``psi`` and is averaged out by the small step ``mu`` instead of being fed to the actuator.

This is the adaptive model-based compensation of the seed's successors written as a gradient law
on the feedforward's input (Fermandois, "Application of model-based compensation methods to
real-time hybrid simulation benchmark", Mech. Syst. Signal Process. 131, 2019, adapts the
coefficients of the whole inverse; Chae, Kazemibidokhti & Ricles, EESD 42, 2013, fit them by
least squares), with the normalised LMS step of Widrow & Stearns (*Adaptive Signal Processing*,
1985, ch. 6) and the filtered-error idea of the filtered-x LMS (ch. 11).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FeedforwardAdaptation"]


class _LowPass2:
    """Second-order Butterworth low-pass (:func:`scipy.signal.butter`) as one unrolled biquad.

    Direct form II transposed, Python floats: about a third of the cost of the general
    :class:`~rths.controllers.base.DiscreteSISO` in the hot loop.
    """

    __slots__ = ("b0", "b1", "b2", "a1", "a2", "z1", "z2")

    def __init__(self, cutoff_hz: float, dt: float) -> None:
        from scipy import signal

        nyq = 0.5 / dt
        if not 0 < cutoff_hz < nyq:
            raise ValueError(f"filter cutoff must be in (0, {nyq}) Hz, got {cutoff_hz!r}")
        b, a = signal.butter(2, cutoff_hz / nyq)
        self.b0, self.b1, self.b2 = (float(v / a[0]) for v in b)
        self.a1, self.a2 = float(a[1] / a[0]), float(a[2] / a[0])
        self.reset()

    def reset(self) -> None:
        self.z1 = self.z2 = 0.0

    def step(self, u: float) -> float:
        y = self.b0 * u + self.z1
        self.z1 = self.b1 * u - self.a1 * y + self.z2
        self.z2 = self.b2 * u - self.a2 * y
        return y


class FeedforwardAdaptation:
    """Normalised LMS correction ``theta^T psi`` of a feedforward's input (module notes).

    Parameters
    ----------
    dt : float
        Sample period (s).
    plant : (Ad, Bd, Cd)
        Zero-order-hold model from the feedback command to the displacement, to remove the
        feedback's share from the error; None when there is no feedback.
    rate : float
        NLMS step ``mu`` (dimensionless, ``0 < mu < 2``); the correction converges over about
        ``3 / mu`` samples of motion.
    scale_hz : float
        ``f_a`` of the regressor scale ``tau = 1/(2 pi f_a)``.
    bound : float
        ``|theta_i|`` is clipped to this.
    floor : float
        ``eps`` (m): below this regressor size the step shrinks (quiet parts of a record carry
        mostly sensor noise).
    """

    __slots__ = ("dt", "rate", "tau", "bound", "eps2", "theta", "_x1", "_x2", "_a", "_b", "_c",
                 "_s", "has_plant", "lowpass", "n_terms", "_fe", "_fp")

    def __init__(self, dt: float, plant=None, *, rate: float = 2e-3, scale_hz: float = 5.0,
                 bound=(0.1, 0.1, 0.03), floor: float = 1e-4, cutoff_hz: float = 20.0,
                 update_hz: float = 10.0, terms: int = 3) -> None:
        if not 0 < rate < 2:
            raise ValueError(f"adapt_rate must be an NLMS step in (0, 2), got {rate!r}")
        if not scale_hz > 0:
            raise ValueError(f"adapt_scale_hz must be a positive frequency, got {scale_hz!r}")
        bounds = [float(bound)] * 3 if np.ndim(bound) == 0 else [float(b) for b in bound]
        if len(bounds) != 3 or not all(b > 0 for b in bounds) or not floor > 0:
            raise ValueError(f"adapt_bound (one or three values) and adapt_floor must be positive, "
                             f"got {bound!r}, {floor!r}")
        self.dt = float(dt)
        self.rate = float(rate)
        self.tau = 1.0 / (2.0 * math.pi * scale_hz)
        self.bound = bounds
        self.eps2 = float(floor) ** 2
        if terms not in (1, 2, 3):
            raise ValueError(f"adapt_terms must be 1, 2 or 3 (gain, delay, curvature), got {terms!r}")
        self.n_terms = int(terms)
        self.lowpass = _LowPass2(cutoff_hz, self.dt)
        # the update sees error and regressors through the same low-pass: above it the model's
        # phase is not trusted, and a gradient step there could point the wrong way
        self._fe = _LowPass2(update_hz, self.dt)
        self._fp = [_LowPass2(update_hz, self.dt) for _ in range(3)]
        self.has_plant = plant is not None
        if self.has_plant:
            ad, bd, cd = plant
            self._a = np.asarray(ad, dtype=float)
            self._b = np.asarray(bd, dtype=float)[:, 0].copy()
            self._c = np.asarray(cd, dtype=float)[0].copy()
        self.reset()

    def reset(self) -> None:
        self.theta = [0.0, 0.0, 0.0]
        self._x1 = self._x2 = 0.0
        self.lowpass.reset()
        self._fe.reset()
        for f in self._fp:
            f.reset()
        if self.has_plant:
            self._s = np.zeros(self._a.shape[0])

    def feedback_share(self) -> float:
        """The displacement the feedback commands moved, as the model predicts it for this sample."""
        return float(self._c.dot(self._s)) if self.has_plant else 0.0

    def step(self, xd: float, deviation: float) -> float:
        """Update ``theta`` with this sample's measured deviation ``x_m - x_d``; return ``x_d + theta . psi``.

        Call once per sample, before the feedback command of the sample is known; then
        :meth:`record_feedback` with it.
        """
        r = self.tau / self.dt
        xf = self.lowpass.step(xd)
        x1 = self._x1
        n = self.n_terms
        p1 = r * (xf - x1) if n > 1 else 0.0
        p2 = r * r * (xf - 2.0 * x1 + self._x2) if n > 2 else 0.0
        self._x2, self._x1 = x1, xf
        share = float(self._c.dot(self._s)) if self.has_plant else 0.0
        e = self._fe.step(deviation - share)
        fp = self._fp
        q0, q1, q2 = fp[0].step(xd), fp[1].step(p1), fp[2].step(p2)
        g = self.rate * e / (self.eps2 + q0 * q0 + q1 * q1 + q2 * q2)
        th = self.theta
        b0, b1, b2 = self.bound
        v0, v1, v2 = th[0] - g * q0, th[1] - g * q1, th[2] - g * q2
        th[0] = b0 if v0 > b0 else (-b0 if v0 < -b0 else v0)
        th[1] = b1 if v1 > b1 else (-b1 if v1 < -b1 else v1)
        th[2] = b2 if v2 > b2 else (-b2 if v2 < -b2 else v2)
        return xd + th[0] * xd + th[1] * p1 + th[2] * p2

    def record_feedback(self, u_fb: float) -> None:
        """Advance the model of the feedback's share with this sample's feedback command."""
        if self.has_plant:
            self._s = self._a.dot(self._s) + self._b * u_fb
