"""MIMO feedforward against its definition G F = I, feedback stability, decentralised design (python-control)."""

import control
import numpy as np
import pytest

from rths.controllers.base import make_controller
from rths.controllers.mimo import DecentralisedFFFB, MimoModelBasedFFFB, mimo_inverse_coefficients
from rths.experiments.multi_actuator import MultiActuatorTest, closed_loop_radius
from rths.sites.lab.identification import identify_mimo

# each file identifies the three-actuator lab once (about 10-40 s on a loaded 2-core machine)
pytestmark = pytest.mark.slow

TEST = MultiActuatorTest()
DT = TEST.dt


@pytest.fixture(scope="module")
def model():
    return identify_mimo(TEST.setup(), dt=DT, duration_s=10.0, seed=5).model


@pytest.fixture(scope="module")
def plant_zoh():
    ts = TEST.transfer_system()
    A, B, C, D = ts.continuous_state_space()
    return control.c2d(control.ss(A, B, C[:3], D[:3]), DT, "zoh")


def _at(sys, f_hz):
    return sys(np.exp(2j * np.pi * f_hz * DT))


def test_feedforward_inverts_the_true_transfer_matrix(model, plant_zoh):
    ctrl = MimoModelBasedFFFB(DT, model=model, shaping_hz=10.0)
    loop = plant_zoh * ctrl.ff.as_statespace(DT)  # true plant in series with the realised inverse
    # the identification error (about 0.005 here) plus the order-3 inverse error, growing with f
    for f, tol in ((0.5, 0.01), (2.0, 0.01), (5.0, 0.02), (10.0, 0.03), (20.0, 0.06)):
        err = np.linalg.norm(_at(loop, f) - np.eye(3), 2)
        assert err < tol, (f, err)


def test_decentralised_feedforward_leaves_the_coupling(model, plant_zoh):
    # the same inverse design on the diagonal alone leaves the off-diagonal terms of G F
    dec = DecentralisedFFFB(DT, model=model, shaping_hz=10.0)
    for f in (2.0, 5.0):
        z = np.exp(2j * np.pi * f * DT)
        p = np.diag([np.polyval(c.ff.taps[::-1], 1 / z) for c in dec.controllers])
        t = _at(plant_zoh, f) @ p
        off = np.abs(t[~np.eye(3, dtype=bool)]).max()
        assert off > 0.05  # the frame couples neighbouring floors by 5-10 % here
        assert abs(t[0, 0] - 1) < 0.02


def test_feedforward_coefficients_dc_and_shape(model):
    c = mimo_inverse_coefficients(model, DT, order=3)
    assert c.shape == (4, 3, 3)
    np.testing.assert_allclose(c[0] @ model.dc_gain(), np.eye(3), atol=1e-9)


def test_feedback_stable_on_the_true_plant(model):
    ts = TEST.transfer_system()
    mimo = MimoModelBasedFFFB(DT, model=model, shaping_hz=10.0)
    dec = DecentralisedFFFB(DT, model=model, shaping_hz=10.0)
    assert closed_loop_radius(mimo, ts, DT) < 0.998
    assert closed_loop_radius(dec, ts, DT) < 1.0
    # with model-based-fffb's default shaping (25 Hz) the decentralised loops are unstable
    # together (the coupled mode near 64 Hz); the MIMO design is not
    assert closed_loop_radius(DecentralisedFFFB(DT, model=model), ts, DT) > 1.0
    assert closed_loop_radius(MimoModelBasedFFFB(DT, model=model), ts, DT) < 0.995


def test_low_frequency_sensitivity(model, plant_zoh):
    mimo = MimoModelBasedFFFB(DT, model=model, shaping_hz=10.0)
    k = mimo.fb.as_statespace(DT)
    for f in (0.5, 1.0):
        s = np.linalg.inv(np.eye(3) - _at(plant_zoh, f) @ _at(k, f))
        assert np.linalg.norm(s, 2) < 0.3  # the integral action rejects slow errors


def test_registered_and_step_interface(model):
    c = make_controller("mimo-model-based-fffb", DT, model=model)
    d = make_controller("decentralised-model-based-fffb", DT, model=model)
    for ctrl in (c, d):
        assert ctrl.needs_model
        ctrl.reset()
        u = ctrl.step(np.array([1e-3, 2e-3, 3e-3]), np.zeros(3), np.zeros(3))
        assert u.shape == (3,) and np.all(np.isfinite(u))
        with pytest.raises(ValueError, match="one per actuator"):
            ctrl.step(np.zeros(2), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="MimoModel"):
        MimoModelBasedFFFB(DT, model=None)
