"""J1-J9, J1_signed, J2_floor and J2_true against closed forms and independent constructions.

Delays are built exactly in the frequency domain (a periodic band-limited signal shifted by a
phase ``exp(-j w tau)`` is that signal delayed by ``tau``, for any fractional ``tau``); the
correlations of the benchmark's J1 definition are recomputed with ``scipy.stats.pearsonr``;
NRMS figures are compared with ``2 sin(pi f tau)`` for delayed sines (Silva et al. 2020, sect. 4:
the error of a pure delay) and with the quadrature sum of independent errors.  The loop's own
bookkeeping of the truth is tested in ``tests/experiments/test_criteria_bookkeeping.py``.
"""

import numpy as np
import pytest
from scipy import stats

from rths.analysis.criteria import J1_MAX_LAG, evaluate, nrms, peak_error, signed_tracking_delay, tracking_delay

DT = 1 / 4096


def _sine(f, n=4096 * 8, delay_samples=0):
    t = (np.arange(n) - delay_samples) * DT
    return np.sin(2 * np.pi * f * t)


def _band_limited(seed=4, n=4096 * 16, band=(0.2, 15.0)):
    """A periodic band-limited random signal and its spectrum (exact fractional delays)."""
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, DT)
    X = np.fft.rfft(rng.standard_normal(n))
    X[(f < band[0]) | (f > band[1])] = 0.0
    return np.fft.irfft(X, n), X, f


def _delayed(X, f, n, tau_samples):
    return np.fft.irfft(X * np.exp(-2j * np.pi * f * tau_samples * DT), n)


@pytest.mark.parametrize("lag", [0, 1, 7, 21, 49])
def test_j1_finds_a_pure_delay(lag):
    rng = np.random.default_rng(1)
    xd = np.convolve(rng.standard_normal(20000), np.ones(30) / 30, mode="same")
    xm = np.concatenate([np.zeros(lag), xd[: len(xd) - lag]])
    assert tracking_delay(xd, xm, DT) == pytest.approx(lag * DT)


@pytest.mark.parametrize("lag", [-12, 80])
def test_j1_is_the_benchmark_definition_even_outside_its_window(lag):
    """J1 is the argmax of the Pearson correlation over lags 0..49, recomputed with scipy.

    A lead (negative lag) or a lag beyond the window cannot be seen by J1: it returns the best
    lag *inside* the window, whatever that is; the oracle is the definition evaluated
    independently, not a bound the search guarantees.
    """
    xd, X, f = _band_limited(seed=2, band=(0.2, 40.0))
    xm = _delayed(X, f, xd.size, lag)
    n = xd.size
    r = [stats.pearsonr(xd[: n - k], xm[k:])[0] for k in range(J1_MAX_LAG)]
    assert tracking_delay(xd, xm, DT) == pytest.approx(int(np.argmax(r)) * DT)
    if lag < 0:
        assert tracking_delay(xd, xm, DT) == 0.0  # the benchmark's J1 reads a lead as 0


@pytest.mark.parametrize("tau", [0.0, 0.4, -0.4, 2.3, -2.3, 17.75, -31.2, 48.6])
def test_j1_signed_finds_leading_and_lagging_fractional_delays(tau):
    """Exact fractional delays (phase shift of a band-limited periodic signal) with sensor noise."""
    xd, X, f = _band_limited()
    rng = np.random.default_rng(9)
    xm = _delayed(X, f, xd.size, tau) + 0.01 * np.std(xd) * rng.standard_normal(xd.size)
    got = signed_tracking_delay(xd, xm, DT) / DT
    assert got == pytest.approx(tau, abs=0.01)  # a hundredth of a sample: 2.4 microseconds
    out = evaluate(DT, xd, xm, np.column_stack([xd] * 3), np.column_stack([xd] * 3))
    assert out["J1_signed"] == pytest.approx(tau * DT * 1e3, abs=0.01 * DT * 1e3)
    assert np.sign(out["J1_signed"]) == np.sign(tau) or tau == 0.0


def test_j1_signed_of_a_delayed_sine_is_the_phase_delay():
    """A sine lagging by 1.3 samples: J1 rounds to 1 sample, J1_signed gives 1.3."""
    xd = _sine(3.61, n=4096 * 10)
    xm = _sine(3.61, n=4096 * 10, delay_samples=1.3)
    assert tracking_delay(xd, xm, DT) == pytest.approx(1 * DT)
    assert signed_tracking_delay(xd, xm, DT) == pytest.approx(1.3 * DT, rel=1e-3)


def test_j1_signed_at_the_window_edge_is_not_refined():
    xd, X, f = _band_limited(band=(0.2, 40.0))
    xm = _delayed(X, f, xd.size, 70.0)
    assert signed_tracking_delay(xd, xm, DT) == pytest.approx(50 * DT)


@pytest.mark.parametrize("f,tau", [(3.61, 1e-3), (1.0, 5e-3), (10.0, 2e-3)])
def test_j2_of_a_delayed_sine_is_2_sin_pi_f_tau(f, tau):
    n = int(round(4096 * 20 / f)) if f < 1 else 4096 * 20
    t = np.arange(n) * DT
    xd = np.sin(2 * np.pi * f * t)
    xm = np.sin(2 * np.pi * f * (t - tau))
    assert nrms(xm - xd, xd) == pytest.approx(200 * np.sin(np.pi * f * tau), rel=2e-3)


def test_peak_error_and_hybrid_criteria_by_floor():
    t = np.arange(8192) * DT
    xr = np.column_stack([np.sin(2 * np.pi * t), 2 * np.sin(2 * np.pi * t), 3 * np.sin(2 * np.pi * t)])
    xh = xr * np.array([1.01, 1.02, 1.03])  # 1, 2, 3 % amplitude errors by floor
    out = evaluate(DT, xr[:, 0], xr[:, 0], xh, xr)
    assert out["J2"] == 0 and out["J3"] == 0 and out["J1"] == 0
    assert out["J4"] == pytest.approx(1.0, rel=1e-6)
    assert out["J6"] == pytest.approx(2.0, rel=1e-6)
    assert out["J7"] == pytest.approx(3.0, rel=1e-6)
    assert out["J5"] == pytest.approx(1.0, rel=1e-3)
    assert out["J8"] == pytest.approx(2.0, rel=1e-3)
    assert out["J9"] == pytest.approx(3.0, rel=1e-3)
    assert peak_error(np.array([0.5, -2.0]), np.array([4.0, 1.0])) == 50.0


def test_noise_and_tracking_add_in_quadrature():
    """A 1 ms lag at 2 Hz plus independent noise of known RMS.

    J2_true is the lag's closed form 2 sin(pi f tau), untouched by the noise; J2_floor is the
    noise RMS over std(sin) = 1/sqrt(2); the measured J2 is their quadrature sum (independent
    errors), not their linear sum: subtracting J2_floor from J2 understates the true error.
    """
    rng = np.random.default_rng(3)
    f, tau, rms = 2.0, 1e-3, 0.02
    xd = _sine(f)
    true_x = _sine(f, delay_samples=tau / DT)
    e = rms * rng.standard_normal(len(xd))
    xh = np.column_stack([xd] * 3)
    out = evaluate(DT, xd, true_x + e, xh, xh, sensor_error=e, true_x=true_x)
    j2_true = 200 * np.sin(np.pi * f * tau)
    assert out["J2_true"] == pytest.approx(j2_true, rel=1e-3)
    assert out["J2_floor"] == pytest.approx(100 * rms * np.sqrt(2), rel=0.03)
    assert out["J2"] == pytest.approx(np.hypot(out["J2_true"], out["J2_floor"]), rel=0.02)
    assert out["J2"] - out["J2_floor"] < 0.5 * out["J2_true"]


def test_truth_is_optional_and_checked():
    xd = _sine(1.0, n=4096)
    xh = np.column_stack([xd] * 3)
    out = evaluate(DT, xd, xd, xh, xh)
    assert out["J2_true"] is None and out["J2_floor"] is None
    with pytest.raises(ValueError, match="true_x"):
        evaluate(DT, xd, xd, xh, xh, true_x=xd[:-1])
    with pytest.raises(ValueError, match="sensor_error"):
        evaluate(DT, xd, xd, xh, xh, sensor_error=np.zeros(3))


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="x_hybrid"):
        evaluate(DT, np.ones(10), np.ones(10), np.ones((10, 3)), np.ones((9, 3)))
    with pytest.raises(ValueError, match="same length"):
        signed_tracking_delay(np.ones(10), np.ones(9), DT)
