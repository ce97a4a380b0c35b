"""H1 estimates and equivalent delays checked against scipy's exact filter responses."""

import numpy as np
import pytest
from scipy import signal

from rths.identification.frequency_response import (
    FrequencyResponse,
    equivalent_delay,
    h1_estimate,
    phase_delay,
    tracking_response,
)

FS = 1024.0


def test_h1_matches_freqz_of_known_filter_with_output_noise():
    rng = np.random.default_rng(0)
    u = rng.standard_normal(60 * int(FS))
    b, a = signal.butter(2, 40.0, fs=FS)
    y = signal.lfilter(b, a, u) + 0.05 * rng.standard_normal(u.size)
    fr = h1_estimate(u, y, FS, nperseg=1024, band_hz=(1.0, 100.0))
    _, true = signal.freqz(b, a, worN=fr.f_hz, fs=FS)
    low = fr.f_hz <= 30.0  # where the filter output is well above the noise
    ratio = fr.response[low] / true[low]
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 0.2
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 1.5
    assert np.all(fr.coherence[fr.f_hz < 30] > 0.99)
    assert fr.n_averages == 1 + (u.size - 1024) // 512


def test_equivalent_delay_of_pure_delay_is_exact():
    rng = np.random.default_rng(1)
    x = signal.lfilter(*signal.butter(4, 50.0, fs=FS), rng.standard_normal(40 * int(FS)))
    lag = 7  # samples
    xm = np.concatenate([np.zeros(lag), x[:-lag]])
    fr = tracking_response(x, xm, FS, band_hz=(0.5, 40.0), nperseg=1024)
    assert equivalent_delay(fr) == pytest.approx(lag / FS, rel=1e-3)
    np.testing.assert_allclose(phase_delay(fr)[fr.f_hz > 2], lag / FS, rtol=0.03)
    np.testing.assert_allclose(fr.magnitude_db(), 0.0, atol=0.1)


def test_equivalent_delay_of_model_response():
    f = np.linspace(0.1, 10.0, 100)
    tau = 0.012
    fr = FrequencyResponse(f, np.exp(-2j * np.pi * f * tau) / (1 + 0.0j))
    assert equivalent_delay(fr, (1.0, 10.0)) == pytest.approx(tau, rel=1e-9)


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="same length"):
        h1_estimate(np.ones(100), np.ones(99), FS)
    with pytest.raises(ValueError, match="band_hz"):
        FrequencyResponse(np.ones(3), np.ones(3)).band((5.0, 1.0))
    with pytest.raises(ValueError, match="constant"):
        h1_estimate(np.ones(4096), np.ones(4096), FS)


def test_sine_response_of_delayed_scaled_sine():
    from rths.identification.frequency_response import sine_response

    t = np.arange(5 * int(FS)) / FS
    u = np.sin(2 * np.pi * 3.3 * t)
    y = 0.8 * np.sin(2 * np.pi * 3.3 * (t - 0.01)) + 0.2
    h = sine_response(u, y, FS, 3.3)
    assert abs(h) == pytest.approx(0.8, rel=1e-6)
    assert np.angle(h) == pytest.approx(-2 * np.pi * 3.3 * 0.01, rel=1e-6)
