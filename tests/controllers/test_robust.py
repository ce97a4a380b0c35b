"""The robust design's pieces: the physical fit, the uncertainty set, the J2_true prediction.

Oracles: the benchmark plant built by python-control from its block diagram (whose physical
parameters the fit must return), and the real benchmark loop (whose measured J2_true of the
true displacement the frequency-domain prediction must match).
"""

import numpy as np
import pytest

from rths.controllers.robust import physical_parameters, predicted_tracking_error, uncertainty_set
from rths.emulator import BENCHMARK_PARAMS
from rths.identification.siso import IdentifiedModel

DT = 1 / 4096


def _exact_model(tf):
    num = np.ravel(tf.num[0][0])
    den = np.ravel(tf.den[0][0])
    p = BENCHMARK_PARAMS
    return IdentifiedModel(num=num / den[0], den=den / den[0], specimen={"m": p.me, "c": p.ce, "k": p.ke})


def test_fit_returns_the_block_diagrams_parameters(benchmark_plant_tf):
    fitted = physical_parameters(_exact_model(benchmark_plant_tf))
    for name in ("a1b0", "a2", "a3", "b1", "b2", "gain"):
        assert getattr(fitted, name) == pytest.approx(getattr(BENCHMARK_PARAMS, name), rel=1e-6), name


def test_uncertainty_set_is_the_benchmarks_distribution_around_the_fit(benchmark_plant_tf):
    model = _exact_model(benchmark_plant_tf)
    plants = uncertainty_set(model, 400, seed=3)
    a3 = np.array([p.a3 for p in plants])
    ke = np.array([p.ke for p in plants])
    assert np.mean(a3) == pytest.approx(3.3, abs=0.2) and np.std(a3) == pytest.approx(1.3, rel=0.1)
    assert np.std(ke) == pytest.approx(5e4, rel=0.1)
    assert all(p.a1b0 == pytest.approx(BENCHMARK_PARAMS.a1b0) for p in plants)  # not perturbed


def test_a_model_without_the_benchmark_structure_is_refused():
    with pytest.raises(ValueError, match="5-pole, no-zero model"):
        physical_parameters(IdentifiedModel(num=[1.0], den=[1.0, 2.0, 1.0], specimen={"m": 1, "c": 1, "k": 1}))


def test_prediction_matches_the_real_loop():
    """Fixed model-based-fffb on a perturbed plant: predicted J2_true vs the benchmark run's."""
    from rths.controllers.base import design_controller
    from rths.emulator import perturbed_set
    from rths.experiments.vrths import run_case
    from rths.sites.lab.identification import identify_benchmark_plant
    from rths.structures.ground_motion import GroundMotion, elcentro

    gm = elcentro().scaled(0.4)
    n = int(10 / gm.dt)
    taper = np.minimum(1.0, (n - np.arange(n)) / (2.0 / gm.dt))  # a 2 s ramp down and 6 s of rest
    record = GroundMotion(gm.dt, gm.accel[:n] * taper, name="elcentro-10s").padded(0.0, 6.0)
    model = identify_benchmark_plant(dt=DT, seed=8)
    ctrl = design_controller("model-based-fffb", DT, model=model, options={"adapt": False})
    plant = perturbed_set(BENCHMARK_PARAMS, 2, 0)[1]
    res = run_case(1, ctrl, record, params=plant, seed=4)
    predicted = predicted_tracking_error(ctrl, plant, res.run.xd, DT)
    assert predicted == pytest.approx(res.criteria["J2_true"], rel=0.03)
    with pytest.raises(ValueError, match="fixed design"):
        predicted_tracking_error(design_controller("model-based-fffb", DT, model=model), plant, res.run.xd, DT)
