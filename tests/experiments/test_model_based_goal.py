"""The model-based claim on a reduced campaign of the virtual RTHS benchmark (Silva et al. 2020).

``model-based-fffb``, one design from the identified nominal model, on the benchmark's El Centro
record x0.4, case 1, the nominal plant and the first four perturbed plants of the benchmark's
distribution (seed 0): no void, ``J2_true`` <= 0.5 % nominal and <= 1.0 % perturbed,
``J1_signed`` within +/-0.25 ms (issue 7).  The same design without the online adaptation of its
feedforward (the fixed design) misses the goal on these plants: the adaptation is what buys it.
The full campaign (three records, four cases, 20 perturbed plants, every controller) is
``examples/campaign_controller_comparison.toml`` (``rths campaign``).
"""


import numpy as np
import pytest

pytestmark = pytest.mark.slow  # two batches of five 41 s benchmark runs and one identification

DT = 1 / 4096


@pytest.fixture(scope="module")
def campaign(shared_data):
    DATA = shared_data("vrths-benchmark", "elcentro.csv")
    from rths.controllers.base import design_controller
    from rths.emulator import BENCHMARK_PARAMS, perturbed_set
    from rths.experiments.vrths import identify_nominal
    from rths.experiments.vrths_batch import BenchmarkRun, run_benchmark_batch
    from rths.structures.ground_motion import read_csv

    record = read_csv(DATA).scaled(0.4)
    model = identify_nominal(DT)
    plants = [(BENCHMARK_PARAMS, 0)] + [(p, 1 + i) for i, p in enumerate(perturbed_set(BENCHMARK_PARAMS, 4, 0))]
    out = {}
    for label, options in (("adaptive", {}), ("fixed", {"adapt": False})):
        ctrl = design_controller("model-based-fffb", DT, model=model, options=options)
        # one batched loop over the five plants: the same criteria as five runs of run_case
        # (tests/sites/loop/test_batch.py), in a fraction of the time
        out[label] = run_benchmark_batch([BenchmarkRun(1, record, p, s) for p, s in plants], ctrl).criteria
    return out


def test_model_based_fffb_meets_the_goal(campaign):
    runs = campaign["adaptive"]
    assert not any(r["void"] for r in runs)
    assert runs[0]["J2_true"] <= 0.5
    assert max(r["J2_true"] for r in runs[1:]) <= 1.0
    assert max(abs(r["J1_signed"]) for r in runs) <= 0.25
    # the measured J2 carries the sensor noise: it is far above what the actuator did
    assert all(r["J2"] > 3 * r["J2_true"] for r in runs)


def test_the_fixed_design_misses_it_on_the_same_plants(campaign):
    fixed, adaptive = campaign["fixed"], campaign["adaptive"]
    assert max(r["J2_true"] for r in fixed[1:]) > 1.0
    assert max(abs(r["J1_signed"]) for r in fixed) > 0.25
    for f, a in zip(fixed, adaptive):  # plant by plant, the adaptation helps
        assert a["J2_true"] < f["J2_true"]
    assert np.mean([a["J2_true"] for a in adaptive]) < 0.6 * np.mean([f["J2_true"] for f in fixed])
