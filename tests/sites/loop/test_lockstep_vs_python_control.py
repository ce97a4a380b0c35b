"""The step-by-step lockstep loop against python-control's closed loop of the same parts.

With noise and quantisation off the benchmark loop is LTI; :mod:`rths.analysis.lti` builds it with
``control.interconnect`` from the block diagram of Silva et al. 2020 (not from the emulator's code),
an RK4 map of the numerical substructure and Tustin-discretised controllers, and
``control.forced_response`` simulates it.  The lockstep loop must agree to round-off.
"""

import numpy as np
import pytest

from rths.analysis import lti
from rths.emulator import BENCHMARK_PARAMS
from rths.experiments.vrths import run_case
from rths.structures.benchmark import vrths_case
from rths.structures.ground_motion import elcentro

RATE = 4096.0
DT = 1 / RATE


@pytest.fixture(scope="module")
def record():
    gm = elcentro().scaled(0.25)
    n = int(6 * gm.rate_hz)  # the first 6 s (the strong motion starts at ~1.5 s)
    return type(gm)(dt=gm.dt, accel=gm.accel[:n], name=gm.name, source=gm.source)


def test_benchmark_plant_facts():
    """Silva et al. 2020: DC gain 1.0075; phase delay 25.0, 22.7, 19.0 ms at 1, 5, 10 Hz."""
    plant = lti.benchmark_plant(BENCHMARK_PARAMS)
    assert plant.dcgain()[0] == pytest.approx(1.0075, abs=5e-5)
    for f, delay_ms in [(1, 25.0), (5, 22.7), (10, 19.0)]:
        h = complex(np.squeeze(plant(2j * np.pi * f))[0])
        assert -np.angle(h) / (2 * np.pi * f) * 1e3 == pytest.approx(delay_ms, abs=0.05)


@pytest.mark.parametrize("controller,case", [("pi-lead", 1), ("none", 2), ("pi-lead", 4)])
def test_lockstep_matches_forced_response(record, controller, case):
    res = run_case(case, controller, record, rate_hz=RATE, integrator="rk4", noise=False, quantize=False)
    assert not res.void
    loop = lti.benchmark_loop(vrths_case(case), BENCHMARK_PARAMS, DT, controller=controller)
    ag = record.resampled(RATE).accel
    ref = lti.simulate_loop(loop, ag)
    scale = np.max(np.abs(ref["x1"]))
    assert scale > 1e-4  # a real response, not zeros
    run = res.run
    for got, want in [(run.xd, ref["x1"]), (run.xm, ref["xm"]), (run.x_hybrid[:, 2], ref["x3"])]:
        assert np.max(np.abs(got - want)) <= 1e-11 * scale
    fscale = np.max(np.abs(ref["fm"]))
    assert np.max(np.abs(run.fm - ref["fm"])) <= 1e-11 * fscale
