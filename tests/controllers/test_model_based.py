"""Model-based feedforward and LQG feedback, checked against independent computations.

The identified model comes from the emulated benchmark setup (with its sensor noise); the
closed loops are evaluated on the true plant of Silva et al. 2020 built here with python-control
(nominal and perturbed), never on the model the controllers were designed from.
"""

import control as ct
import numpy as np
import pytest
from scipy import signal

from rths.controllers.base import make_controller
from rths.controllers.model_based import _fir_from_backward, design_lqg, inverse_coefficients
from rths.sites.lab.identification import identify

DT = 1.0 / 4096
REF = {"a1b0": 2.1283e13, "a2": 4.2297e6, "a3": 3.3, "b1": 425.0, "b2": 9.9976e4, "me": 29.13, "ke": 1.19e6, "gain": 1.0261}
SIGMA = {"a3": 1.3, "b1": 3.3, "b2": 3.3e3, "ke": 5e4}


def true_plant(**changes):
    """Discrete (zoh) command-to-displacement plant of Silva et al. 2020, python-control."""
    return ct.c2d(continuous_plant(**changes), DT, "zoh")


def continuous_plant(**changes):
    p = {**REF, **changes}
    s = ct.tf("s")
    ce = 2 * 0.0097 * np.sqrt(p["me"] * p["ke"])
    zs = p["me"] * s**2 + ce * s + p["ke"]
    den = (s**2 + p["b1"] * s + p["b2"]) * ((s + p["a3"]) * zs + p["a2"] * s)
    g = p["gain"] * p["a1b0"] / (den + p["a1b0"])
    return ct.ss(g)


def perturbed_plants(n, seed=7):
    rng = np.random.default_rng(seed)
    return [true_plant(**{k: REF[k] + SIGMA[k] * rng.standard_normal() for k in SIGMA}) for _ in range(n)]


@pytest.fixture(scope="module")
def model():
    from rths.emulator.setup import benchmark_setup

    setup = benchmark_setup(dt=DT, seed=5, noise=True, quantize=True)
    return identify(setup, dt=DT, signal_kind="blwn", amplitude=0.4e-3, band_hz=(0.1, 100.0),
                    duration_s=20.0, orders=(0, 5), fit_band_hz=(0.25, 80.0), seed=11).model


def run_loop(plant, ctrl, xd, vd=None, ad=None):
    """Lockstep loop as in rths.sites.loop.hybrid: ctrl sees x_d(t_k) and x(t_k), command held."""
    a, b, c = (np.asarray(m) for m in (plant.A, plant.B, plant.C))
    x = np.zeros(a.shape[0])
    ctrl.reset()
    xm = np.empty(len(xd))
    y = 0.0
    for k in range(len(xd)):
        xm[k] = y
        if vd is None:
            u = ctrl.step(xd[k], y, 0.0)
        else:
            u = ctrl.step(xd[k], y, 0.0, vd[k], ad[k])
        x = a @ x + b[:, 0] * u
        y = float(c[0] @ x)
    return xm


def sine(f, seconds=3.0, amp=1e-3):
    t = np.arange(int(seconds / DT)) * DT
    w = 2 * np.pi * f
    return amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w**2 * np.sin(w * t)


def steady_gain_and_delay(xd, xm, f):
    """Amplitude ratio and delay of the last second by projection on sin/cos."""
    n = int(1.0 / DT)
    t = np.arange(len(xd))[-n:] * DT
    e = np.exp(-2j * np.pi * f * t)
    r = (xm[-n:] @ e) / (xd[-n:] @ e)
    return abs(r), -np.angle(r) / (2 * np.pi * f)


def test_backward_difference_taps_are_the_closed_forms():
    np.testing.assert_allclose(_fir_from_backward(np.array([0, 0, 0, 1.0]), DT),
                               np.array([1, -3, 3, -1]) / DT**3)
    np.testing.assert_allclose(_fir_from_backward(np.array([0, 0, 1.0]), DT),
                               np.array([1, -2, 1]) / DT**2)
    np.testing.assert_allclose(_fir_from_backward(np.array([2.0, 1.0]), DT), [2 + 1 / DT, -1 / DT])


def test_realised_inverse_cancels_the_model(model):
    """freqz of the FIR times the model's zoh response (python-control c2d) is ~1 to 20 Hz."""
    c = inverse_coefficients(model, DT, order=3, band_hz=(0.0, 20.0))
    taps = _fir_from_backward(c, DT)
    f = np.linspace(0.5, 20.0, 60)
    _, p = signal.freqz(taps, [1.0], worN=f, fs=1 / DT)
    gd = ct.c2d(ct.tf(model.num, model.den), DT, "zoh")
    g = np.array([complex(gd(np.exp(2j * np.pi * fi * DT))) for fi in f])
    r = p * g
    assert np.max(np.abs(20 * np.log10(np.abs(r)))) < 0.2
    assert np.max(np.abs(np.degrees(np.angle(r)))) < 2.0
    assert c[0] == pytest.approx(1 / 1.0075, rel=0.01)  # inverse DC gain of the plant


@pytest.mark.parametrize("realisation", ["backward", "trial"])
def test_feedforward_tracks_sine_on_true_plant(model, realisation):
    ctrl = make_controller("model-based-ff", DT, model=model, realisation=realisation)
    assert ctrl.uses_trial_derivatives == (realisation == "trial")
    xd, vd, ad = sine(3.0)
    xm = run_loop(true_plant(), ctrl, xd, vd, ad)
    gain, delay = steady_gain_and_delay(xd, xm, 3.0)
    assert gain == pytest.approx(1.0, abs=0.01)
    assert abs(delay) < 0.5e-3  # the J1 goal; the identified model itself is off by ~0.2 ms at 3 Hz
    # uncompensated, the plant lags about 24 ms at 3 Hz
    g0, d0 = steady_gain_and_delay(xd, run_loop(true_plant(), make_controller("none", DT), xd), 3.0)
    assert d0 > 0.02


def test_lowpass_realisation_matches_its_continuous_definition(model):
    ctrl = make_controller("model-based-ff", DT, model=model, realisation="lowpass", lowpass_hz=60.0)
    c = ctrl.ff.c
    f = np.array([1.0, 5.0, 20.0])
    s = 2j * np.pi * f
    expected = np.polyval(c[::-1], s) / (1 + s / (2 * np.pi * 60.0)) ** 3
    _, h = signal.freqz(ctrl.ff.filter.b, ctrl.ff.filter.a, worN=f, fs=1 / DT)
    np.testing.assert_allclose(h, expected, rtol=0.02)


def _sensitivity(plant, fb, f):
    k = fb.as_statespace(DT)
    z = np.exp(2j * np.pi * f * DT)
    loop = -np.array([complex(k(zi) * plant(zi)) for zi in z])
    return np.abs(1 / (1 + loop))


def test_lqg_loop_is_stable_on_perturbed_plants_and_rejects_low_frequencies(model):
    fb = design_lqg(model, DT)
    k = fb.as_statespace(DT)
    for plant in [true_plant()] + perturbed_plants(20):
        closed = ct.feedback(plant, -k)
        assert np.max(np.abs(ct.poles(closed))) < 1.0
    s = _sensitivity(true_plant(), fb, np.array([0.5, 1.0, 3.61, 30.0, 200.0]))
    assert s[0] < 0.1 and s[1] < 0.15 and s[2] < 0.5
    assert s[4] == pytest.approx(1.0, abs=0.05)  # no feedback effort far above the trusted band
    assert s.max() < 2.0


def test_fffb_cuts_the_delay_of_a_perturbed_plant(model):
    plant = true_plant(a3=REF["a3"] + 2 * SIGMA["a3"], ke=REF["ke"] - 2 * SIGMA["ke"])
    xd, _, _ = sine(3.61, seconds=4.0)
    _, d_ff = steady_gain_and_delay(xd, run_loop(plant, make_controller("model-based-ff", DT, model=model), xd), 3.61)
    g, d_fb = steady_gain_and_delay(xd, run_loop(plant, make_controller("model-based-fffb", DT, model=model), xd), 3.61)
    assert abs(d_fb) < 0.5 * abs(d_ff)
    assert abs(d_fb) < 0.5e-3 and g == pytest.approx(1.0, abs=0.02)


def test_multi_metric_design_is_stable_with_force(model):
    ctrl = make_controller("multi-metric", DT, model=model)
    assert ctrl.fb.n_inputs == 2
    ap, bp, cp = ctrl.fb.plant
    assert cp.shape[0] == 2
    # the two-measurement loop: plant outputs x and f = Z(s) x of the *true* specimen
    for params in [{}, {"ke": REF["ke"] + 2 * SIGMA["ke"], "a3": REF["a3"] - 2 * SIGMA["a3"]}]:
        p = {**REF, **params}
        ac = continuous_plant(**params)
        A, B, C = np.asarray(ac.A), np.asarray(ac.B), np.asarray(ac.C)
        ce = 2 * 0.0097 * np.sqrt(p["me"] * p["ke"])
        cf = p["ke"] * C + ce * C @ A + p["me"] * C @ A @ A
        two = ct.c2d(ct.ss(A, B, np.vstack([C, cf]), np.zeros((2, 1))), DT, "zoh")
        closed = ct.feedback(two, -ctrl.fb.as_statespace(DT))
        assert np.max(np.abs(ct.poles(closed))) < 1.0


def test_model_is_required_and_options_are_checked(model):
    with pytest.raises(ValueError, match="model"):
        make_controller("model-based-fffb", DT)
    with pytest.raises(ValueError, match="order"):
        make_controller("model-based-ff", DT, model=model, order=7)
    with pytest.raises(ValueError, match="realisation"):
        make_controller("model-based-ff", DT, model=model, realisation="magic")
    with pytest.raises(ValueError, match="shaping_hz"):
        make_controller("model-based-fffb", DT, model=model, shaping_hz=-1.0)


def test_lqg_designed_with_a_delay_is_stable_on_the_delayed_plant(model):
    from dataclasses import replace

    delayed = replace(model, delay_s=2.0e-3)  # 8 samples
    fb = design_lqg(delayed, DT)
    z8 = ct.tf([1.0], [1.0] + [0.0] * 8, DT)
    plant = true_plant() * z8
    assert np.max(np.abs(ct.poles(ct.feedback(plant, -fb.as_statespace(DT))))) < 1.0
    assert fb.plant[0].shape[0] == 5 + 8
