"""Response spectra (Nigam & Jennings 1969) against scipy's lsim and closed forms."""

import numpy as np
import pytest
from scipy import signal

from rths.analysis.response_spectrum import (
    _relative_displacement,
    nigam_jennings,
    response_spectrum,
    spectrum_error,
    spectrum_periods,
)


def sdof_lsim(a, dt, period, zeta):
    """u'' + 2 zeta w u' + w^2 u = -a, the input linear between samples (lsim's interp=True)."""
    w = 2 * np.pi / period
    sys = signal.StateSpace([[0, 1], [-w * w, -2 * zeta * w]], [[0], [-1]], [[1, 0]], [[0]])
    _, u, _ = signal.lsim(sys, a, np.arange(a.size) * dt, interp=True)
    return u


def test_recurrence_matches_lsim_sample_by_sample():
    rng = np.random.default_rng(0)
    dt = 0.01
    a = rng.standard_normal(3000)  # a rough record: exactness must not depend on smoothness
    for period, zeta in ((0.1, 0.05), (1.0, 0.02), (7.0, 0.05), (0.3, 0.0)):
        A, B = nigam_jennings(period, zeta, dt)
        s = np.zeros(2)
        u = [0.0]
        for i in range(a.size - 1):
            s = A @ s + B @ a[i:i + 2]
            u.append(s[0])
        ref = sdof_lsim(a, dt, period, zeta)
        assert np.max(np.abs(np.array(u) - ref)) < 1e-9 * np.max(np.abs(ref))


def test_spectrum_matches_lsim_peaks():
    rng = np.random.default_rng(1)
    dt = 0.005
    a = signal.sosfilt(signal.butter(2, [0.3, 15], "bandpass", fs=1 / dt, output="sos"),
                       rng.standard_normal(4000))
    a[0] = 0.7  # the first sample need not be zero: the oscillators start at rest anyway
    periods = np.array([0.12, 0.5, 1.3, 4.0])
    sp = response_spectrum(a, dt, periods, 0.05)
    for T, sd in zip(periods, sp.sd):
        assert sd == pytest.approx(np.max(np.abs(sdof_lsim(a, dt, T, 0.05))), rel=1e-9)
    w = 2 * np.pi / periods
    assert np.allclose(sp.sa, w * w * sp.sd) and np.allclose(sp.sv, w * sp.sd)


def test_harmonic_steady_state_closed_form():
    """a = a0 sin(W t): steady |u| = a0 / sqrt((w^2 - W^2)^2 + (2 zeta w W)^2) (Chopra §3.2)."""
    dt, zeta, a0, f = 1 / 200, 0.05, 2.0, 1.5
    t = np.arange(0, 120, dt)
    a = a0 * np.sin(2 * np.pi * f * t)
    W = 2 * np.pi * f
    sp = response_spectrum(a, dt, [0.2, 0.5, 2.0], zeta)
    for T, sd in zip((0.2, 0.5, 2.0), sp.sd):
        w = 2 * np.pi / T
        steady = a0 / np.hypot(w * w - W * W, 2 * zeta * w * W)
        # the peak over the last 60 s (transient gone: e^{-zeta w 60} is tiny)
        u = _relative_displacement(a, T, zeta, dt)  # the filter the spectrum takes peaks of
        assert np.max(np.abs(u[t > 60])) == pytest.approx(steady, rel=2e-4)
        assert sd == pytest.approx(np.max(np.abs(u)), rel=1e-9)


def test_rigid_oscillator_reads_the_peak_acceleration():
    """T_n -> 0: the oscillator follows the ground, S_a -> PGA (Chopra §6.8)."""
    dt = 1 / 1000
    t = np.arange(0, 10, dt)
    a = 3.0 * np.sin(2 * np.pi * 0.8 * t) * np.exp(-0.2 * t)
    sp = response_spectrum(a, dt, [0.005], 0.05)
    assert sp.sa[0] == pytest.approx(np.max(np.abs(a)), rel=2e-3)


def test_spectrum_error():
    rng = np.random.default_rng(2)
    dt = 0.01
    a = signal.sosfilt(signal.butter(2, [0.2, 12], "bandpass", fs=1 / dt, output="sos"),
                       rng.standard_normal(3000))
    same = spectrum_error(a, a, dt)
    assert same["max_error_percent"] == 0.0
    scaled = spectrum_error(1.1 * a, a, dt)  # linear oscillators: every ordinate +10 %
    assert scaled["max_error_percent"] == pytest.approx(10.0, rel=1e-9)
    assert scaled["mean_error_percent"] == pytest.approx(10.0, rel=1e-9)
    assert spectrum_periods().min() == pytest.approx(0.1) and spectrum_periods().max() == pytest.approx(10.0)


def test_bad_input():
    with pytest.raises(ValueError, match="damping"):
        nigam_jennings(1.0, 1.2, 0.01)
    with pytest.raises(ValueError, match="band_s"):
        spectrum_periods((10.0, 0.1))
    with pytest.raises(ValueError, match="accel"):
        response_spectrum([np.nan, 1.0], 0.01)
