"""Shake-table control: desired motion, feedforward inverse, multi-metric blend, identification.

Checked against scipy (Butterworth filters, lsim of the model the inverse was built from),
python-control (the emulated table's exact frequency response) and closed forms (polynomial
exactness of the backward differences, complementary filters summing to one).
"""

import control
import numpy as np
import pytest
from scipy import signal

from rths.controllers.shake_table import (
    _BACKWARD,
    MultiMetricBlend,
    TableFeedforward,
    desired_motion,
    make_table_controller,
)
from rths.emulator.shake_table import make_shake_table, shake_table_setup
from rths.identification.siso import IdentifiedModel
from rths.sites.lab.identification import identify_table

DT = 1 / 4096


def true_ss(name):
    A, B, C, D = make_shake_table(name).continuous_state_space()
    return control.ss(A, B, C[:1], D[:1])


def true_model(name):
    """x/u of the emulated table, exactly, from its continuous state space (python-control)."""
    tf = control.ss2tf(true_ss(name))
    num, den = np.array(tf.num[0][0]), np.array(tf.den[0][0])
    num = num[np.argmax(np.abs(num) > 1e-9 * np.abs(num).max()):]  # drop round-off leading terms
    return IdentifiedModel(num=num / den[0], den=den / den[0], noise_rms={"x": 1.6e-5, "a": 1e-3})


def record(seconds=20.0, seed=0):
    rng = np.random.default_rng(seed)
    a = signal.sosfilt(signal.butter(2, [0.3, 12.0], "bandpass", fs=1 / DT, output="sos"),
                       rng.standard_normal(int(seconds / DT)))
    a *= np.sin(np.pi * np.arange(a.size) / a.size) ** 2
    return a / np.max(np.abs(a))


def test_desired_motion_is_the_band_passed_record_and_its_double_integral():
    a = record()
    mot = desired_motion(a, DT, (0.2, 30.0), taper_s=1.0)
    # the band-pass: a 4th-order Butterworth high-pass and low-pass forward and backward (scipy)
    sos = np.vstack([signal.butter(4, 0.2, "highpass", fs=1 / DT, output="sos"),
                     signal.butter(4, 30.0, "lowpass", fs=1 / DT, output="sos")])
    padded = np.concatenate([np.zeros(a.size), a, np.zeros(a.size)])
    ref = signal.sosfiltfilt(sos, padded)[a.size:2 * a.size]
    inner = slice(int(2 / DT), a.size - int(2 / DT))  # away from the end windows
    assert np.max(np.abs(mot.a[inner] - ref[inner])) < 5e-3 * np.max(np.abs(ref))
    # x'' = a and x' = v (central differences of a smooth signal)
    dd = np.gradient(np.gradient(mot.x, DT), DT)
    # (the central difference's own error is (w dt)^2 / 12: 1.8e-4 at 30 Hz)
    assert np.max(np.abs(dd[2:-2] - mot.a[2:-2])) < 5e-4 * np.max(np.abs(mot.a))
    assert np.max(np.abs(np.gradient(mot.x, DT)[1:-1] - mot.v[1:-1])) < 1e-4 * np.max(np.abs(mot.v))
    assert mot.x[0] == mot.v[0] == mot.a[0] == 0.0 and mot.x[-1] == mot.v[-1] == 0.0


def test_backward_differences_are_exact_on_polynomials():
    """Second-order accurate: exact on polynomials of degree (derivative order + 1)."""
    h = 0.5
    t = -h * np.arange(6)  # t_k, t_k-1, ...
    for order, w in enumerate(_BACKWARD, start=1):
        for degree in range(order + 2):
            y = t[:w.size] ** degree
            exact = float(np.prod(np.arange(degree, degree - order, -1))) * 0.0 ** (degree - order) \
                if degree >= order else 0.0
            assert np.dot(w, y) / h**order == pytest.approx(exact, abs=1e-9)


@pytest.mark.parametrize("name", ["bare", "two_storey"])
def test_feedforward_inverts_the_model(name):
    """The model (scipy, zero-order hold) driven by the inverse tracks the desired motion."""
    model = true_model(name)
    ff = TableFeedforward(model, DT)
    t = np.arange(int(6 / DT)) * DT
    plant = control.c2d(true_ss(name), DT, "zoh")
    for f in (1.0, 3.0, 7.0, 15.0):
        w = 2 * np.pi * f
        x, v, a = np.sin(w * t), w * np.cos(w * t), -w * w * np.sin(w * t)
        ff.reset()
        u = np.array([ff.step(*z) for z in zip(x, v, a)])
        y = control.forced_response(plant, U=u).outputs
        # x_m[k] = x(t_k) is the response to the commands up to k - 1 (the loop's timing)
        tail = t > 4.0
        assert np.max(np.abs(y[tail] - x[tail])) < 0.01, f  # 1 % of the amplitude up to 15 Hz


def test_multimetric_blend_is_complementary():
    blend = MultiMetricBlend(DT, crossover_hz=2.0, order=4)
    low_n, low_d = blend.low_tf
    acc_n, acc_d = blend.acc_tf
    # H_L + s^2 F = 1 exactly (continuous)
    total = np.polyadd(low_n, np.polymul(acc_n, [1.0, 0.0, 0.0]))
    assert np.allclose(total, low_d)
    # discrete: displacement error and its exact second derivative blend back to the displacement
    t = np.arange(int(8 / DT)) * DT
    for f in (0.3, 2.0, 10.0):
        w = 2 * np.pi * f
        blend.reset()
        e = np.array([blend.step(np.sin(w * tk), -w * w * np.sin(w * tk)) for tk in t])
        tail = t > 5.0
        assert np.max(np.abs(e[tail] - np.sin(w * t[tail]))) < 2e-3, f
    # the displacement noise is low-passed as s^-(m-1): |H_L| at 20 crossovers
    f = 40.0
    _, h = signal.freqz(blend.low.b, blend.low.a, [2 * np.pi * f * DT])
    assert abs(h[0]) == pytest.approx(4 * (2.0 / f) ** 3, rel=0.05)


def test_identification_matches_the_true_frequency_response():
    """Bare table with its sensor noise: within 0.3 dB and 3 degrees of the exact x/u, 0.5-40 Hz."""
    ident = identify_table(shake_table_setup("bare", seed=11), dt=DT, duration_s=30.0,
                           nperseg=int(2 / DT))
    f = np.linspace(0.5, 40.0, 80)
    got = ident.model.frequency_response(f)
    want = true_model("bare").frequency_response(f)
    assert np.max(np.abs(20 * np.log10(np.abs(got / want)))) < 0.3
    assert np.max(np.abs(np.degrees(np.angle(got / want)))) < 3.0
    assert ident.model.noise_rms["a"] == pytest.approx(1e-3, rel=0.1)


@pytest.mark.slow
def test_identification_finds_the_payload_dipoles():
    """The CSI zeros are the payload's fixed-base modes (3.00 and 7.85 Hz, Dyke et al. 1995)."""
    ident = identify_table(shake_table_setup("two_storey", seed=12), dt=DT, payload_modes=2,
                           duration_s=60.0)
    found = ident.model.meta["payload"]
    assert found["found"] == 2
    zeros = sorted(d["zero"]["f_hz"] for d in found["dipoles"])
    assert zeros == pytest.approx([3.0, 7.85], rel=0.02)
    poles = sorted(d["pole"]["f_hz"] for d in found["dipoles"])
    true_poles = sorted(abs(p) / (2 * np.pi) for p in np.roots(true_model("two_storey").den)
                        if p.imag > 0 and abs(p) < 2 * np.pi * 10)
    assert poles == pytest.approx(true_poles, rel=0.02)


def test_model_based_control_tracks_acceleration_far_better_than_the_baseline():
    """True model of the bare table, sensor noise on: the whole loop in process."""
    model = true_model("bare")
    setup = shake_table_setup("bare", seed=4)
    mot = desired_motion(0.5 * record(8.0, seed=5), DT, (0.3, 30.0), taper_s=0.5)
    err = {}
    for name in ("displacement-command", "model-based-mm"):
        ctrl = make_table_controller(name, DT, model)
        setup.reset()
        ctrl.reset()
        xm = fm = am = 0.0
        e = []
        for k in range(mot.n):
            u = ctrl.step(mot.x[k], xm, fm, mot.v[k], mot.a[k], am=am)
            e.append(am - mot.a[k])
            xm, fm = setup.step(u)
            am = setup.am
        err[name] = np.std(e) / np.std(mot.a)
    assert err["model-based-mm"] < 0.03
    assert err["displacement-command"] > 10 * err["model-based-mm"]


def test_bad_input():
    with pytest.raises(ValueError, match="unknown shake-table controller"):
        make_table_controller("pid", DT)
    with pytest.raises(ValueError, match="IdentifiedModel"):
        make_table_controller("model-based-mm", DT, model=None)
    with pytest.raises(ValueError, match="band_hz"):
        desired_motion(np.ones(100), DT, (30.0, 0.2))
    with pytest.raises(ValueError, match="right half plane"):
        TableFeedforward(IdentifiedModel(num=[-1.0, 1.0], den=[1.0, 2.0, 1.0]), DT)
    ctrl = make_table_controller("model-based-mm", DT, true_model("bare"))
    with pytest.raises(ValueError, match="measured table acceleration"):
        ctrl.step(0.0, 0.0, 0.0, 0.0, 0.0)
