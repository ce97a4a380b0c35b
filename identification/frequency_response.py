"""Frequency-response estimates from sampled input/output records, and equivalent delays.

The estimator is the classical H1 estimate (Bendat & Piersol, *Random Data*, 4th ed., 2010,
ch. 9): with Welch-averaged auto- and cross-spectra::

    H1(f) = G_uy(f) / G_uu(f),        gamma^2(f) = |G_uy|^2 / (G_uu G_yy),

which is unbiased when the noise is on the output only (sensor noise in a transfer-system test)
and whose coherence ``gamma^2`` tells where the estimate can be trusted.  The same estimate of
``x_m / x_d`` gives the frequency-domain tracking of an actuator controller (Phillips & Spencer,
*Model-based servo-hydraulic control for real-time hybrid simulation*, NSEL report 028, 2011,
section 6.4): magnitude in dB, phase in degrees and the equivalent time delay, the slope of the
phase (Chen & Ricles 2009 use the same definition for their delay estimates).

Computation only; the figures are drawn by :mod:`rths.analysis.plots`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

__all__ = [
    "FrequencyResponse",
    "h1_estimate",
    "tracking_response",
    "equivalent_delay",
    "phase_delay",
    "sine_response",
]


@dataclass
class FrequencyResponse:
    """A sampled frequency response with its coherence.

    Attributes
    ----------
    f_hz : ndarray
        Frequencies in Hz, increasing.
    response : ndarray of complex
        Complex response at ``f_hz``.
    coherence : ndarray or None
        Magnitude-squared coherence in [0, 1] (None for a model's exact response).
    n_averages : int
        Number of Welch segments averaged (0 for a model).
    """

    f_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray | None = None
    n_averages: int = 0

    def magnitude_db(self) -> np.ndarray:
        """Magnitude in dB, ``20 log10 |H|``."""
        return 20.0 * np.log10(np.abs(self.response))

    def phase_deg(self) -> np.ndarray:
        """Unwrapped phase in degrees, anchored so that the lowest frequency lies in (-180, 180]."""
        return np.degrees(np.unwrap(np.angle(self.response)))

    def band(self, band_hz: tuple[float, float]) -> FrequencyResponse:
        """The part of the response with ``band_hz[0] <= f <= band_hz[1]``."""
        lo, hi = _check_band(band_hz, "band_hz")
        sel = (self.f_hz >= lo) & (self.f_hz <= hi)
        coh = None if self.coherence is None else self.coherence[sel]
        return FrequencyResponse(self.f_hz[sel], self.response[sel], coh, self.n_averages)

    def to_dict(self) -> dict:
        """Plain lists for JSON: f_hz, magnitude_db, phase_deg and coherence."""
        out = {
            "f_hz": self.f_hz.tolist(),
            "magnitude_db": self.magnitude_db().tolist(),
            "phase_deg": self.phase_deg().tolist(),
        }
        if self.coherence is not None:
            out["coherence"] = self.coherence.tolist()
        return out


def _check_band(band_hz, field: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in band_hz)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be two frequencies (low, high) in Hz, got {band_hz!r}") from None
    if not (0.0 <= lo < hi):
        raise ValueError(f"{field} must satisfy 0 <= low < high, got {band_hz!r}")
    return lo, hi


def h1_estimate(
    u,
    y,
    fs: float,
    *,
    nperseg: int | None = None,
    band_hz: tuple[float, float] | None = None,
    window: str = "hann",
) -> FrequencyResponse:
    """H1 estimate of the frequency response from ``u`` to ``y`` with its coherence.

    Parameters
    ----------
    u, y : array_like
        Input and output records of equal length, sampled at ``fs``.
    fs : float
        Sampling rate in Hz.
    nperseg : int, optional
        Welch segment length in samples (default: ``fs`` samples, i.e. 1 Hz resolution, or the
        record length divided by 8 if shorter).  50 % overlap.
    band_hz : (float, float), optional
        Keep only this band.
    window : str
        Welch window.

    Returns
    -------
    FrequencyResponse
        ``response = G_uy / G_uu`` and ``coherence = |G_uy|^2 / (G_uu G_yy)``.

    Notes
    -----
    Bendat & Piersol (2010), eqs. 9.65 and 9.86; ``scipy.signal.csd(u, y)`` returns
    ``conj(U) Y``, so the ratio is the input-to-output response.
    """
    u = np.asarray(u, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if u.shape != y.shape:
        raise ValueError(f"u and y must have the same length, got {u.size} and {y.size}")
    if not fs > 0:
        raise ValueError(f"fs must be a positive sampling rate in Hz, got {fs!r}")
    if nperseg is None:
        nperseg = int(min(round(fs), max(u.size // 8, 16)))
    nperseg = int(nperseg)
    if nperseg < 16 or nperseg > u.size:
        raise ValueError(
            f"nperseg must be between 16 and the record length {u.size}, got {nperseg}; "
            "use a longer record or a shorter segment"
        )
    if not np.any(u - u.mean()):
        raise ValueError("u is constant: an excitation is needed to estimate a frequency response")
    kw = {"fs": fs, "window": window, "nperseg": nperseg, "noverlap": nperseg // 2, "detrend": "constant"}
    f, puy = signal.csd(u, y, **kw)
    _, puu = signal.welch(u, **kw)
    _, coh = signal.coherence(u, y, **kw)
    keep = (f > 0) & (puu > 0)
    n_avg = 1 + (u.size - nperseg) // (nperseg - nperseg // 2)
    fr = FrequencyResponse(f[keep], puy[keep] / puu[keep], coh[keep], n_avg)
    return fr.band(band_hz) if band_hz is not None else fr


def tracking_response(
    xd, xm, fs: float, *, band_hz: tuple[float, float] | None = None, nperseg: int | None = None
) -> FrequencyResponse:
    """Frequency-domain tracking ``x_m / x_d`` of an actuator (Phillips & Spencer 2011, §6.4).

    A perfect tracker has 0 dB and 0 degrees; the slope of the phase is the equivalent delay
    (:func:`equivalent_delay`).
    """
    return h1_estimate(xd, xm, fs, nperseg=nperseg, band_hz=band_hz)


def equivalent_delay(
    fr: FrequencyResponse,
    band_hz: tuple[float, float] | None = None,
    *,
    min_coherence: float = 0.0,
) -> float:
    """Equivalent time delay in seconds: the least-squares slope of the phase over a band.

    Fits ``phase(f) = -2 pi f tau`` (a line through the origin) to the unwrapped phase,
    weighting each frequency by ``gamma^2 / (1 - gamma^2)`` (the inverse variance of the H1
    phase, Bendat & Piersol 2010 eq. 9.90) when the coherence is known.  Positive: a lag.

    Parameters
    ----------
    fr : FrequencyResponse
        The response (e.g. ``x_m / x_d`` of a tracking test, or a model's response).
    band_hz : (float, float), optional
        Band to fit (default: the whole response).
    min_coherence : float
        Ignore frequencies whose coherence is below this value.
    """
    part = fr.band(band_hz) if band_hz is not None else fr
    if part.f_hz.size == 0:
        raise ValueError(f"band_hz {band_hz!r} holds no frequency of the response")
    phase = np.unwrap(np.angle(part.response))
    # anchor the unwrapped phase near zero at the lowest frequency of the band
    phase -= 2.0 * np.pi * np.round(phase[0] / (2.0 * np.pi))
    w = np.ones_like(part.f_hz)
    if part.coherence is not None:
        g2 = np.clip(part.coherence, 0.0, 0.9999)
        w = g2 / (1.0 - g2)
        w[part.coherence < min_coherence] = 0.0
    if not np.any(w > 0):
        raise ValueError(f"no frequency in band {band_hz!r} has coherence >= {min_coherence}")
    omega = 2.0 * np.pi * part.f_hz
    return float(-np.sum(w * omega * phase) / np.sum(w * omega**2))


def phase_delay(fr: FrequencyResponse) -> np.ndarray:
    """Phase delay ``-phase / (2 pi f)`` in seconds at each frequency."""
    phase = np.unwrap(np.angle(fr.response))
    phase -= 2.0 * np.pi * np.round(phase[0] / (2.0 * np.pi))
    return -phase / (2.0 * np.pi * fr.f_hz)


def sine_response(u, y, fs: float, f_hz: float) -> complex:
    """Response ``y/u`` at one frequency by least-squares projection on ``cos`` and ``sin``.

    For sine tests (no window leakage): fits ``a cos(wt) + b sin(wt) + c`` to both records and
    returns the ratio of the complex amplitudes ``a - j b``.
    """
    u = np.asarray(u, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if u.shape != y.shape:
        raise ValueError(f"u and y must have the same length, got {u.size} and {y.size}")
    t = np.arange(u.size) / fs
    w = 2.0 * np.pi * f_hz
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t)])
    cu, *_ = np.linalg.lstsq(basis, u, rcond=None)
    cy, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(cy[0] - 1j * cy[1]) / complex(cu[0] - 1j * cu[1])
