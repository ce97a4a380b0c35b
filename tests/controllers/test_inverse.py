"""Inverse compensation (Chen & Ricles) and the tracking indicator (Mercan & Ricles)."""

import control
import numpy as np
import pytest

from rths.controllers import make_controller
from rths.controllers.inverse import TrackingIndicator

DT = 1 / 4096


def benchmark_plant():
    """Silva et al. 2020 built with python-control (independent of rths.emulator)."""
    s = control.tf("s")
    me, ke = 29.13, 1.19e6
    ce = 2 * 0.0097 * np.sqrt(me * ke)
    Gs = 2.1283e13 / (s**2 + 425 * s + 9.9976e4)
    G0 = control.feedback(1 / (s + 3.3) / (me * s**2 + ce * s + ke), 4.2297e6 * s)
    return 1.0261 * control.feedback(Gs * G0, 1)


def _cr_model_loop(ctrl, alpha_true, xd):
    """Chen-Ricles actuator model: x_i = x_{i-1} + (u_i - x_{i-1}) / alpha (x_i ends sample i)."""
    x = 0.0
    out = np.zeros(len(xd))
    for i, v in enumerate(xd):
        u = ctrl.step(v, x, 0.0)
        x = x + (u - x) / alpha_true
        out[i] = x
    return out


def test_cr_inverse_is_the_exact_inverse_of_its_actuator_model():
    c = make_controller("cr-inverse", DT, tau=0.022)
    c.reset()
    t = np.arange(3000) * DT
    xd = 2e-3 * np.sin(2 * np.pi * 2.5 * t) * np.exp(-t)
    x = _cr_model_loop(c, c.alpha, xd)
    np.testing.assert_allclose(x, xd, atol=1e-15)
    assert c.alpha == pytest.approx(0.022 / DT)


def test_reference_measured_form_destabilises_the_benchmark_plant():
    """The often-quoted form of Chen & Ricles (2009), x_c = alpha x_d - (alpha - 1) x_m,i-1 is feedback with gain alpha - 1.

    With the plant sampled (ZOH, strictly proper: the measurement ends the commanded sample) the
    loop's characteristic equation is 1 + (alpha - 1) G(z) = 0; it has poles outside the unit
    circle, while the desired-displacement form is pure feedforward (the plant's own poles).
    """
    G = control.sample_system(benchmark_plant(), DT, method="zoh")
    alpha = 0.024 / DT
    closed = control.feedback((alpha - 1) * G, 1)
    assert np.max(np.abs(control.poles(closed))) > 1.0
    assert np.max(np.abs(control.poles(G))) < 1.0


def test_tracking_indicator_grows_by_the_enclosed_area():
    """x_m lagging x_d by phi: TI grows pi X^2 sin(phi) per cycle; leading: it falls."""
    X, f, phi = 2e-3, 2.0, 0.3
    n = int(round(5 / f / DT))  # five cycles
    t = np.arange(n + 1) * DT
    for sign in (1, -1):
        ti = TrackingIndicator()
        for a, b in zip(X * np.sin(2 * np.pi * f * t), X * np.sin(2 * np.pi * f * t - sign * phi)):
            val = ti.update(a, b)
        assert val == pytest.approx(sign * 5 * np.pi * X**2 * np.sin(phi), rel=2e-3)


def test_adaptive_inverse_converges_to_the_actuator_alpha():
    alpha_true = 1.3 * 0.02 / DT
    c = make_controller("adaptive-inverse", DT, tau=0.02, kp=1e7)
    c.reset()
    t = np.arange(int(12 / DT)) * DT
    xd = 2e-3 * np.sin(2 * np.pi * 2.0 * t)
    x = _cr_model_loop(c, alpha_true, xd)
    assert c.alpha == pytest.approx(alpha_true, rel=0.03)
    fixed = make_controller("cr-inverse", DT, tau=0.02)
    fixed.reset()
    x_fixed = _cr_model_loop(fixed, alpha_true, xd)
    tail = slice(len(t) - 4096, None)
    assert np.std(x[tail] - xd[tail]) < 0.2 * np.std(x_fixed[tail] - xd[tail])


def test_alpha_below_one_is_rejected():
    with pytest.raises(ValueError, match="alpha"):
        make_controller("cr-inverse", DT, alpha=0.5)
