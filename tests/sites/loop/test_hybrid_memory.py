"""The hybrid loop's record is allocated before the first step: memory stays flat however long a
test runs (a half-hour soak grew its sites by hundreds of MiB when the record was lists)."""

import tracemalloc

import numpy as np

from rths.controllers import make_controller
from rths.emulator.setup import benchmark_setup
from rths.sites.loop.hybrid import StepSeries, run_hybrid
from rths.sites.loop.local import LocalSite
from rths.structures.benchmark import vrths_case
from rths.structures.ground_motion import elcentro
from rths.structures.integrators import make_integrator
from rths.structures.substructure import IntegratedSubstructure

DT = 1 / 1024


def _numerical(steps):
    case = vrths_case(1)
    ag = elcentro().scaled(0.4).resampled(1 / DT).accel[:steps]
    num = case.numerical
    load = np.outer(ag, -case.reference.M @ case.iota)
    return IntegratedSubstructure(make_integrator("rk4", num.M, num.C, num.K, DT), load, case.Gamma)


def test_the_loop_allocates_nothing_per_step():
    """Python memory traced between step 500 and the last step does not grow with the steps."""
    steps = 6000
    numerical = _numerical(steps)
    site = LocalSite(make_controller("pi-lead", DT), benchmark_setup(dt=DT, seed=0))
    traced = {}

    def on_step(k, *_):
        if k in (500, steps - 1):
            traced[k] = tracemalloc.get_traced_memory()[0]

    tracemalloc.start()
    try:
        run = run_hybrid(numerical, site, on_step=on_step)
    finally:
        tracemalloc.stop()
    assert run.steps == steps and not run.void
    grew = traced[steps - 1] - traced[500]
    # 5500 steps: lists of boxed floats and one response array per step grew ~1 MB here; the
    # preallocated record grows by nothing but the allocator's noise
    assert grew < 64 * 1024, f"{grew} bytes over {steps - 501} steps"
    assert run.x_hybrid.shape == (steps, numerical.response.size) and np.all(np.isfinite(run.xm))


def test_step_series_holds_what_was_appended_and_outgrows_its_estimate():
    s = StepSeries(10)
    values = np.arange(100) * 0.5
    for v in values:
        s.append(v)
    assert len(s) == 100 and np.array_equal(np.asarray(s), values)
    flags = StepSeries(3, bool)
    for v in (True, False, True):
        flags.append(v)
    assert np.asarray(flags).dtype == bool and np.asarray(flags).tolist() == [True, False, True]
    assert np.array(flags, dtype=float).tolist() == [1.0, 0.0, 1.0]
