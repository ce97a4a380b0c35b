"""Converters and sensor noise against closed forms and statistics."""

import numpy as np
import pytest
from scipy import stats

from rths.emulator import DISPLACEMENT_M_PER_V, FORCE_N_PER_V, BandLimitedNoise, Converter


def test_lsb_of_benchmark_converters():
    adc = Converter(bits=18, full_scale_v=3.8, units_per_volt=DISPLACEMENT_M_PER_V)
    assert adc.lsb_v == pytest.approx(2 * 3.8 / 2 ** 18, rel=1e-15)
    assert adc.lsb == pytest.approx(2 * 3.8 / 2 ** 18 * 7.89e-3, rel=1e-15)
    assert adc.lsb == pytest.approx(2.2874e-7, rel=1e-4)
    force = Converter(units_per_volt=FORCE_N_PER_V)
    assert force.lsb == pytest.approx(0.031775, rel=1e-4)


def test_saturation_at_full_scale():
    adc = Converter(units_per_volt=FORCE_N_PER_V)
    top = 3.8 * 1096.0
    assert adc.convert(1e6) == pytest.approx(top - adc.lsb, rel=1e-15)
    assert adc.convert(-1e6) == pytest.approx(-top, rel=1e-15)
    assert adc.to_code(1e6) == 2 ** 17 - 1 and adc.to_code(-1e6) == -(2 ** 17)
    arr = adc.convert(np.array([-1e6, 0.0, 1e6]))
    np.testing.assert_allclose(arr, [-top, 0.0, top - adc.lsb], rtol=1e-15)


def test_quantisation_error_uniform_within_half_lsb():
    adc = Converter(units_per_volt=DISPLACEMENT_M_PER_V)
    rng = np.random.default_rng(5)
    x = rng.uniform(-0.02, 0.02, 20000)
    err = np.array([adc.convert(float(v)) for v in x]) - x
    half = adc.lsb / 2
    assert np.all(np.abs(err) <= half * (1 + 1e-9))
    assert stats.kstest(err, stats.uniform(loc=-half, scale=2 * half).cdf).pvalue > 1e-3
    assert err.std() == pytest.approx(adc.lsb / np.sqrt(12), rel=0.03)
    np.testing.assert_array_equal(adc.convert(x), err + x)  # vector path equals scalar path


def test_values_on_the_grid_pass_unchanged():
    adc = Converter(bits=12, full_scale_v=10.0, units_per_volt=2.0)
    codes = np.arange(-2048, 2048, 37)
    values = adc.from_code(codes)
    np.testing.assert_array_equal(adc.to_code(values), codes)
    assert adc.convert(float(values[5])) == values[5]


@pytest.mark.parametrize("kwargs, field", [
    ({"bits": 1}, "bits"), ({"full_scale_v": 0.0}, "full_scale_v"), ({"units_per_volt": -1.0}, "units_per_volt"),
])
def test_bad_converter_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Converter(**kwargs)


def test_noise_rms_mean_and_whiteness():
    n = 200_000
    noise = BandLimitedNoise(1.6e-5, seed=11)
    x = noise.samples(n)
    # std of the sample std is about sigma / sqrt(2n) = 0.16 %; allow 4 of those
    assert x.std() == pytest.approx(1.6e-5, rel=4 / np.sqrt(2 * n))
    assert abs(x.mean()) < 4 * 1.6e-5 / np.sqrt(n)
    for lag in (1, 2, 7):
        r = np.corrcoef(x[:-lag], x[lag:])[0, 1]
        assert abs(r) < 4 / np.sqrt(n)
    assert stats.kstest(x / 1.6e-5, "norm").pvalue > 1e-3


def test_same_seed_same_sequence_and_reset():
    a, b = BandLimitedNoise(2.18, seed=3, block=100), BandLimitedNoise(2.18, seed=3, block=1000)
    sa, sb = a.samples(2500), b.samples(2500)
    np.testing.assert_array_equal(sa[:100], sb[:100])
    first = BandLimitedNoise(2.18, seed=3).samples(300)
    again = BandLimitedNoise(2.18, seed=3)
    again.samples(50)
    again.reset()
    np.testing.assert_array_equal(again.samples(300), first)
    assert isinstance(again.next(), float)


def test_different_seed_different_sequence():
    a = BandLimitedNoise(1.0, seed=1).samples(1000)
    b = BandLimitedNoise(1.0, seed=2).samples(1000)
    assert not np.array_equal(a, b)
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.15


def test_channels_are_independent():
    noise = BandLimitedNoise(1.0, seed=4, channels=3)
    x = noise.samples(20000)
    assert x.shape == (20000, 3)
    c = np.corrcoef(x.T)
    assert np.all(np.abs(c - np.eye(3)) < 4 / np.sqrt(20000))


def test_bad_noise_input():
    with pytest.raises(ValueError, match="rms"):
        BandLimitedNoise(-1.0)
    with pytest.raises(ValueError, match="channels"):
        BandLimitedNoise(1.0, channels=0)
