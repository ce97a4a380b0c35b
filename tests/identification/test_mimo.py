"""MIMO identification against the emulated plant's true transfer matrix (python-control)."""

import control
import numpy as np
import pytest

from rths.experiments.multi_actuator import MultiActuatorTest
from rths.identification import mimo as mi
from rths.sites.lab.identification import identify_mimo

# each file identifies the three-actuator lab once (about 10-40 s on a loaded 2-core machine)
pytestmark = pytest.mark.slow

TEST = MultiActuatorTest()


def true_plant(ts):
    A, B, C, D = ts.continuous_state_space()
    n = ts.n_actuators
    return control.ss(A, B, C[:n], D[:n])


def true_response(ts, f_hz):
    sys = true_plant(ts)
    return np.array([sys(2j * np.pi * f) for f in f_hz])


@pytest.fixture(scope="module")
def identified():
    """One identification of the three actuators on the frame (10 s per actuator)."""
    setup = TEST.setup()
    return identify_mimo(setup, dt=TEST.dt, duration_s=10.0, seed=3), TEST.transfer_system()


def test_model_matches_true_transfer_matrix(identified):
    res, ts = identified
    model = res.model
    f = np.linspace(0.5, 80.0, 400)
    g_true = true_response(ts, f)
    err = np.abs(model.frequency_response(f) - g_true)
    # every element, diagonal and coupling, within 0.01 of the true response up to 80 Hz (the
    # diagonal is 0.16-1.0, the coupling up to 0.73 near the 64 Hz mode)
    assert err.max() < 0.01
    low = f <= 20
    assert err[low].max() < 0.005
    # the coupling terms are resolved: the off-diagonal error is a small part of the coupling
    off = ~np.eye(3, dtype=bool)
    assert err[low][:, off].max() < 0.1 * np.abs(g_true[low][:, off]).max()
    # diagonal elements in dB and degrees up to 30 Hz
    band = f <= 30
    ratio = np.array([model.frequency_response(f[band])[:, j, j] / g_true[band][:, j, j] for j in range(3)])
    assert np.abs(20 * np.log10(np.abs(ratio))).max() < 0.1
    assert np.degrees(np.abs(np.angle(ratio))).max() < 0.6
    np.testing.assert_allclose(model.dc_gain(), true_plant(ts).dcgain(), atol=0.005)


def test_balanced_truncation_finds_the_plant_order(identified):
    # 15 states: per actuator the servo-valve pair, the chamber pole and the specimen pair
    res, ts = identified
    assert res.model.n_states == 15 == 5 * ts.n_actuators
    hsv = np.array(res.model.meta["hankel_singular_values"])
    assert hsv[14] / hsv[15] > 3  # a gap between the modes and the states fitted to noise


def test_noise_estimate_and_smoothed_estimate(identified):
    res, ts = identified
    np.testing.assert_allclose(res.model.noise_rms["x"], 1.6e-5, rtol=0.05)  # the emulated sensor noise
    est = res.estimate.band((2.0, 40.0))
    diag = np.arange(3)
    assert est.coherence[:, diag, diag].min() > 0.97
    g_true = true_response(ts, est.f_hz)
    assert np.abs(est.response - g_true).max() < 0.05  # block-smoothed: biased where G bends


def test_model_file_round_trip(identified, tmp_path):
    model = identified[0].model
    path = model.save(tmp_path / "mimo.json")
    back = mi.MimoModel.load(path)
    f = np.array([1.0, 10.0, 60.0])
    np.testing.assert_allclose(back.frequency_response(f), model.frequency_response(f), rtol=1e-12)
    (tmp_path / "bad.json").write_text('{"format": "rths.identified-model/1"}')
    with pytest.raises(ValueError, match="not an rths MIMO model"):
        mi.MimoModel.load(tmp_path / "bad.json")


def test_element_is_the_siso_view(identified):
    model = identified[0].model
    f = np.linspace(1, 50, 30)
    for i, j in ((0, 0), (1, 2)):
        e = model.element(i, j)
        np.testing.assert_allclose(e.frequency_response(f), model.frequency_response(f)[:, i, j],
                                   atol=1e-4 * np.abs(model.frequency_response(f)).max())
        a, b, c, d = e.state_space()
        assert b.shape[1] == 1 and c.shape[0] == 1
    with pytest.raises(ValueError, match="no force"):
        model.element(0, 0).state_space(with_force=True)


def test_vector_fit_recovers_a_known_rational_matrix():
    # a 2x2 system with known poles, noise-free: vector fitting must find the poles
    poles = np.array([-5.0, -3.0 + 40.0j, -8.0 + 150.0j])
    rng = np.random.default_rng(0)
    res = rng.standard_normal((3, 2, 2)) + 1j * rng.standard_normal((3, 2, 2))
    res[0] = res[0].real
    f = np.linspace(0.2, 40, 300)
    s = 2j * np.pi * f
    h = sum(r[None] / (s[:, None, None] - p) + (np.conj(r)[None] / (s[:, None, None] - np.conj(p)) if p.imag else 0)
            for p, r in zip(poles, res))
    got, _ = mi.vector_fit(f, h, n_poles=5, iterations=15)
    assert np.allclose(np.sort_complex(got), np.sort_complex(poles), rtol=1e-6)


def test_h1_matrix_with_simultaneous_uncorrelated_inputs():
    # all three actuators at once (independent signals): S_yu S_uu^-1 separates the columns
    ts = TEST.transfer_system()
    u = mi.uncorrelated_excitation(3, 0.4e-3, (0.1, 100.0), 10.0, TEST.dt, seed=1)
    u = np.vstack([u, np.zeros((4096, 3))])
    ts.reset()
    y = np.array([ts.step(uk)[0] for uk in u])
    est = mi.continuous_response_matrix(mi.h1_matrix(u, y, 1 / TEST.dt, bins=31), TEST.dt).band((4.0, 30.0))
    assert np.abs(est.response - true_response(ts, est.f_hz)).max() < 0.05


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="several actuators"):
        identify_mimo(MultiActuatorTest().setup().__class__.__new__(type("One", (), {"n_actuators": 1})),
                         dt=TEST.dt)
    with pytest.raises(ValueError, match="n_poles"):
        mi.vector_fit(np.linspace(1, 2, 10), np.ones((10, 1, 1)), n_poles=1)
    with pytest.raises(ValueError, match="A, B, C shapes"):
        mi.MimoModel(A=np.eye(2), B=np.ones((3, 1)), C=np.ones((1, 2)))
