"""The extrapolation, feedforward and MCSmd compensator modules, imported directly, against
closed forms and python-control.

- Lagrange extrapolation over ``tau`` of a sinusoid: the error of its frequency response
  against ``exp(i w tau)`` falls as ``w^(n+1)`` (a degree-n interpolant's remainder);
  order 1 is ``u = (1 + b) x_k - b x_{k-s}``, ``b = tau/(s dt)`` (Horiuchi et al. 1996);
- linear-acceleration prediction on a ramp, from backward differences: ``x(t + tau)`` exactly;
- derivative feedforward ahead of the lag ``1/(1 + tau s)`` (python-control's frequency
  response): ``1 - k2 w^2 / (1 + i w tau)``, i.e. unit gain with k2 = 0 (Jung et al. 2007);
- MCSmd (Lim et al. 2007): with the adaptation off it is ``u = x_d + tau_m v_d``; its reference
  model fed the modified demand returns the demand; adaptation reduces the tracking error of
  a plant whose gain the feedforward does not know (plant simulated by python-control).
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from rths.controllers.extrapolation import LeastSquaresExtrapolation, LinearAcceleration, PolynomialExtrapolation
from rths.controllers.feedforward import DerivativeFeedforward, DiscreteFeedforward, PhaseLead
from rths.controllers.mcsmd import MCSModifiedDemand

DT = 1 / 1024


def _steady_gain(y, x_of_t, t, f):
    """Complex gain of the response y to sin(2 pi f t), fitted over the second half."""
    half = len(t) // 2
    w = 2 * np.pi * f
    basis = np.column_stack([np.sin(w * t[half:]), np.cos(w * t[half:])])
    a, b = np.linalg.lstsq(basis, y[half:], rcond=None)[0]
    return a + 1j * b


@pytest.mark.parametrize("order", [1, 2, 3])
def test_lagrange_extrapolation_error_falls_as_frequency_to_the_order_plus_one(order):
    tau = 0.02
    errs = []
    for f in (1.0, 2.0):
        c = PolynomialExtrapolation(DT, order=order, tau=tau, spacing=5)
        c.reset()
        t = np.arange(int(8 / f / DT)) * DT
        u = np.array([c.step(v, 0.0, 0.0) for v in np.sin(2 * np.pi * f * t)])
        errs.append(abs(_steady_gain(u, None, t, f) - np.exp(2j * np.pi * f * tau)))
    assert np.log2(errs[1] / errs[0]) == pytest.approx(order + 1, abs=0.15), errs


def test_first_order_extrapolations_are_horiuchis_two_point_formula():
    tau, s = 0.02, 4
    b = tau / (s * DT)
    x = np.random.default_rng(0).normal(size=200)
    expected = (1 + b) * x[s:] - b * x[:-s]
    for c in (PolynomialExtrapolation(DT, order=1, tau=tau, spacing=s),
              LeastSquaresExtrapolation(DT, order=1, points=2, tau=tau, spacing=s)):
        c.reset()
        u = np.array([c.step(v, 0.0, 0.0) for v in x])
        np.testing.assert_allclose(u[s:], expected, rtol=1e-10, err_msg=type(c).__name__)


def test_linear_acceleration_predicts_a_ramp_exactly_from_backward_differences():
    tau = 0.023
    c = LinearAcceleration(DT, tau=tau, cutoff_hz=None)
    c.reset()
    t = np.arange(100) * DT
    ramp = lambda t: 0.004 + 0.3 * t  # noqa: E731
    u = np.array([c.step(ramp(ti), 0.0, 0.0) for ti in t])
    np.testing.assert_allclose(u[20:], ramp(t[20:] + tau), rtol=1e-12)


@pytest.mark.parametrize("f", [0.5, 3.0, 10.0])
def test_derivative_feedforward_ahead_of_a_first_order_lag(f):
    tau, k2 = 0.024, 1.0e-4
    lag = control.tf([1.0], [tau, 1.0])
    w = 2 * np.pi * f
    for gain, ff in ((k2, DerivativeFeedforward(DT, tau=tau, accel_gain=k2)),
                     (0.0, DerivativeFeedforward(DT, tau=tau, accel_gain=0.0))):
        ff.reset()
        t = np.arange(int(4 / f / DT)) * DT
        u = np.array([ff.step(np.sin(w * ti), 0.0, 0.0, vd=w * np.cos(w * ti), ad=-w * w * np.sin(w * ti))
                      for ti in t])
        total = _steady_gain(u, None, t, f) * complex(lag(1j * w))
        assert total == pytest.approx(1 - gain * w * w / (1 + 1j * w * tau), rel=1e-9)


def test_discrete_feedforward_pole_and_lead_reject_bad_parameters():
    assert DiscreteFeedforward(DT, tau=0.02).p == pytest.approx(np.exp(-DT / 0.02))
    with pytest.raises(ValueError, match="pole must be in"):
        DiscreteFeedforward(DT, pole=1.0)
    with pytest.raises(ValueError, match="ratio must be > 1"):
        PhaseLead(DT, tau=0.02, ratio=0.5)


def test_mcsmd_without_adaptation_is_derivative_feedforward_and_its_model_returns_the_demand():
    tau, f = 0.02, 2.0
    c = MCSModifiedDemand(DT, tau=tau, alpha=0.0, beta=0.0, kr0=1.0)
    c.reset()
    w = 2 * np.pi * f
    t = np.arange(int(3 / DT)) * DT
    xd, vd = np.sin(w * t), w * np.cos(w * t)
    u = np.array([c.step(x, 0.0, 0.0, vd=v) for x, v in zip(xd, vd)])
    np.testing.assert_allclose(u, xd + tau * vd, rtol=1e-12, atol=1e-12)
    # r' = r + tau dr/dt through 1/(1 + tau s) is r itself; the exact sampled lag lags by the
    # hold, at most w dt in phase
    assert abs(c.ym - xd[-1]) < 1.5 * w * DT


def _track(c, plant, t, xd, vd):
    """Closed loop: controller -> plant (stepped sample by sample), returns the measurement."""
    A, B, C, D = (np.asarray(m) for m in control.ssdata(plant))
    s = np.zeros(A.shape[0])
    xm = np.zeros(len(t))
    y = 0.0
    for k in range(len(t)):
        u = c.step(xd[k], y, 0.0, vd=vd[k])
        s = A @ s + B[:, 0] * u
        y = float((C @ s)[0] + D[0, 0] * u)
        xm[k] = y
    return xm


def test_mcsmd_adaptation_cuts_the_error_of_a_plant_with_an_unknown_gain():
    tau, f = 0.02, 1.0
    plant = control.sample_system(control.ss(control.tf([0.7], [tau, 1.0])), DT, method="zoh")
    w = 2 * np.pi * f
    t = np.arange(int(6 / DT)) * DT
    xd, vd = 0.01 * np.sin(w * t), 0.01 * w * np.cos(w * t)
    last = t > 4.0
    rms = {}
    for alpha in (0.0, 1e6):
        c = MCSModifiedDemand(DT, tau=tau, alpha=alpha)
        c.reset()
        xm = _track(c, plant, t, xd, vd)
        rms[alpha] = np.sqrt(np.mean((xm[last] - xd[last]) ** 2))
    # without adaptation the 0.7 gain leaves a 30 % error; MCS must remove most of it
    assert rms[0.0] > 0.25 * 0.01 / np.sqrt(2)
    assert rms[1e6] < 0.3 * rms[0.0], rms
