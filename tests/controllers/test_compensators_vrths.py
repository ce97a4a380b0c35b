"""The compensator family in the benchmark loop, checked against python-control's prediction.

Each controller is designed from one identified model of the emulated benchmark plant (what
``rths benchmark vrths`` hands every controller) and runs benchmark case 1 (nominal plant, sensor
noise, first 12 s of the benchmark's El Centro record x0.4, which holds its strongest motion; the
uncompensated loop goes unstable on it).

* The fixed compensators are linear in the desired displacement (``x_d -> u``).  Their impulse
  response, convolved with the run's own ``x_d`` and passed through the benchmark plant that
  python-control builds from its block diagram (``benchmark_plant_tf``, zero-order hold),
  predicts the true actuator displacement sample by sample; the run's truth (the loop's
  bookkeeping ``x_m - sensor_error``) must equal it.  This checks each compensator, the D/A
  hold and the loop's timing against an independent simulation, not against earlier numbers.
* Every member must compensate: its ``J2_true`` at most half of the uncompensated plant's
  (``u = x_d``, predicted by python-control on the same ``x_d``), and no void.
"""


import control as ct
import numpy as np
import pytest
from scipy import signal

pytestmark = pytest.mark.slow  # 20 benchmark runs of 12 s: about 25 s on a quiet machine

DT = 1 / 4096

#: linear in x_d; the last two take the integrator's v_d, a_d, replaced here by their own
#: backward differences of x_d (uses_trial_derivatives off) so that they are linear in x_d too
LINEAR = ["poly-extrapolation", "ls-extrapolation", "lead", "cr-inverse", "discrete-ff",
          "derivative-ff", "linear-acceleration"]
ADAPTIVE = ["adaptive-inverse", "adaptive-delay", "ats", "amb", "mcsmd", "efc"]


@pytest.fixture(scope="module")
def excerpt(shared_data):
    DATA = shared_data("vrths-benchmark", "elcentro.csv")
    from rths.structures.ground_motion import GroundMotion, read_csv

    rec = read_csv(DATA).scaled(0.4)
    n = int(round(12.0 / rec.dt))
    return GroundMotion(rec.dt, np.asarray(rec.accel)[:n], name="elcentro-12s")


@pytest.fixture(scope="module")
def model():
    from rths.sites.lab.identification import identify_benchmark_plant

    return identify_benchmark_plant(dt=DT, seed=77)


@pytest.fixture(scope="module")
def plant_zoh(benchmark_plant_tf):
    return ct.c2d(ct.ss(benchmark_plant_tf), DT, "zoh")


def _predict_truth(plant_zoh, u):
    """x(t_k) of the zoh plant driven by the held commands u_0..u_{k-1} (python-control)."""
    return np.asarray(ct.forced_response(plant_zoh, U=u).outputs).ravel()


def _impulse_response(ctrl, n=16384):
    ctrl.reset()
    h = np.array([ctrl.step(1.0 if k == 0 else 0.0, 0.0, 0.0) for k in range(n)])
    ctrl.reset()
    return h


def _design(name, model):
    from rths.controllers.base import design_controller

    options = {"numerical_mass": 1000.0 - 29.13} if name == "efc" else {}
    return design_controller(name, DT, model=model, options=options)


def _nrms(e, x):
    return 100 * np.std(e) / np.std(x)


@pytest.mark.parametrize("name", LINEAR)
def test_fixed_compensator_truth_is_python_control_prediction(name, excerpt, model, plant_zoh):
    from rths.experiments.vrths import run_case

    ctrl = _design(name, model)
    if hasattr(ctrl, "tau"):  # the model's equivalent delay plus the hold's half sample
        assert ctrl.tau == pytest.approx(model.delay_estimate_s() + DT / 2)
    ctrl.uses_trial_derivatives = False
    h = _impulse_response(ctrl)
    assert np.max(np.abs(h[-100:])) < 1e-9 * np.max(np.abs(h))  # the response has died out
    res = run_case(1, ctrl, excerpt, quantize=False)
    assert not res.void, res.criteria.get("void_reason")
    xd = res.run.xd
    truth = res.run.xm - res.run.sensor_error
    u_pred = signal.fftconvolve(xd, h)[: xd.size]
    np.testing.assert_allclose(res.run.u, u_pred, atol=1e-9 * np.max(np.abs(u_pred)))
    x_pred = _predict_truth(plant_zoh, u_pred)
    assert _nrms(truth - x_pred, xd) < 1e-3  # percent of std(x_d): the same trajectory
    assert res.criteria["J2_true"] == pytest.approx(_nrms(x_pred - xd, xd), rel=1e-4)
    # and it compensates: the plant alone lags 24 ms; the compensated loop within a few ms
    assert abs(res.criteria["J1_signed"]) < 4.0


@pytest.mark.parametrize("name", LINEAR + ADAPTIVE)
def test_every_compensator_halves_the_uncompensated_error(name, excerpt, model, plant_zoh):
    from rths.experiments.vrths import run_case

    res = run_case(1, _design(name, model), excerpt)
    assert not res.void, res.criteria.get("void_reason")
    xd = res.run.xd
    uncompensated = _nrms(_predict_truth(plant_zoh, xd) - xd, xd)
    assert uncompensated > 40.0  # 2 sin(pi f tau) of about 24 ms at the 3.6 Hz mode: ~50 %
    assert res.criteria["J2_true"] < 0.5 * uncompensated


def test_the_seven_fixed_compensators_and_efc_are_designed_from_the_model(model):
    """needs_model: rths benchmark vrths hands them the identified model (one model for all)."""
    from rths.controllers.base import CONTROLLERS, available

    available()
    for name in LINEAR + ["efc"]:
        assert CONTROLLERS[name].needs_model, name
    efc = _design("efc", model)
    assert efc.k_e == pytest.approx(model.specimen["k"])
