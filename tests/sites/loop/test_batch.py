"""The batched lockstep loop against the single loop, run by run.

Every run of a batch must be its own single run (:func:`rths.experiments.vrths.run_case`, the hybrid
loop one plant at a time) to round-off: the same steps, the same void reason, every recorded array
and every criterion.  Round-off can move a value across a rounding boundary of an 18-bit
converter now and then (the single and the batched run then differ by one converter step from
there on); the comparison allows that, at a few converter steps and on few samples, and nothing
else: a loop one sample out of step differs by a hundred times more.

The parts are checked against independent references too: the noise against each plant's own
:class:`~rths.emulator.sensors.BandLimitedNoise`, the substructures against
:class:`~rths.structures.substructure.IntegratedSubstructure`, the reference response against
:func:`rths.structures.response.exact_response` (modal, ``scipy.signal.lfilter``), the running
criteria against :func:`rths.analysis.criteria.evaluate` on whole histories.
"""

from __future__ import annotations

import numpy as np
import pytest

from rths.analysis.batch_criteria import RunningCriteria
from rths.analysis.criteria import evaluate
from rths.controllers.base import CONTROLLERS, Controller, available, design_controller
from rths.emulator import BENCHMARK_PARAMS, perturbed_set
from rths.emulator.sensors import DISPLACEMENT_M_PER_V, FORCE_N_PER_V, BandLimitedNoise, Converter
from rths.experiments.vrths import run_case
from rths.experiments.vrths_batch import BenchmarkRun, run_benchmark_batch
from rths.structures.ground_motion import GroundMotion, elcentro

DT = 1 / 4096
LSB_X = Converter(18, 3.8, DISPLACEMENT_M_PER_V).lsb
LSB_F = Converter(20, 15.2, FORCE_N_PER_V).lsb


@pytest.fixture(scope="module")
def record():
    """The first 2.5 s of the built-in El Centro 1940 record x0.4 (its strong motion starts at ~1.5 s)."""
    gm = elcentro()
    return GroundMotion(gm.dt, gm.accel[: int(2.5 / gm.dt)], name="elcentro-2.5s").scaled(0.4)


@pytest.fixture(scope="module")
def model():
    from rths.sites.lab.identification import identify_benchmark_plant

    return identify_benchmark_plant(dt=DT, seed=12345)


def _design(name, model, case=1):
    options = {}
    if name == "efc":
        from rths.controllers.efc import pseudo_dynamic_stiffness
        from rths.structures.benchmark import vrths_case

        part = vrths_case(case).partition
        num = part.numerical
        options["k_pd"] = pseudo_dynamic_stiffness(num.M, num.C, num.K, part.Gamma, DT)
    return design_controller(name, DT, model=model, options=options)


def assert_same_run(single, batched):
    """``batched`` (a HybridResult) is ``single`` to round-off, converter steps aside."""
    assert batched.steps == single.steps
    assert batched.void == single.void and batched.void_reason == single.void_reason
    quantized = {"xm": 4 * LSB_X, "u": 4 * LSB_X, "fm": 4 * LSB_F}
    for name in ("xd", "xm", "fm", "u", "x_hybrid", "true_x", "true_f"):
        a, b = np.asarray(getattr(single, name)), np.asarray(getattr(batched, name))
        assert a.shape == b.shape, name
        scale = max(float(np.max(np.abs(a))), 1e-30)
        d = np.abs(a - b)
        roundoff = d <= 1e-9 * scale
        # where a converter code moved: a few converter steps (a physical response to them)
        allowed = quantized.get(name, 1e-4 * scale)
        assert np.all(d <= max(allowed, 1e-9 * scale)), (name, float(d.max()), allowed)
        assert np.mean(roundoff) >= 0.9, (name, float(np.mean(roundoff)))


def assert_same_criteria(single: dict, batched: dict):
    assert set(single) == set(batched)
    for key, v in single.items():
        w = batched[key]
        if isinstance(v, float) and np.isfinite(v):
            assert w == pytest.approx(v, rel=1e-4, abs=1e-6), key
        else:
            assert (v == w) or (isinstance(v, float) and np.isnan(v) and np.isnan(w)), (key, v, w)


def _runs(record, cases=(1, 3), n_perturbed=2):
    plants = [(BENCHMARK_PARAMS, 0)] + [(p, 1 + i) for i, p in enumerate(perturbed_set(BENCHMARK_PARAMS, n_perturbed, 0))]
    return [BenchmarkRun(case, record, p, s) for case in cases for p, s in plants]


def _check_batch(runs, ctrl, **kw):
    out = run_benchmark_batch(runs, ctrl, keep=range(len(runs)), **kw)
    for i, run in enumerate(runs):
        single = run_case(run.case, ctrl, run.record, params=run.params, seed=run.seed, **kw)
        assert_same_run(single.run, out.kept[i].run)
        assert_same_criteria(single.criteria, out.criteria[i])
        np.testing.assert_allclose(out.kept[i].x_reference, single.x_reference, rtol=0, atol=0)
    return out


# ---------------------------------------------------------------------------------------------
# the parts
# ---------------------------------------------------------------------------------------------
def test_batched_noise_is_each_plants_own_sequence():
    from rths.emulator.batch import BatchNoise

    seeds = np.random.SeedSequence(7).spawn(3)
    sources = [BandLimitedNoise(rms, s, block=64) for rms, s in zip((1.0, 2e-5, 3.0), seeds)]
    batch = BatchNoise(sources)
    rows = np.array([batch.next().copy() for _ in range(200)])  # past three block boundaries
    for r, src in enumerate(sources):
        src.reset()
        assert np.array_equal(rows[:, r], src.samples(200))
    batch.reset()
    assert np.array_equal(batch.next(), rows[0])


@pytest.mark.parametrize("scheme", ["rk4", "alpha-os", "newmark", "cr"])
def test_batched_substructure_equals_integrated_substructure(scheme):
    from rths.structures.batch import BatchGroundMotion, BatchSubstructure
    from rths.structures.benchmark import vrths_case
    from rths.structures.integrators import make_integrator
    from rths.structures.substructure import IntegratedSubstructure

    rng = np.random.default_rng(3)
    ags = [rng.standard_normal(300), rng.standard_normal(240)]
    cases = [vrths_case(c) for c in (1, 2, 2)]
    its = [make_integrator(scheme, b.partition.numerical.M, b.partition.numerical.C, b.partition.numerical.K, DT)
           for b in cases[:2]]
    batch = BatchSubstructure([its[0], its[1], its[1]], BatchGroundMotion([ags[0], ags[0], ags[1]]),
                              np.array([-b.partition.reference.M @ b.iota for b in cases]))
    singles = []
    for b, ag in zip(cases, (ags[0], ags[0], ags[1])):
        num = b.partition.numerical
        singles.append(IntegratedSubstructure(make_integrator(scheme, num.M, num.C, num.K, DT),
                                              np.outer(ag, -b.partition.reference.M @ b.iota), b.partition.Gamma))
    got = [np.array(batch.reset())]
    want = [np.array([s.reset() for s in singles]).T]
    resp_got, resp_want = [batch.response.copy()], [np.array([s.response for s in singles]).T]
    forces = rng.standard_normal((240, 3)) * 100.0
    for k in range(1, 240):
        got.append(np.array(batch.step(k, forces[k - 1])))
        want.append(np.array([s.step(k, forces[k - 1, r]) for r, s in enumerate(singles)]).T)
        resp_got.append(batch.response.copy())
        resp_want.append(np.array([s.response for s in singles]).T)
    for g, w in ((got, want), (resp_got, resp_want)):
        g, w = np.array(g), np.array(w)   # (steps, x/v/a or DOF, run)
        scale = np.max(np.abs(w), axis=0)
        assert np.all(np.abs(g - w) <= 1e-12 * scale)


def test_batched_reference_equals_exact_response(record):
    from rths.structures.batch import BatchGroundMotion, BatchReference
    from rths.structures.benchmark import reference_response, vrths_case

    ag = record.resampled(4096.0).accel
    params = [BENCHMARK_PARAMS, *perturbed_set(BENCHMARK_PARAMS, 2, 5)]
    cases = [vrths_case(c) for c in (1, 4, 3)]
    structures = []
    for b, p in zip(cases, params):
        g = b.partition.Gamma[:, 0]
        num = b.partition.numerical
        structures.append((num.M + p.me * np.outer(g, g), num.C + p.ce * np.outer(g, g),
                           num.K + p.ke * np.outer(g, g), -b.partition.reference.M @ b.iota))
    ref = BatchReference(structures, BatchGroundMotion([ag] * 3), DT)
    rows = [ref.reset()] + [ref.step() for _ in range(ag.size - 1)]
    got = np.array(rows)  # (N, 3, R)
    for r, (b, p) in enumerate(zip(cases, params)):
        want = reference_response(b, p, ag, DT)
        assert np.max(np.abs(got[:, :, r] - want)) <= 1e-9 * np.max(np.abs(want))


def test_running_criteria_equal_evaluate_on_whole_histories():
    """Chunks of unequal runs (two end inside a chunk) against ``evaluate`` of each whole history."""
    rng = np.random.default_rng(11)
    n = [5000, 3100, 4000]
    R, N = len(n), max(n)
    t = np.arange(N) * DT
    xd = np.stack([1e-3 * np.sin(2 * np.pi * f * t + ph) + 1e-4 for f, ph in ((3.6, 0.1), (1.2, 1.0), (7.0, 2.0))], axis=1)
    xm = np.roll(xd, 7, axis=0) + 1e-6 * rng.standard_normal((N, R))
    xt = xm + 1e-7 * rng.standard_normal((N, R))
    ft = 1e6 * xt
    xh = np.stack([xd * (1 + 0.1 * f) for f in range(3)], axis=1)
    xr = xh + 1e-5 * rng.standard_normal(xh.shape)
    crit = RunningCriteria(R, DT)
    for start in range(0, N, 1024):
        s = slice(start, min(start + 1024, N))
        valid = np.clip(np.array(n) - start, 0, s.stop - s.start)
        crit.update(xd[s], xm[s], xt[s], ft[s], xh[s], xr[s], valid)
    for r in range(R):
        m = n[r]
        want = evaluate(DT, xd[:m, r], xm[:m, r], xh[:m, :, r], xr[:m, :, r], sensor_error=xm[:m, r] - xt[:m, r],
                        true_x=xt[:m, r])
        got = crit.result(r)
        assert got["J1"] == want["J1"] == pytest.approx(7 * DT * 1e3)
        for key, value in want.items():
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        assert crit.peak_force(r) == np.max(np.abs(ft[:m, r]))


# ---------------------------------------------------------------------------------------------
# the loop: every run is its single run
# ---------------------------------------------------------------------------------------------
FAST = ["pi-lead", "model-based-fffb"]


@pytest.mark.parametrize("name", FAST)
def test_batched_runs_equal_single_runs(name, record, model):
    _check_batch(_runs(record), _design(name, model))


@pytest.mark.slow  # every other controller: about 30 s
@pytest.mark.parametrize("name", sorted(n for n in available() if n not in FAST and CONTROLLERS[n].batchable))
def test_every_batchable_controller_equals_its_single_runs(name, record, model):
    cases = (1,) if name == "efc" else (1, 3)   # efc is designed per case (k_pd)
    _check_batch(_runs(record, cases=cases), _design(name, model))


@pytest.mark.slow  # the batched forms of options the defaults do not reach: about 15 s
@pytest.mark.parametrize("name,options", [
    ("ls-extrapolation", {"adapt": True}),
    ("model-based-fffb", {"adapt": False}),
    ("model-based-fffb", {"realisation": "lowpass"}),
    ("model-based-fffb", {"realisation": "trial"}),
    ("model-based-fffb", {"feedback": False}),
    ("multi-metric", {"adapt": True}),
    ("amb", {"adapt": False}),
])
def test_batched_options_equal_single_runs(name, options, record, model):
    ctrl = design_controller(name, DT, model=model, options=options)
    _check_batch(_runs(record, cases=(2,), n_perturbed=1), ctrl)


def test_every_controller_lists_whether_it_batches():
    from rths.controllers.batch import BATCHABLE

    for name, cls in CONTROLLERS.items():
        assert cls.batchable == (cls in BATCHABLE), name


def test_runs_of_different_records_and_lengths_share_a_batch(record, model):
    ctrl = _design("pi-lead", model)
    short = GroundMotion(record.dt, record.accel[: int(1.8 / record.dt)], name="short")
    kobe_like = GroundMotion(0.01, 0.3 * np.sin(2 * np.pi * 1.5 * np.arange(230) * 0.01), name="sine")
    runs = [BenchmarkRun(1, record), BenchmarkRun(2, short, seed=4), BenchmarkRun(1, kobe_like, seed=2),
            BenchmarkRun(2, record, perturbed_set(BENCHMARK_PARAMS, 1, 9)[0], seed=3)]
    out = _check_batch(runs, ctrl)
    assert len(set(out.steps)) == 3


def test_a_void_plant_stops_contributing_and_the_others_go_on(record, model):
    """One run reaches the stroke (its record x60); it ends at its single run's step with its
    reason, and the others are what they are without it in the batch."""
    ctrl = _design("pi-lead", model)
    strong = record.scaled(60.0)
    runs = _runs(record, cases=(1,), n_perturbed=1)
    with_void = runs[:1] + [BenchmarkRun(1, strong, seed=5)] + runs[1:]
    out = _check_batch(with_void, ctrl)
    assert out.criteria[1]["void"] and "stroke" in out.criteria[1]["void_reason"]
    assert out.steps[1] < out.steps[0]
    assert all(out.criteria[1][k] is None for k in ("J1", "J2", "J4"))
    alone = run_benchmark_batch(runs, ctrl)
    for a, b in zip(alone.criteria, [out.criteria[0], out.criteria[2]]):
        assert a == b


def test_a_rejected_target_ends_its_run_as_the_single_loop_does(record, model):
    from rths.controllers.batch import batch_controller
    from rths.emulator.batch import BatchSetup
    from rths.experiments.vrths import default_setup
    from rths.sites.loop.batch import run_batched
    from rths.sites.loop.hybrid import TargetLimits, run_hybrid
    from rths.sites.loop.local import LocalSite
    from rths.structures.batch import BatchGroundMotion, BatchSubstructure
    from rths.structures.benchmark import vrths_case
    from rths.structures.integrators import make_integrator
    from rths.structures.substructure import IntegratedSubstructure

    ctrl = _design("pi-lead", model)
    ag = record.resampled(4096.0).accel
    limits = TargetLimits(displacement=1e-4, increment=2e-7)
    bc = vrths_case(1)
    num, b = bc.partition.numerical, -bc.partition.reference.M @ bc.iota
    it = make_integrator("rk4", num.M, num.C, num.K, DT)
    scales = (1.0, 0.1, 3.0)
    batch = run_batched(BatchSubstructure([it] * 3, BatchGroundMotion([ag * s for s in scales]), np.array([b] * 3)),
                        BatchSetup([default_setup(BENCHMARK_PARAMS, DT, 0) for _ in scales]),
                        batch_controller(ctrl, 3), limits=limits, keep=range(3))
    for r, s in enumerate(scales):
        single = run_hybrid(IntegratedSubstructure(make_integrator("rk4", num.M, num.C, num.K, DT), np.outer(ag * s, b),
                                                   bc.partition.Gamma),
                            LocalSite(ctrl, default_setup(BENCHMARK_PARAMS, DT, 0)), limits=limits)
        assert_same_run(single, batch.records[r])
    assert batch.void.tolist() == [True, False, True]
    assert "target rejected" in batch.void_reason[0]


def test_benchmark_with_perturbed_plants_batches_with_the_same_json(record, model):
    from rths.experiments.vrths import run_benchmark

    kw = {"record_name": "elcentro-2.5s", "scale": 1.0, "cases": (1, 2), "perturbed": 2, "seed": 3, "model": model}
    nominal_b, nominal_s = {}, {}
    a = run_benchmark("model-based-fffb", record, batch=True, nominal_results=nominal_b, **kw)
    b = run_benchmark("model-based-fffb", record, batch=False, nominal_results=nominal_s, **kw)

    def same(x, y, path=""):
        if isinstance(x, dict):
            assert set(x) == set(y), path
            for k in x:
                if k != "wall_s":
                    same(x[k], y[k], f"{path}.{k}")
        elif isinstance(x, float):
            assert y == pytest.approx(x, rel=1e-4, abs=1e-6), path
        else:
            assert x == y, path

    same(a, b)
    for case in (1, 2):
        assert_same_run(nominal_s[case].run, nominal_b[case].run)


def test_what_cannot_batch_says_why():
    from rths.controllers.batch import batch_controller
    from rths.emulator import PhysicalTransferSystem
    from rths.emulator.batch import BatchSetup
    from rths.emulator.setup import benchmark_setup

    class Custom(Controller):
        name = "custom"

        def reset(self):
            pass

        def step(self, xd, xm, fm, vd=None, ad=None):
            return xd

    with pytest.raises(ValueError, match="cannot step a batch"):
        batch_controller(Custom(DT), 3)
    with pytest.raises(ValueError, match="run 1: cannot batch"):
        BatchSetup([benchmark_setup(dt=DT), benchmark_setup(dt=DT, transfer_system=PhysicalTransferSystem(dt=DT))])
    with pytest.raises(ValueError, match="same limits"):
        from rths.emulator.limits import Limits

        BatchSetup([benchmark_setup(dt=DT), benchmark_setup(dt=DT, limits=Limits(stroke=1e-3))])
