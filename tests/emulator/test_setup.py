"""The emulated setup: D/A -> physics -> noise -> A/D, limits and void runs."""

import numpy as np
import pytest

from rths.emulator import (
    BENCHMARK_PARAMS,
    BandLimitedNoise,
    Converter,
    EmulatedSetup,
    Limits,
    LinearTransferSystem,
    PhysicalTransferSystem,
    benchmark_setup,
)

DT = 1 / 4096
LSB_X = 2 * 3.8 / 2 ** 18 * 7.89e-3
LSB_F = 2 * 3.8 / 2 ** 18 * 1096.0


def desired(n=4096):
    t = np.arange(n) * DT
    return 2e-3 * np.sin(2 * np.pi * 2.0 * t) + 5e-4 * np.sin(2 * np.pi * 7.3 * t)


def test_without_noise_and_quantisation_equals_transfer_system():
    setup = benchmark_setup(noise=False, quantize=False)
    ts = LinearTransferSystem(BENCHMARK_PARAMS, DT)
    for u in desired(2000):
        assert setup.step(u) == ts.step(u)  # bit for bit
    assert setup.k == 2000 and not setup.void


def test_error_statistics_with_noise_and_quantisation():
    setup = benchmark_setup(seed=5)
    clean = LinearTransferSystem(BENCHMARK_PARAMS, DT)
    dac = Converter(units_per_volt=7.89e-3)
    ex, ef = [], []
    for u in desired(8192):
        xm, fm = setup.step(u)
        x, f = clean.step(dac.convert(u))  # the D/A is the only difference in the physics
        assert setup.true_x == x and setup.true_f == f
        ex.append(xm - x)
        ef.append(fm - f)
    ex, ef = np.array(ex), np.array(ef)
    n = ex.size
    # noise (RMS 1.6e-5 m, 2.18 N) plus independent uniform quantisation error (LSB^2 / 12)
    for err, rms, lsb in ((ex, 1.6e-5, LSB_X), (ef, 2.18, LSB_F)):
        expected = np.sqrt(rms ** 2 + lsb ** 2 / 12)
        assert err.std() == pytest.approx(expected, rel=4 / np.sqrt(2 * n))
        assert abs(err.mean()) < 4 * expected / np.sqrt(n)
    # outputs lie on the A/D grid
    last_x, last_f = setup.step(0.0)
    assert last_x / LSB_X == pytest.approx(round(last_x / LSB_X), abs=1e-6)
    assert last_f / LSB_F == pytest.approx(round(last_f / LSB_F), abs=1e-6)


def test_quantisation_only_error_within_half_lsb():
    setup = benchmark_setup(noise=False)
    for u in desired(1000):
        xm, fm = setup.step(u)
        assert abs(xm - setup.true_x) <= LSB_X / 2 * (1 + 1e-9)
        assert abs(fm - setup.true_f) <= LSB_F / 2 * (1 + 1e-9)


def test_reset_reproduces_the_run():
    setup = benchmark_setup(seed=2)
    first = [setup.step(u) for u in desired(500)]
    setup.reset()
    assert [setup.step(u) for u in desired(500)] == first
    other = benchmark_setup(seed=3)
    assert [other.step(u) for u in desired(500)] != first


def test_void_run_names_limit_and_step_then_holds():
    setup = benchmark_setup(noise=False, quantize=False)
    ts = LinearTransferSystem(BENCHMARK_PARAMS, DT)
    k_void = None
    for k in range(1, 400):
        xm, fm = setup.step(0.02)
        x, f = ts.step(0.02)
        if k_void is None and Limits().check(x, ts.velocity, f) is not None:
            k_void = k
        if setup.void:
            break
    assert k_void is not None and setup.k == k_void
    assert "velocity" in setup.void_reason and f"step {k_void}" in setup.void_reason
    held = (xm, fm)
    state = setup.transfer_system.state.copy()
    for _ in range(10):
        assert setup.step(-0.01) == held
    np.testing.assert_array_equal(setup.transfer_system.state, state)
    setup.reset()
    assert not setup.void and setup.void_reason is None


def test_force_limit_voids_physical_setup():
    setup = benchmark_setup(transfer_system=PhysicalTransferSystem(dt=DT), noise=False,
                            limits=Limits(stroke=0.05, velocity=10.0))
    for _ in range(4096):
        setup.step(0.03)
        if setup.void:
            break
    assert setup.void and "force" in setup.void_reason and "8900 N" in setup.void_reason


def test_literal_force_adc_saturates_below_force_limit():
    """Taken literally, the +/-3.8 V force channel at 1096 N/V reads at most 4164.8 N (Silva et al. 2020)."""
    setup = benchmark_setup(noise=False, literal_force_range=True)
    for k in range(4096):
        xm, fm = setup.step(5e-3 * min(k / 2048, 1.0))  # a slow ramp: within the velocity limit
    assert not setup.void and setup.true_f > 5000 and fm == pytest.approx(3.8 * 1096 - LSB_F)


def test_default_force_adc_covers_the_force_limit_at_the_benchmark_lsb():
    setup = benchmark_setup(noise=False)
    assert setup.adc_f.lsb == pytest.approx(LSB_F)
    assert setup.adc_f.max_value > 8900.0
    for k in range(4096):
        xm, fm = setup.step(5e-3 * min(k / 2048, 1.0))
    assert not setup.void and setup.true_f > 5000
    assert abs(fm - setup.true_f) <= LSB_F / 2 + 1e-9


def test_several_actuators():
    ts = LinearTransferSystem([BENCHMARK_PARAMS] * 2, DT)
    setup = benchmark_setup(transfer_system=ts, seed=1)
    xm, fm = setup.step(np.array([1e-3, -1e-3]))
    assert xm.shape == (2,) and fm.shape == (2,)
    bare = benchmark_setup(transfer_system=LinearTransferSystem([BENCHMARK_PARAMS] * 2, DT),
                           noise=False, quantize=False)
    single = LinearTransferSystem(BENCHMARK_PARAMS, DT)
    for u in desired(300):
        xm, fm = bare.step(np.array([u, u]))
        x, f = single.step(u)
    np.testing.assert_allclose(xm, [x, x], rtol=1e-12)


def test_bad_setup_input():
    ts = LinearTransferSystem(BENCHMARK_PARAMS, DT)
    conv, noise = Converter(), BandLimitedNoise(1.0)
    with pytest.raises(ValueError, match="limits"):
        EmulatedSetup(ts, dac=conv, adc_x=conv, adc_f=conv, noise_x=noise, noise_f=noise, limits=None)
    with pytest.raises(ValueError, match="channels"):
        EmulatedSetup(LinearTransferSystem([BENCHMARK_PARAMS] * 2, DT), dac=conv, adc_x=conv,
                      adc_f=conv, noise_x=noise, noise_f=noise, limits=Limits())
