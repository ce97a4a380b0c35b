"""The several-actuator fast paths of Converter.convert and Limits.check agree with the scalar ones."""

import numpy as np

from rths.emulator import Converter, Limits


def test_converter_array_path_equals_scalar_path():
    adc = Converter(18, 3.8, 7.89e-3)
    rng = np.random.default_rng(3)
    # inside the range, beyond it (saturation) and exact half-LSB ties (round half to even)
    values = np.concatenate([rng.uniform(-0.04, 0.04, 500), [0.5 * adc.lsb, 1.5 * adc.lsb, -2.5 * adc.lsb,
                                                             1.0, -1.0]])
    got = adc.convert(values)
    want = np.array([adc.quantize(float(v)) for v in values])
    np.testing.assert_array_equal(got, want)
    assert got.dtype == float
    # infinities saturate at the end codes, as to_code/from_code do
    np.testing.assert_array_equal(adc.convert(np.array([np.inf, -np.inf])),
                                  adc.from_code(adc.to_code(np.array([np.inf, -np.inf]))))


def test_limits_array_path():
    lim = Limits()
    ok = np.array([1e-3, -6.9e-3, 0.0])
    assert lim.check(ok, ok * 10, ok * 1e5) is None
    msg = lim.check(np.array([1e-3, 7e-3, 0.0]), np.zeros(3), np.zeros(3))
    assert msg is not None and "stroke" in msg and "actuator 1" in msg
    msg = lim.check(np.zeros(3), np.zeros(3), np.array([0.0, 0.0, -8900.0]))
    assert msg is not None and "force" in msg and "actuator 2" in msg
    assert lim.check(np.array([0.0, np.nan, 0.0]), np.zeros(3), np.zeros(3)) is not None
