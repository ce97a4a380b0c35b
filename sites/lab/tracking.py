"""Tracking tests: predefined trajectories run through an experimental setup with a controller.

The tests of Phillips & Spencer, *Model-based servo-hydraulic control for real-time hybrid
simulation*, NSEL report 028 (2011), sections 6.4-6.5: the actuator follows a known desired
displacement (no numerical substructure in the loop) and the controller is judged in the time
domain (NRMS and peak error, delay) and in the frequency domain (``x_m / x_d``: magnitude, phase,
equivalent delay).

Timing is that of the hybrid loop (:mod:`rths.sites.loop.hybrid`): at sample ``k`` the controller
gets ``x_d[k]`` and the measurement taken at the end of the previous sample, and the pair
``(x_d[k], x_m[k])`` recorded is compared by the criteria.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rths.analysis.criteria import nrms, peak_error, tracking_delay
from rths.identification.frequency_response import FrequencyResponse, equivalent_delay, sine_response, tracking_response
from rths.sites.loop.hybrid import HybridResult, run_hybrid
from rths.sites.loop.local import LocalSite
from rths.structures.substructure import PrescribedTrajectory

__all__ = ["Trajectory", "trajectory", "TrackingResult", "run_tracking", "tracking_metrics", "SIGNALS"]

#: the predefined trajectory kinds
SIGNALS = ("sine", "chirp", "blwn", "record")


@dataclass
class Trajectory:
    """A desired displacement with its velocity and acceleration, sampled at ``dt``."""

    dt: float
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    kind: str
    band_hz: tuple

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.x.size) * self.dt


def _taper(n: int, dt: float, ramp_s: float) -> np.ndarray:
    m = int(min(ramp_s / dt, n // 4))
    w = np.ones(n)
    if m > 0:
        r = 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
        w[:m], w[n - m:] = r, r[::-1]
    return w


def trajectory(kind: str, *, dt: float, amplitude: float = 1.0e-3, freq_hz: float = 2.0,
               band_hz: tuple[float, float] = (0.1, 20.0), duration_s: float = 20.0, seed: int = 0,
               record=None, case: int = 1) -> Trajectory:
    """Build a predefined desired trajectory.

    Parameters
    ----------
    kind : {"sine", "chirp", "blwn", "record"}
        A sine of ``freq_hz``; a logarithmic chirp over ``band_hz``; band-limited white noise over
        ``band_hz`` (``amplitude`` is its RMS); or the floor-1 displacement of the benchmark
        reference structure ``case`` under the ground motion ``record`` (exact linear response).
    dt : float
        Sample period.
    amplitude : float
        Peak (sine, chirp) or RMS (blwn) in metres; ignored for ``record``.
    duration_s : float
        Length (sine, chirp, blwn); 1-s cosine ramps at both ends (sine, chirp).
    record : rths.structures.ground_motion.GroundMotion, optional
        Scaled ground motion for ``kind="record"``.
    """
    from rths.identification.siso import band_limited_white_noise, chirp

    if kind not in SIGNALS:
        raise ValueError(f"signal must be one of {', '.join(SIGNALS)}, got {kind!r}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    if kind == "record":
        if record is None:
            raise ValueError("signal 'record' needs a ground motion: pass --record elcentro or a file")
        from rths.structures.benchmark import vrths_case
        from rths.structures.response import exact_response

        bc = vrths_case(case)
        ref = bc.partition.reference
        ag = record.resampled(1.0 / dt).accel
        x = exact_response(ref.M, ref.C, ref.K, -ref.M @ bc.iota, ag, dt)[:, 0]
        band = (0.2, 10.0)  # where earthquake floor responses carry their energy
    else:
        if not duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {duration_s!r}")
        if not amplitude > 0:
            raise ValueError(f"amplitude must be positive metres, got {amplitude!r}")
        n = int(round(duration_s / dt))
        t = np.arange(n) * dt
        if kind == "sine":
            if not 0 < freq_hz < 0.5 / dt:
                raise ValueError(f"freq_hz must be between 0 and the Nyquist frequency, got {freq_hz!r}")
            x = amplitude * np.sin(2 * np.pi * freq_hz * t) * _taper(n, dt, 1.0)
            band = (0.5 * freq_hz, 1.5 * freq_hz)
        elif kind == "chirp":
            x = chirp(amplitude, band_hz, duration_s, dt)
            band = tuple(band_hz)
        else:
            x = band_limited_white_noise(amplitude, band_hz, duration_s, dt, seed)
            band = tuple(band_hz)
    v = np.gradient(x, dt)
    a = np.gradient(v, dt)
    return Trajectory(dt, x, v, a, kind, tuple(float(b) for b in band))


#: the record of a tracking test is that of the hybrid loop (``xd``, ``xm``, ``fm``, ``u``,
#: ``sensor_error``, ``void``, ``void_reason``)
TrackingResult = HybridResult


def run_tracking(controller, setup, traj: Trajectory, *, progress: bool = False) -> TrackingResult:
    """Run ``traj`` through ``setup`` with ``controller`` (both reset here) in the hybrid loop.

    The trajectory stands in for the numerical substructure (it ignores the measured force);
    the run stops if it turns void.
    """
    numerical = PrescribedTrajectory(traj.x, traj.dt, traj.v, traj.a)
    bar = None
    callback = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=traj.x.size, desc="track", unit="sample", unit_scale=True, mininterval=0.5)

        def callback(k, n):  # noqa: ARG001
            bar.update(k + 1 - bar.n)
    try:
        return run_hybrid(numerical, LocalSite(controller, setup), progress=callback)
    finally:
        if bar is not None:
            bar.close()


def tracking_metrics(res: TrackingResult, band_hz: tuple[float, float], *,
                     nperseg: int | None = None, min_coherence: float = 0.8,
                     sine_hz: float | None = None) -> tuple[dict, FrequencyResponse]:
    """Time- and frequency-domain tracking figures.

    The frequency-domain figures use the frequencies of ``band_hz`` whose coherence is at least
    ``min_coherence`` (where the trajectory carries energy above the sensor noise).  For a sine
    test give ``sine_hz``: the response at that frequency is then also computed by projection
    (``sine_magnitude_db``, ``sine_phase_deg``, ``sine_delay_ms``), free of window leakage.

    Returns
    -------
    metrics : dict
        ``nrms_percent`` (J2), ``peak_percent`` (J3), ``delay_ms`` (J1's cross-correlation lag, searched up to 100 ms),
        ``nrms_floor_percent`` (the same NRMS for the sensor error alone, when known),
        ``equivalent_delay_ms`` (phase slope of ``x_m/x_d`` over ``band_hz``),
        ``magnitude_db_mean`` / ``_max_abs`` and ``phase_deg_max_abs`` over the band.
    fr : FrequencyResponse
        ``x_m / x_d``.
    """
    dt = res.dt
    xd, xm = res.xd, res.xm
    err = xm - xd
    m = {
        "samples": int(xd.size),
        "void": res.void,
        "nrms_percent": nrms(err, xd),
        "peak_percent": peak_error(err, xd),
        # J1's cross-correlation lag, searched up to 100 ms (J1 itself stops at 50 samples)
        "delay_ms": 1e3 * tracking_delay(xd, xm, dt, max_lag=int(round(0.1 / dt))),
    }
    if res.sensor_error is not None and res.sensor_error.size == xd.size:
        m["nrms_floor_percent"] = nrms(res.sensor_error, xd)
    fs = 1.0 / dt
    if nperseg is None:
        nperseg = int(min(4 * fs, max(xd.size // 8, 64)))
    fr = tracking_response(xd, xm, fs, nperseg=nperseg)
    part = fr.band(band_hz)
    good = part.coherence >= min_coherence
    part = FrequencyResponse(part.f_hz[good], part.response[good], part.coherence[good], part.n_averages)
    if part.f_hz.size:
        mag = part.magnitude_db()
        ph = part.phase_deg()
        ph -= 360.0 * np.round(ph[0] / 360.0)
        m.update(
            band_hz=list(band_hz),
            equivalent_delay_ms=1e3 * equivalent_delay(part),
            magnitude_db_mean=float(np.mean(mag)),
            magnitude_db_max_abs=float(np.max(np.abs(mag))),
            phase_deg_max_abs=float(np.max(np.abs(ph))),
        )
    if sine_hz is not None:
        h = sine_response(xd, xm, fs, sine_hz)
        m.update(sine_hz=sine_hz, sine_magnitude_db=float(20 * np.log10(abs(h))),
                 sine_phase_deg=float(np.degrees(np.angle(h))),
                 sine_delay_ms=float(-1e3 * np.angle(h) / (2 * np.pi * sine_hz)))
    if res.void:
        m["void_reason"] = res.void_reason
    return m, fr
