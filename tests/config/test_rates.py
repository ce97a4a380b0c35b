"""The two rates of a test: the integrator's accuracy against its closed forms, and the choice."""

import math

import numpy as np
import pytest

from rths.config.definition import parse_test
from rths.config.rates import ACCURACY, integrator_accuracy
from rths.errors import UserError


@pytest.mark.parametrize("omega_h", [0.1, 0.5, 1.0, 1.5])
def test_the_accuracy_is_the_closed_form_of_cdm_and_the_average_acceleration_rule(omega_h):
    """Undamped SDOF: CDM's apparent frequency is 2 arcsin(Omega / 2), the constant average
    acceleration rule's 2 arctan(Omega / 2), neither with algorithmic damping (REFERENCE 2)."""
    w, h = 2 * math.pi * 10.0, omega_h / (2 * math.pi * 10.0)
    err, damp = integrator_accuracy("cdm", w, h)
    assert err == pytest.approx(omega_h / (2 * math.asin(omega_h / 2)) - 1, rel=1e-9)
    assert damp == pytest.approx(0.0, abs=1e-12)
    err, damp = integrator_accuracy("caam", w, h)
    assert err == pytest.approx(omega_h / (2 * math.atan(omega_h / 2)) - 1, rel=1e-9)
    assert damp == pytest.approx(0.0, abs=1e-12)


def test_rk4_s_damping_is_its_amplification_factor():
    """RK4 on z' = i w z: |R(i Omega)|^2 = 1 - Omega^6 / 72 + Omega^8 / 576 (the integrators'
    documented form), so the algorithmic damping is -ln|R| / Omega_bar."""
    w, h = 2 * math.pi * 38.09, 1 / 256
    om = w * h
    R = 1 + 1j * om - om ** 2 / 2 - 1j * om ** 3 / 6 + om ** 4 / 24
    err, damp = integrator_accuracy("rk4", w, h)
    assert damp == pytest.approx(-math.log(abs(R)) / np.angle(R), rel=1e-6)
    assert err == pytest.approx(om / np.angle(R) - 1, rel=1e-6)
    assert integrator_accuracy("cdm", w, 2.5 / w) == (math.inf, math.inf)   # beyond its limit, Omega = 2


def test_the_benchmark_steps_at_256_hz_behind_a_1024_hz_lab():
    """RK4 at 3.9 ms is within 1 % at the benchmark's highest mode (38.1 Hz), at 7.8 ms it is not
    (11 % algorithmic damping): 256 Hz; CDM with half RK4's accuracy steps at 512 Hz."""
    d = parse_test({})
    assert (d.rate_hz, 1 / d.actuator_dt, d.ratio) == (256.0, 1024.0, 4)
    assert "38.1 Hz" in d.rates.text() and d.rates.auto
    err, damp = integrator_accuracy("rk4", 2 * math.pi * 38.09, 1 / 128)
    assert damp > ACCURACY
    assert parse_test({"structure": {"integrator": "cdm"}}).rate_hz == 512.0


def test_a_rate_the_test_sets_is_kept_and_the_lab_follows_it():
    d = parse_test({"test": {"rate_hz": 1024}})
    assert (d.rate_hz, d.ratio) == (1024.0, 1) and not d.rates.auto
    d = parse_test({"test": {"rate_hz": 512}, "experimental": {"actuator_rate_hz": 2048}})
    assert d.ratio == 4
    assert parse_test({"link": {"policy": "predicted"}}).ratio == 1   # the Smith predictor's rate
    with pytest.raises(UserError, match="whole multiple"):
        parse_test({"test": {"rate_hz": 300}, "experimental": {"actuator_rate_hz": 1024}})
    with pytest.raises(UserError, match="predicted"):
        parse_test({"test": {"rate_hz": 256}, "experimental": {"actuator_rate_hz": 1024}, "link": {"policy": "predicted"}})
