"""Acceleration tracking on a uniaxial shake table (the seed's chapter 8).

A shake table must reproduce a desired *acceleration* record, while its actuator runs in
displacement feedback for stability (Phillips & Spencer, NSEL report 028, 2011, ch. 8; Phillips,
Wierschem & Spencer, "Model-based multi-metric control of uniaxial shake tables", EESD 43(5),
681-699, 2014).  This module holds, in the step interface of :mod:`rths.controllers.base`:

* :func:`desired_motion`: the desired table motion of a record: the acceleration band-limited to
  the table's band and its exact double integral, the displacement (the classic displacement
  command, obtained with a high-pass that removes the drift of the double integration);
* :class:`DisplacementCommand`: the classic approach, the baseline: command that displacement
  through the displacement-controlled table;
* :func:`identify_table`: identification of the command-to-table-motion model from displacement
  *and* acceleration (each where it is well measured), reusing
  :mod:`rths.identification.siso`, in two stages: the table, then the payload's CSI
  pole-zero pairs;
* :class:`TableFeedforward`: the inverse of the identified model, ``u = G^-1(s) x_d``: a
  polynomial in ``s`` realised with ``x_d, v_d, a_d`` and backward differences of ``a_d`` (the
  inverse of the command-to-acceleration model ``s^2 G``), plus a stable strictly proper part
  whose poles are the payload's fixed-base modes (the zeros of ``G``: the control-structure
  interaction the inverse undoes);
* :class:`MultiMetricBlend`: complementary filters that blend the measured displacement (low
  frequencies) and acceleration (high frequencies) into one displacement-like deviation;
* :class:`ModelBasedTableControl`: feedforward plus LQG feedback
  (:func:`rths.controllers.model_based.design_lqg` on the identified model) acting on the
  multi-metric deviation (``metric="multi"``) or on the displacement alone (``metric="displacement"``).

Controllers take ``step(xd, xm, fm, vd, ad, am=...)``: the trial (desired displacement,
velocity, acceleration of the table) and the measurements (displacement, force, acceleration) at
the same sample, following the timing of :func:`rths.sites.loop.hybrid.run_hybrid`; their class
attribute ``uses_acceleration`` tells a loop to pass ``am``.  They are kept out of the RTHS
registry :data:`rths.controllers.base.CONTROLLERS` (they track an acceleration, not a
displacement): :data:`TABLE_CONTROLLERS` and :func:`make_table_controller` name them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import fft, signal

from rths.controllers.base import Controller, DiscreteSISO
from rths.controllers.model_based import design_lqg
from rths.identification.frequency_response import FrequencyResponse, h1_estimate
from rths.identification.siso import IdentifiedModel, continuous_response, fit_rational

__all__ = [
    "TableMotion", "desired_motion", "DisplacementCommand", "TableIdentification", "identify_table_from_record",
    "TableFeedforward", "MultiMetricBlend", "ModelBasedTableControl",
    "TABLE_CONTROLLERS", "make_table_controller",
]


# ---------------------------------------------------------------------------------------------
# the desired motion
# ---------------------------------------------------------------------------------------------
@dataclass
class TableMotion:
    """Desired table motion, sampled at ``dt``: ``x`` (m), ``v`` (m/s), ``a`` (m/s^2).

    ``a`` is the second derivative of ``x`` exactly (both come from one band-limited spectrum).
    """

    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    dt: float
    band_hz: tuple[float, float]

    @property
    def n(self) -> int:
        return int(self.x.size)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.n) * self.dt

    def scaled(self, factor: float) -> TableMotion:
        return TableMotion(self.x * factor, self.v * factor, self.a * factor, self.dt, self.band_hz)

    def peaks(self) -> dict:
        """Peak displacement, velocity and acceleration."""
        return {"x_m": float(np.max(np.abs(self.x))), "v_m_per_s": float(np.max(np.abs(self.v))),
                "a_m_per_s2": float(np.max(np.abs(self.a)))}


def _smoothstep(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``s = 10 t^3 - 15 t^4 + 6 t^5`` and its first two derivatives (zero at both ends)."""
    t = np.clip(tau, 0.0, 1.0)
    return (10 * t**3 - 15 * t**4 + 6 * t**5, 30 * t**2 - 60 * t**3 + 30 * t**4,
            60 * t - 180 * t**2 + 120 * t**3)


def desired_motion(accel, dt: float, band_hz: tuple[float, float] = (0.2, 30.0), *,
                   order: int = 4, taper_s: float = 1.0) -> TableMotion:
    """The desired table motion of a ground acceleration sampled at the loop period ``dt``.

    The acceleration is band-limited with the magnitude of a Butterworth band-pass applied forward
    and backward (zero phase: ``|H|^2``, ``order`` per edge) and integrated twice exactly,
    ``X(f) = -A(f) / (2 pi f)^2``, in a buffer padded with ``4 / band_hz[0]`` seconds of zeros at
    each end so that nothing wraps round.  The high-pass removes the drift a plain double
    integration would give (the classic displacement command of shake tables, Phillips & Spencer
    2011 §8.1).  Last, the displacement is multiplied by a C2 window rising over ``taper_s`` at
    both ends (``10 t^3 - 15 t^4 + 6 t^5``), and the velocity and acceleration are those of the
    windowed displacement, so that the motion starts and ends at rest and ``a = x''`` stays exact.

    Parameters
    ----------
    accel : array_like
        Ground acceleration (m/s^2) at the loop period (e.g. ``GroundMotion.resampled``), scaled.
    dt : float
    band_hz : (float, float)
        The table's band: high-pass and low-pass corners (Hz).
    order : int
        Butterworth order of each edge.
    taper_s : float
        Length of the end windows (s).
    """
    a = np.asarray(accel, dtype=float).ravel()
    lo, hi = (float(v) for v in band_hz)
    if not (0 < lo < hi < 0.5 / dt):
        raise ValueError(f"band_hz must satisfy 0 < low < high < Nyquist ({0.5 / dt} Hz), got {band_hz!r}")
    if a.size < 4 or not np.all(np.isfinite(a)):
        raise ValueError("accel must hold at least 4 finite samples (m/s^2)")
    n = a.size
    pad = int(np.ceil(4.0 / lo / dt))
    nfft = fft.next_fast_len(n + 2 * pad)
    f = fft.rfftfreq(nfft, dt)
    with np.errstate(divide="ignore"):
        h = 1.0 / (1.0 + (lo / f) ** (2 * order)) / (1.0 + (f / hi) ** (2 * order))
    h[0] = 0.0
    spec = fft.rfft(np.concatenate([np.zeros(pad), a, np.zeros(nfft - n - pad)])) * h
    w = 2 * np.pi * f
    w[0] = 1.0
    xs = -spec / w**2
    x = fft.irfft(xs, nfft)[pad:pad + n]
    v = fft.irfft(1j * w * xs, nfft)[pad:pad + n]
    acc = fft.irfft(spec, nfft)[pad:pad + n]
    m = int(min(round(taper_s / dt), n // 4))
    if m > 1:
        win, d1, d2 = (np.ones(n), np.zeros(n), np.zeros(n))
        s0, s1, s2 = _smoothstep(np.arange(m) / m)
        win[:m], d1[:m], d2[:m] = s0, s1 / (m * dt), s2 / (m * dt) ** 2
        win[n - m:], d1[n - m:], d2[n - m:] = s0[::-1], -s1[::-1] / (m * dt), s2[::-1] / (m * dt) ** 2
        x, v, acc = win * x, win * v + d1 * x, win * acc + 2 * d1 * v + d2 * x
    return TableMotion(x, v, acc, float(dt), (lo, hi))


# ---------------------------------------------------------------------------------------------
# the baseline
# ---------------------------------------------------------------------------------------------
class DisplacementCommand(Controller):
    """The classic shake-table control, the baseline: command the desired displacement.

    ``u = x_d``, the double-integrated, high-passed desired acceleration
    (:func:`desired_motion`), through the table's own displacement loop (Phillips & Spencer
    2011, §8.1).
    """

    name = "displacement-command"
    description = "classic shake-table control: command the double-integrated desired acceleration"
    uses_trial_derivatives = True
    uses_acceleration = True

    def reset(self) -> None:
        pass

    def step(self, xd, xm, fm, vd=None, ad=None, am=None):
        return xd


# ---------------------------------------------------------------------------------------------
# identification
# ---------------------------------------------------------------------------------------------
@dataclass
class TableIdentification:
    """The identified table model and the estimates it was fitted to."""

    model: IdentifiedModel
    displacement: FrequencyResponse    # x/u from the displacement sensor (continuous-time corrected)
    acceleration: FrequencyResponse    # a/u from the accelerometer
    combined: FrequencyResponse        # x/u from both, each weighted by its coherence
    u: np.ndarray
    xm: np.ndarray
    am: np.ndarray


def _coherence_weight(fr: FrequencyResponse) -> np.ndarray:
    g2 = np.clip(fr.coherence, 1e-6, 0.9999)
    return g2 / (1.0 - g2)


#: smallest damping ratio accepted for a zero of the model (its inverse has that pole)
MIN_ZERO_DAMPING = 2e-3


def _modes(poly) -> list[dict]:
    """Natural frequencies (Hz) and damping ratios of the complex roots of ``poly``."""
    roots = np.roots(poly) if len(poly) > 1 else np.zeros(0)
    return [{"f_hz": float(abs(r) / (2 * np.pi)), "zeta": float(-r.real / abs(r))}
            for r in roots if r.imag > 0]


def _minimum_phase(num) -> bool:
    zeros = np.roots(num) if len(num) > 1 else np.zeros(0)
    return bool(np.all(-zeros.real > MIN_ZERO_DAMPING * np.abs(zeros)))


def _fit_dipoles(resid: FrequencyResponse, count: int, band_hz: tuple[float, float]) -> list:
    """Up to ``count`` pole-zero pairs ``(s^2 + 2 z_z w_z s + w_z^2) / (s^2 + 2 z_p w_p s + w_p^2)
    (w_p / w_z)^2`` fitted one at a time to the residual ``resid``.

    Each is sought where the residual departs most from 1 (``|log R|``, magnitude and phase),
    fitted with :func:`fit_rational` of orders (2, 2) over -30 %/+40 % of that frequency, kept if
    both its frequencies lie in that band and its zero is well damped, and divided out before the
    next one is sought.
    """
    out = []
    part = resid.band(band_hz)
    for _ in range(count):
        if part.f_hz.size < 8:
            break
        f0 = float(part.f_hz[int(np.argmax(np.abs(np.log(part.response))))])
        local = (max(part.f_hz[0], 0.7 * f0), min(part.f_hz[-1], 1.4 * f0))
        try:
            pn, pd, _ = fit_rational(part, 2, 2, band_hz=local)
        except ValueError:
            break
        modes = _modes(pn) + _modes(pd)
        if (len(modes) != 2 or not _minimum_phase(pn)
                or not all(local[0] <= m["f_hz"] <= local[1] for m in modes)):
            break
        pn = pn * (pd[-1] / pn[-1])  # unit static gain: the table part keeps the DC gain
        out.append((pn, pd))
        dip = np.polyval(pn, 2j * np.pi * part.f_hz) / np.polyval(pd, 2j * np.pi * part.f_hz)
        part = FrequencyResponse(part.f_hz, part.response / dip, part.coherence, part.n_averages)
    return out


def identify_table_from_record(u: np.ndarray, xm: np.ndarray, am: np.ndarray, *, dt: float, payload_modes: int = 0,
                               table_orders: tuple[int, int] = (0, 5), amplitude: float = 0.3e-3,
                               band_hz: tuple[float, float] = (0.2, 100.0), duration_s: float = 80.0,
                               fit_band_hz: tuple[float, float] = (0.5, 60.0),
                               payload_band_hz: tuple[float, float] = (0.5, 20.0), seed: int = 0,
                               nperseg: int | None = None) -> TableIdentification:
    """The command-to-table-motion model from a band-limited white-noise record.

    The record comes from the lab (:func:`rths.sites.lab.identification.identify_table` runs the
    excitation ``u`` through the setup): ``xm[k]`` and ``am[k]`` are the table's displacement and acceleration at the end of the
    sample during which ``u[k]`` was held.  The H1 estimates (Bendat & Piersol, *Random Data*,
    4th ed., 2010, ch. 9) of ``xm`` and ``am`` against ``u``
    give ``x/u`` and ``a/u``; ``a/u / (j w)^2`` is a second estimate of ``x/u``, far better than the
    displacement one at high frequencies (the displacement there is tiny against its noise) and far
    worse at low ones.  The two are averaged with inverse-variance weights ``gamma^2 / (1 -
    gamma^2)`` (Bendat & Piersol, *Random Data*, 4th ed., eq. 9.90).

    The fit has two stages.  The table (servo-valve, chamber, platform with the payload's mass)
    is fitted with ``table_orders`` over ``fit_band_hz``
    (:func:`rths.identification.siso.fit_rational`); the payload's control-structure
    interaction is a narrow pole-zero pair (dipole) per payload mode, the zero at its fixed-base
    frequency (Dyke et al. 1995), too narrow for that fit to place, so the second stage fits the
    residual ``H / G_table`` with up to ``payload_modes`` dipoles over ``payload_band_hz``, one at
    a time where the residual departs most from 1.  The product is the model; ``s^2 G(s)`` is
    the command-to-acceleration model.  A dipole whose fit does not lie around the frequency it
    was sought at, or whose zero is not well damped, is not kept (``meta["payload"]["found"]``
    counts those kept): the feedback then covers that part of the payload.

    Parameters
    ----------
    u, xm, am : (N,) arrays
        The command and the measured table displacement and acceleration.
    dt : float
    payload_modes : int
        Payload modes to fit as dipoles (the payload's floors; 0 for the bare table).
    table_orders : (int, int)
        Numerator and denominator orders of the table part (servo-valve 2, chamber 1, platform 2).
    amplitude, band_hz, duration_s, seed
        The excitation (recorded in the model's ``meta``; ``band_hz`` also bounds the noise
        estimate).
    fit_band_hz : (float, float)
        Band of the table fit, declared the model's trusted band.
    payload_band_hz : (float, float)
        Band of the dipole fit.
    nperseg : int, optional
        Welch segment (default 8 s of samples: 0.125 Hz resolution, enough for 2 %-damped
        payload modes).
    """
    if not (isinstance(payload_modes, (int, np.integer)) and payload_modes >= 0):
        raise ValueError(f"payload_modes must be a non-negative integer, got {payload_modes!r}")
    u, xm, am = (np.asarray(v, dtype=float) for v in (u, xm, am))
    fs = 1.0 / dt
    nperseg = int(min(round(8 * fs), u.size // 8)) if nperseg is None else int(nperseg)
    hx = continuous_response(h1_estimate(u, xm, fs, nperseg=nperseg), dt)
    ha = continuous_response(h1_estimate(u, am, fs, nperseg=nperseg), dt)
    jw2 = (2j * np.pi * hx.f_hz) ** 2
    wx, wa = _coherence_weight(hx), _coherence_weight(ha)
    both = (wx * hx.response + wa * ha.response / jw2) / (wx + wa)
    wsum = wx + wa
    combined = FrequencyResponse(hx.f_hz, both, wsum / (1.0 + wsum), hx.n_averages)
    num, den, _ = fit_rational(combined, *table_orders, band_hz=fit_band_hz)
    meta_payload: dict | str = "none"
    if payload_modes:
        table_part = IdentifiedModel(num=num, den=den)
        resid = FrequencyResponse(combined.f_hz, combined.response / table_part.frequency_response(combined.f_hz),
                                  combined.coherence, combined.n_averages)
        dipoles = _fit_dipoles(resid, payload_modes, payload_band_hz)
        meta_payload = {"dipoles": [{"pole": _modes(pd)[0], "zero": _modes(pn)[0]} for pn, pd in dipoles],
                        "found": len(dipoles)}
        for pn, pd in dipoles:
            num, den = np.polymul(num, pn), np.polymul(den, pd)
        num, den = num / den[0], den / den[0]
    f_fit = combined.band(fit_band_hz)
    g = np.polyval(num, 2j * np.pi * f_fit.f_hz) / np.polyval(den, 2j * np.pi * f_fit.f_hz)
    err = g / f_fit.response
    noise = {"x": _noise_rms(xm, u, fs, nperseg, band_hz), "a": _noise_rms(am, u, fs, nperseg, band_hz)}
    model = IdentifiedModel(
        num=num, den=den, band_hz=tuple(fit_band_hz), noise_rms=noise, dt=dt,
        meta={"output": "table displacement, from displacement and acceleration",
              "signal": "blwn", "amplitude": amplitude, "band_hz": list(band_hz),
              "duration_s": duration_s, "table_orders": list(table_orders),
              "payload_modes": int(payload_modes), "payload": meta_payload,
              "orders": [len(num) - 1, len(den) - 1], "seed": seed, "nperseg": nperseg,
              "fit_max_error_db": float(np.max(np.abs(20 * np.log10(np.abs(err))))),
              "fit_max_error_deg": float(np.max(np.abs(np.degrees(np.angle(err)))))})
    return TableIdentification(model, hx, ha, combined, u, xm, am)


def _noise_rms(y: np.ndarray, u: np.ndarray, fs: float, nperseg: int, band_hz) -> float:
    """Sensor-noise RMS from the incoherent output spectrum above the excitation band."""
    kw = {"fs": fs, "nperseg": nperseg, "noverlap": nperseg // 2}
    f, pyy = signal.welch(y, **kw)
    _, coh = signal.coherence(u, y, **kw)
    above = f > 1.5 * band_hz[1]
    density = np.median(((1.0 - coh) * pyy)[above] if np.count_nonzero(above) > 8 else pyy[1:])
    return float(np.sqrt(density * fs / 2.0))


# ---------------------------------------------------------------------------------------------
# model-based feedforward
# ---------------------------------------------------------------------------------------------
#: backward-difference weights of the 1st to 4th derivative, second-order accurate
_BACKWARD = (np.array([1.5, -2.0, 0.5]),
             np.array([2.0, -5.0, 4.0, -1.0]),
             np.array([2.5, -9.0, 12.0, -7.0, 1.5]),
             np.array([3.0, -14.0, 26.0, -24.0, 11.0, -2.0]))


class TableFeedforward:
    """The inverse of the identified model: ``u_ff = G^-1(s) x_d`` in the step interface.

    ``G = N/D`` (with the zero-order hold's half-sample delay, as ``1 / (1 + s T/2)``) is inverted
    by polynomial division, ``D (1 + sT/2) / N = Q(s) + R(s)/N(s)`` (Carrion & Spencer 2007;
    Phillips & Spencer 2013 write the all-pole case).  ``Q(s) x_d = sum q_i x_d^(i)`` is realised
    with the trial ``x_d, v_d, a_d`` and second-order backward differences of ``a_d`` for the
    higher derivatives: the inverse of the command-to-acceleration model ``s^2 G`` applied to the
    desired acceleration.  ``R/N`` (strictly proper, its poles the zeros of ``G``: the payload's
    fixed-base modes) is discretised with Tustin and driven by ``x_d``.

    Parameters
    ----------
    model : IdentifiedModel
    dt : float
    """

    def __init__(self, model: IdentifiedModel, dt: float) -> None:
        num = np.trim_zeros(np.asarray(model.num, dtype=float), "f")
        den = np.polymul(np.asarray(model.den, dtype=float), [dt / 2.0, 1.0])
        if not _minimum_phase(num):
            raise ValueError("the model has zeros in the right half plane or barely damped ones: its "
                             "inverse would be unstable or ring; identify again (longer record, other orders)")
        q, r = np.polydiv(den, num)
        self.q = q[::-1].copy()  # q_0 .. q_n (ascending powers of s)
        if q.size - 1 > 2 + len(_BACKWARD):
            raise ValueError(f"the inverse needs derivatives up to order {q.size - 1}; at most "
                             f"{2 + len(_BACKWARD)} are realised: fit a model of lower relative degree")
        r = np.trim_zeros(r, "f")
        self.rest = None
        if r.size and np.any(r != 0):
            b, a = signal.bilinear(r, num, fs=1.0 / dt)
            self.rest = DiscreteSISO(b, a)
        # q_2 a_d + sum_i q_i (backward difference of order i - 2 of a_d): one FIR on a_d's history
        taps = np.zeros(max(w.size for w in _BACKWARD))
        if self.q.size > 2:
            taps[0] = self.q[2]
        for i in range(3, self.q.size):
            w = _BACKWARD[i - 3]
            taps[:w.size] += self.q[i] * w / dt ** (i - 2)
        self.taps = [float(v) for v in taps]
        self._q0 = float(self.q[0])
        self._q1 = float(self.q[1]) if self.q.size > 1 else 0.0
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        self._a = [0.0] * len(self.taps)
        if self.rest is not None:
            self.rest.reset()

    def step(self, xd: float, vd: float, ad: float) -> float:
        """``u_ff`` for the desired displacement, velocity and acceleration of this sample."""
        h = self._a
        h.pop()
        h.insert(0, ad)
        t = self.taps
        u = self._q0 * xd + self._q1 * vd + (t[0] * h[0] + t[1] * h[1] + t[2] * h[2] + t[3] * h[3]
                                             + t[4] * h[4] + t[5] * h[5])
        if self.rest is not None:
            u += self.rest.step(xd)
        return u


# ---------------------------------------------------------------------------------------------
# multi-metric blend and the model-based controller
# ---------------------------------------------------------------------------------------------
class MultiMetricBlend:
    """Complementary filters: displacement below ``crossover_hz``, acceleration above it.

    ``e = H_L(s) e_x + F(s) e_a`` with, for ``order = m``,

        H_L = (w^m + m w^(m-1) s) / (s + w)^m,      F = H_H / s^2 = ((s + w)^m - w^m - m w^(m-1) s) / (s^2 (s + w)^m),

    ``H_L + H_H = 1``: with ``e_a = s^2 e_x`` the blend is ``e_x`` exactly, so the model of the
    displacement serves the feedback, while the displacement sensor's noise is low-passed (``H_L``
    falls as ``s^-(m-1)``, and the displacement noise turned into acceleration grows as ``s^2``) and
    the accelerometer carries the high frequencies (Phillips, Wierschem & Spencer 2014: "displacement
    at low frequencies, acceleration at high ones").  ``H_H`` vanishes as ``s^2`` at DC, so
    ``F`` is proper; a constant accelerometer offset ``d`` shifts the blend by ``F(0) d =
    m (m - 1) d / (2 w^2)`` (0.4 mm for 0.01 m/s^2 at 2 Hz, ``m = 4``).  Both filters are
    discretised with Tustin, which keeps them complementary.

    Parameters
    ----------
    dt : float
    crossover_hz : float
        ``w / 2 pi``.
    order : int
        ``m >= 3`` (``m = 3``: ``H_L`` falls as ``s^-2``).
    """

    def __init__(self, dt: float, crossover_hz: float = 2.0, order: int = 4) -> None:
        if not 0 < crossover_hz < 0.5 / dt:
            raise ValueError(f"crossover_hz must be between 0 and the Nyquist frequency, got {crossover_hz!r}")
        if not (isinstance(order, (int, np.integer)) and order >= 3):
            raise ValueError(f"order must be an integer >= 3, got {order!r}")
        w = 2 * np.pi * crossover_hz
        m = int(order)
        den = np.poly(np.full(m, -w))  # (s + w)^m
        low = np.zeros(m + 1)
        low[-1], low[-2] = w**m, m * w ** (m - 1)
        high = den - low  # = s^2 (...)
        self.low_tf = (low, den)
        self.acc_tf = (high[:-2], den)
        fs = 1.0 / dt
        self.low = DiscreteSISO(*signal.bilinear(*self.low_tf, fs=fs))
        self.acc = DiscreteSISO(*signal.bilinear(*self.acc_tf, fs=fs))
        self.crossover_hz, self.order, self.dt = float(crossover_hz), m, float(dt)

    def reset(self) -> None:
        self.low.reset()
        self.acc.reset()

    def step(self, ex: float, ea: float) -> float:
        return self.low.step(ex) + self.acc.step(ea)

    def noise_rms(self, sigma_x: float, sigma_a: float, n_freq: int = 20000) -> float:
        """RMS of the blend of white sensor noises of RMS ``sigma_x`` and ``sigma_a`` (at ``dt``)."""
        w = np.linspace(0.0, np.pi, n_freq)
        _, hl = signal.freqz(self.low.b, self.low.a, w)
        _, ha = signal.freqz(self.acc.b, self.acc.a, w)
        return float(np.sqrt(sigma_x**2 * np.mean(np.abs(hl) ** 2) + sigma_a**2 * np.mean(np.abs(ha) ** 2)))


class ModelBasedTableControl(Controller):
    """Model-based acceleration tracking with multi-metric feedback (Phillips et al. 2014).

    ``u = G^-1 x_d + K_LQG(e)``: the feedforward :class:`TableFeedforward` and an LQG
    regulator (:func:`rths.controllers.model_based.design_lqg`, on the same identified model)
    acting on the deviation ``e`` from the desired motion: with ``metric="multi"`` the
    :class:`MultiMetricBlend` of the displacement and acceleration deviations, with
    ``metric="displacement"`` the displacement deviation alone, with ``feedback=False`` none.

    Parameters
    ----------
    dt : float
    model : IdentifiedModel
        From :func:`identify_table`.
    metric : {"multi", "displacement"}
    feedback : bool
    crossover_hz : float
        Crossover of the complementary filters.
    **lqg
        Options of :func:`design_lqg` (``shaping_hz``, ``integral_hz``, ``q_error``,
        ``r_effort``, ``process_rms``).
    """

    name = "model-based-mm"
    description = "model-based FF (inverse of the identified table) + LQG on the multi-metric deviation"
    uses_trial_derivatives = True
    uses_acceleration = True
    needs_model = True

    def __init__(self, dt: float, model: IdentifiedModel | None = None, *, metric: str = "multi",
                 feedback: bool = True, crossover_hz: float = 2.0, blend_order: int = 4, **lqg) -> None:
        super().__init__(dt)
        if not isinstance(model, IdentifiedModel):
            raise ValueError("model must be an IdentifiedModel from rths.controllers.shake_table.identify_table")
        if metric not in ("multi", "displacement"):
            raise ValueError(f"metric must be 'multi' or 'displacement', got {metric!r}")
        self.model, self.metric = model, metric
        self.ff = TableFeedforward(model, self.dt)
        self.blend = MultiMetricBlend(self.dt, crossover_hz, blend_order) if metric == "multi" else None
        self.fb = None
        if feedback:
            noise = dict(model.noise_rms)
            if self.blend is not None:
                noise["x"] = self.blend.noise_rms(noise.get("x", 1.6e-5), noise.get("a", 1e-3))
            self.fb = design_lqg(replace(model, noise_rms=noise), self.dt, **lqg)
        self.reset()

    def reset(self) -> None:
        self.ff.reset()
        if self.blend is not None:
            self.blend.reset()
        if self.fb is not None:
            self.fb.reset()

    def step(self, xd, xm, fm, vd=None, ad=None, am=None):
        if vd is None or ad is None:
            raise ValueError("the shake-table controller needs the desired velocity and acceleration (vd, ad)")
        u = self.ff.step(xd, vd, ad)
        if self.fb is not None:
            ex = xm - xd
            if self.blend is not None:
                if am is None:
                    raise ValueError("multi-metric feedback needs the measured table acceleration (am)")
                ex = self.blend.step(ex, am - ad)
            u += self.fb.step(ex)
        return u


#: shake-table controllers by name: ``factory(dt, model=None, **options)``
TABLE_CONTROLLERS = {
    "displacement-command": lambda dt, model=None, **kw: DisplacementCommand(dt),
    "model-based-ff": lambda dt, model=None, **kw: ModelBasedTableControl(dt, model, feedback=False, **kw),
    "model-based-fb": lambda dt, model=None, **kw: ModelBasedTableControl(dt, model, metric="displacement", **kw),
    "model-based-mm": lambda dt, model=None, **kw: ModelBasedTableControl(dt, model, metric="multi", **kw),
}


def make_table_controller(name: str, dt: float, model: IdentifiedModel | None = None, **options) -> Controller:
    """The shake-table controller called ``name`` (see :data:`TABLE_CONTROLLERS`)."""
    if name not in TABLE_CONTROLLERS:
        raise ValueError(f"unknown shake-table controller {name!r}; choose one of: {', '.join(TABLE_CONTROLLERS)}")
    return TABLE_CONTROLLERS[name](dt, model=model, **options)
