"""Feedforward compensators against python-control and exact model inverses."""

import control
import numpy as np
import pytest

from rths.controllers import make_controller

DT = 1 / 4096


def _steady_gain(step, f, n_periods=30):
    n = int(round(n_periods / f / DT))
    t = np.arange(n) * DT
    y = np.array([step(v) for v in np.sin(2 * np.pi * f * t)])
    half = n // 2
    basis = np.column_stack([np.sin(2 * np.pi * f * t[half:]), np.cos(2 * np.pi * f * t[half:])])
    a, b = np.linalg.lstsq(basis, y[half:], rcond=None)[0]
    return a + 1j * b


@pytest.mark.parametrize("f", [1.0, 4.0, 15.0, 60.0])
def test_lead_matches_python_control_tustin(f):
    tau, ratio = 0.024, 32.0
    s = control.tf("s")
    ref = control.sample_system((1 + tau * s) / (1 + tau * s / ratio), DT, method="tustin")
    expected = complex(ref(np.exp(2j * np.pi * f * DT)))
    c = make_controller("lead", DT, tau=tau, ratio=ratio)
    c.reset()
    got = _steady_gain(lambda x: c.step(x, 0.0, 0.0), f)
    assert abs(got - expected) <= 2e-3 * abs(expected)


def test_lead_cancels_a_first_order_lag_below_its_pole():
    """Lead(tau) times 1/(1 + tau s): unit gain and almost no phase at 3 Hz (pole 32x higher)."""
    tau = 0.024
    c = make_controller("lead", DT, tau=tau)
    c.reset()
    f = 3.0
    g = _steady_gain(lambda x: c.step(x, 0.0, 0.0), f) / (1 + 2j * np.pi * f * tau)
    assert abs(g) == pytest.approx(1.0, abs=0.01)
    assert abs(np.angle(g)) < 2 * np.pi * f * tau / 32 * 1.2


def test_discrete_ff_inverts_the_sampled_first_order_lag_exactly():
    """Plant: 1/(1 + tau s) sampled with a zero-order hold by python-control."""
    tau = 0.02
    lag = control.sample_system(control.tf([1], [tau, 1]), DT, method="zoh")  # strictly proper
    c = make_controller("discrete-ff", DT, tau=tau)
    c.reset()
    n = 2000
    t = np.arange(n) * DT
    xd = 1e-3 * np.sin(2 * np.pi * 3 * t) + 2e-4 * t
    u = np.array([c.step(v, 0.0, 0.0) for v in xd])
    _, x = control.forced_response(lag, T=t, U=u)
    # the ZOH lag's output at sample k+1 is the end of the sample commanded at k
    np.testing.assert_allclose(x[1:], xd[:-1], atol=1e-12)


def test_derivative_ff_inverts_a_first_order_lag():
    """Continuous lag driven by x_d + tau v_d: tracking error ~ dt, not ~ tau."""
    tau, f = 0.024, 2.0
    c = make_controller("derivative-ff", DT, tau=tau, accel_gain=0.0)
    c.reset()
    n = int(2 / DT)
    t = np.arange(n) * DT
    w = 2 * np.pi * f
    xd, vd = np.sin(w * t), w * np.cos(w * t)
    u = np.array([c.step(x, 0.0, 0.0, v, 0.0) for x, v in zip(xd, vd)])
    _, x = control.forced_response(control.tf([1], [tau, 1]), T=t, U=u)
    e = x[n // 2:] - xd[n // 2:]
    lag_err = 2 * np.sin(np.pi * f * tau) / np.sqrt(2)  # uncompensated NRMS of the lag (~ delay)
    assert np.std(e) < 0.05 * lag_err


def test_derivative_ff_default_adds_tau_squared_over_six():
    c = make_controller("derivative-ff", DT, tau=0.03)
    assert c.k1 == 0.03 and c.k2 == pytest.approx(0.03**2 / 6)
    assert c.step(1.0, 0.0, 0.0, 2.0, 3.0) == pytest.approx(1.0 + 0.06 + 3 * 0.03**2 / 6)


def test_bad_options():
    with pytest.raises(ValueError, match="ratio"):
        make_controller("lead", DT, ratio=0.5)
    with pytest.raises(ValueError, match="pole"):
        make_controller("discrete-ff", DT, pole=1.2)


def test_derivative_ff_gains_from_an_identified_model():
    """The benchmark plant is all-pole, so 1/G(s) = den(s)/num: k1 ~ d1/d0, k2 ~ d2/d0.

    The gains are a least-squares fit over 0-10 Hz, not the Taylor coefficients at s = 0, so
    they agree to a few percent (the s^3.. terms of den leak into the band fit).
    """
    from rths.identification.siso import IdentifiedModel

    s = control.tf("s")
    me, ke = 29.13, 1.19e6
    ce = 2 * 0.0097 * np.sqrt(me * ke)
    Gs = 2.1283e13 / (s**2 + 425 * s + 9.9976e4)
    G0 = control.feedback(1 / (s + 3.3) / (me * s**2 + ce * s + ke), 4.2297e6 * s)
    G = control.minreal(1.0261 * control.feedback(Gs * G0, 1), verbose=False)
    num, den = (np.ravel(v) for v in control.tfdata(G))
    assert len(np.trim_zeros(num)) == 1  # all-pole
    c = make_controller("derivative-ff", DT, model=IdentifiedModel(num=num, den=den))
    assert c.k1 == pytest.approx(den[-2] / den[-1], rel=0.05)
    assert c.k2 == pytest.approx(den[-3] / den[-1], rel=0.10)
