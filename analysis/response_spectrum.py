"""Elastic response spectra of acceleration records, and the spectrum error of a shake-table test.

The response of a linear single-degree-of-freedom oscillator of natural period ``T_n`` and damping
ratio ``zeta`` to a base acceleration ``a(t)``,

    u'' + 2 zeta w u' + w^2 u = -a(t),      w = 2 pi / T_n,

is computed with the exact recurrence of Nigam & Jennings (1969) for an excitation that is linear
between samples: ``[u, u']_{i+1} = A [u, u']_i + B [a_i, a_{i+1}]``, exact for any sample period.
The spectrum holds, per period, the peak relative displacement ``S_d = max|u|``, the
pseudo-velocity ``S_v = w S_d`` and the pseudo-acceleration ``S_a = w^2 S_d`` (Chopra,
*Dynamics of Structures*, 4th ed., 2012, §6.6).

Shake-table tests judge the achieved motion by its spectrum against the desired one (Phillips,
Wierschem & Spencer, EESD 43(5), 2014): :func:`spectrum_error` is the largest relative error of
the 5 %-damped pseudo-acceleration spectrum over 0.1-10 s.

References
----------
.. [1] N. C. Nigam and P. C. Jennings, "Calculation of response spectra from strong-motion
   earthquake records", Bull. Seismol. Soc. Am. 59(2), 909-922, 1969.
.. [2] A. K. Chopra, *Dynamics of Structures*, 4th ed., Prentice Hall, 2012, ch. 5-6.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

__all__ = ["ResponseSpectrum", "nigam_jennings", "response_spectrum", "spectrum_periods",
           "spectrum_error", "SPECTRUM_BAND_S"]

#: periods (s) over which shake-table spectra are compared
SPECTRUM_BAND_S = (0.1, 10.0)


@dataclass
class ResponseSpectrum:
    """A response spectrum.

    Attributes
    ----------
    periods_s : ndarray
        Natural periods (s), increasing.
    damping : float
        Damping ratio.
    sd, sv, sa : ndarray
        Peak relative displacement (m), pseudo-velocity (m/s), pseudo-acceleration (m/s^2).
    """

    periods_s: np.ndarray
    damping: float
    sd: np.ndarray
    sv: np.ndarray
    sa: np.ndarray

    def to_dict(self) -> dict:
        return {"periods_s": self.periods_s.tolist(), "damping": self.damping,
                "sa_m_per_s2": self.sa.tolist(), "sd_m": self.sd.tolist()}


def nigam_jennings(period_s: float, damping: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact recurrence matrices ``A`` (2x2) and ``B`` (2x2) of Nigam & Jennings (1969).

    ``[u_{i+1}, v_{i+1}] = A [u_i, v_i] + B [a_i, a_{i+1}]`` for ``u'' + 2 zeta w u' + w^2 u = -a``
    with ``a`` linear between samples (their eqs. 6-8, with the ground acceleration's sign taken
    into ``B``); ``0 <= damping < 1``.
    """
    if not (period_s > 0 and np.isfinite(period_s)):
        raise ValueError(f"period_s must be a positive period in seconds, got {period_s!r}")
    if not 0.0 <= damping < 1.0:
        raise ValueError(f"damping must be a ratio in [0, 1), got {damping!r}")
    if not (dt > 0 and np.isfinite(dt)):
        raise ValueError(f"dt must be a positive sample period in seconds, got {dt!r}")
    w = 2.0 * np.pi / period_s
    z = damping
    sq = np.sqrt(1.0 - z * z)
    wd = w * sq
    e = np.exp(-z * w * dt)
    s, c = np.sin(wd * dt), np.cos(wd * dt)
    A = np.array([[e * (z / sq * s + c), e * s / wd],
                  [-w / sq * e * s, e * (c - z / sq * s)]])
    k1 = (2.0 * z * z - 1.0) / (w * w * dt)
    k2 = 2.0 * z / (w ** 3 * dt)
    cz = c - z / sq * s
    sw = wd * s + z * w * c
    B = np.array([
        [e * ((k1 + z / w) * s / wd + (k2 + 1.0 / w ** 2) * c) - k2,
         -e * (k1 * s / wd + k2 * c) - 1.0 / w ** 2 + k2],
        [e * ((k1 + z / w) * cz - (k2 + 1.0 / w ** 2) * sw) + 1.0 / (w * w * dt),
         -e * (k1 * cz - k2 * sw) - 1.0 / (w * w * dt)],
    ])
    return A, B


def _relative_displacement(a: np.ndarray, period_s: float, damping: float, dt: float) -> np.ndarray:
    """``u_i`` of the recurrence from rest, run as a linear filter (``scipy.signal.lfilter``, in C).

    With ``w_i = s_i - B1 a_i`` (``B1`` the column of ``a_{i+1}``) the recurrence becomes the
    causal state space ``w_{i+1} = A w_i + (A B1 + B0) a_i``, ``u_i = w_i[0] + B1[0] a_i``, with
    ``w_0 = -B1 a_0`` for an oscillator at rest at the first sample; that initial state adds the
    free response ``[1 0] A^i w_0``.
    """
    A, B = nigam_jennings(period_s, damping, dt)
    b = A @ B[:, 1] + B[:, 0]
    d = B[0, 1]
    tr, det = A[0, 0] + A[1, 1], A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    den = np.array([1.0, -tr, det])
    # [1 0] adj(zI - A) b + d det(zI - A), over det(zI - A), in powers of 1/z
    num = np.array([d, b[0] - d * tr, A[0, 1] * b[1] - A[1, 1] * b[0] + d * det])
    u = signal.lfilter(num, den, a)
    if a[0] != 0.0:
        w0 = -B[:, 1] * a[0]
        f0, f1 = w0[0], (A @ w0)[0]
        impulse = np.zeros(a.size)
        impulse[0] = 1.0
        u += signal.lfilter([f0, f1 - tr * f0], den, impulse)
    return u


def spectrum_periods(band_s: tuple[float, float] = SPECTRUM_BAND_S, n: int = 100) -> np.ndarray:
    """``n`` periods spaced logarithmically over ``band_s`` (s)."""
    lo, hi = (float(v) for v in band_s)
    if not (0 < lo < hi):
        raise ValueError(f"band_s must be two periods 0 < low < high in seconds, got {band_s!r}")
    if not (isinstance(n, (int, np.integer)) and n >= 2):
        raise ValueError(f"n must be an integer >= 2, got {n!r}")
    return np.geomspace(lo, hi, int(n))


def response_spectrum(accel, dt: float, periods_s=None, damping: float = 0.05) -> ResponseSpectrum:
    """The response spectrum of the acceleration record ``accel`` sampled at ``dt``.

    Parameters
    ----------
    accel : array_like, shape (N,)
        Base acceleration (m/s^2), linear between samples, the oscillators at rest before it.
    dt : float
        Sample period (s).
    periods_s : array_like, optional
        Natural periods (default :func:`spectrum_periods`: 100 over 0.1-10 s).
    damping : float
        Damping ratio (default 0.05).
    """
    a = np.asarray(accel, dtype=float).ravel()
    if a.size < 2 or not np.all(np.isfinite(a)):
        raise ValueError("accel must hold at least 2 finite samples (m/s^2)")
    periods = spectrum_periods() if periods_s is None else np.asarray(periods_s, dtype=float).ravel()
    sd = np.empty(periods.size)
    for i, period in enumerate(periods):
        sd[i] = np.max(np.abs(_relative_displacement(a, float(period), damping, dt)))
    w = 2.0 * np.pi / periods
    return ResponseSpectrum(periods, float(damping), sd, w * sd, w * w * sd)


def spectrum_error(achieved, desired, dt: float, *, band_s: tuple[float, float] = SPECTRUM_BAND_S,
                   damping: float = 0.05, n_periods: int = 100) -> dict:
    """Relative error of the achieved motion's pseudo-acceleration spectrum against the desired one.

    Returns
    -------
    dict
        ``max_error_percent`` (largest ``|S_a,achieved - S_a,desired| / S_a,desired`` over the
        band, in percent), ``period_of_max_s``, ``mean_error_percent`` and the two spectra
        (``achieved``, ``desired``: :class:`ResponseSpectrum`).
    """
    periods = spectrum_periods(band_s, n_periods)
    got = response_spectrum(achieved, dt, periods, damping)
    want = response_spectrum(desired, dt, periods, damping)
    if np.any(want.sa <= 0):
        raise ValueError("the desired record has a zero spectral ordinate: give a non-zero record")
    rel = np.abs(got.sa - want.sa) / want.sa * 100.0
    i = int(np.argmax(rel))
    return {"max_error_percent": float(rel[i]), "period_of_max_s": float(periods[i]),
            "mean_error_percent": float(np.mean(rel)), "achieved": got, "desired": want}
