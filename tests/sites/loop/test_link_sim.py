"""Policies over a modelled link: with no delay each reduces to the lockstep loop; over a link
beyond the critical delay plain realtime goes unstable as predicted; predicted (Smith + jitter
buffer) and continuous complete."""

import copy
import json

import numpy as np
import pytest

from rths.analysis.criteria import evaluate
from rths.analysis.stability import vrths_margin
from rths.bus.link_model import WanProfile
from rths.controllers import make_controller
from rths.emulator import BENCHMARK_PARAMS
from rths.emulator.setup import benchmark_setup
from rths.seams import ExperimentalSite
from rths.sites.loop.hybrid import run_hybrid
from rths.sites.loop.link_sim import (
    ClockedLinkSite,
    ContinuousLinkSite,
    continuous_pace,
    probe_round_trip,
    simulate_continuous,
    simulate_predicted,
    simulate_realtime,
)
from rths.sites.loop.local import LocalSite
from rths.sites.loop.timescale import ModelLab
from rths.structures.benchmark import reference_response, vrths_case
from rths.structures.ground_motion import elcentro
from rths.structures.integrators import make_integrator
from rths.structures.substructure import IntegratedSubstructure

DT = 1 / 4096
CASE = vrths_case(1)
NONE = WanProfile(distribution="constant")


def _numerical(seconds, ratio=1, integrator="rk4"):
    h = ratio * DT
    ag = elcentro().scaled(0.4).resampled(1 / h).accel[: int(seconds / h)]
    num = CASE.numerical
    load = np.outer(ag, -CASE.reference.M @ CASE.iota)
    return IntegratedSubstructure(make_integrator(integrator, num.M, num.C, num.K, h), load, CASE.Gamma), ag


def _lockstep(ctrl, seconds, seed=0):
    num, ag = _numerical(seconds)
    return run_hybrid(num, LocalSite(ctrl, benchmark_setup(dt=DT, seed=seed))), ag


@pytest.fixture(scope="module")
def model():
    from rths.experiments.vrths import identify_nominal

    return identify_nominal(DT)


def test_without_delay_realtime_and_continuous_are_the_lockstep_loop():
    ctrl = make_controller("pi-lead", DT)
    ref, _ = _lockstep(ctrl, 3.0, seed=4)
    for run in (simulate_realtime(_numerical(3.0)[0], benchmark_setup(dt=DT, seed=4), ctrl, NONE, NONE),
                simulate_continuous(_numerical(3.0)[0], benchmark_setup(dt=DT, seed=4), ctrl, NONE, NONE, 1)):
        assert not run.void and run.slowdown == pytest.approx(1.0, rel=1e-3)
        for key in ("xd", "xm", "fm", "x_hybrid"):
            np.testing.assert_array_equal(getattr(run, key), getattr(ref, key), err_msg=f"{run.policy} {key}")


def test_without_delay_predicted_is_the_lockstep_loop_to_round_off(model):
    """The Smith correction f_hat + (f - f_hat) with no delay is the measured force itself."""
    ctrl = make_controller("pi-lead", DT)
    ref, _ = _lockstep(ctrl, 3.0, seed=4)
    run = simulate_predicted(_numerical(3.0)[0], benchmark_setup(dt=DT, seed=4), ctrl, NONE, NONE,
                             ModelLab(make_controller("pi-lead", DT), model, DT), playout_s=0.0)
    assert not run.void and run.counters["late"] == 0
    for key in ("xd", "xm", "fm", "x_hybrid"):
        np.testing.assert_allclose(getattr(run, key), getattr(ref, key), rtol=1e-9, atol=1e-12, err_msg=key)


def test_forced_realtime_confirms_the_predicted_critical_delay():
    """pi-lead, case 1: the partition's critical round trip is 9.8 ms.  Over a 6 ms link the run
    completes; over 14 ms it goes unstable (void at the actuator limits)."""
    crit = vrths_margin(1, "pi-lead").link_delay_s
    assert 0.009 < crit < 0.0105
    ctrl = make_controller("pi-lead", DT)
    short = WanProfile(delay_ms=3.0, distribution="constant")
    far = WanProfile(delay_ms=7.0, distribution="constant")
    ok = simulate_realtime(_numerical(10.0)[0], benchmark_setup(dt=DT, seed=0), ctrl, short, short)
    bad = simulate_realtime(_numerical(10.0)[0], benchmark_setup(dt=DT, seed=0), ctrl, far, far)
    assert not ok.void
    assert bad.void and ("void" in bad.void_reason or "unstable" in bad.void_reason)


def test_predicted_runs_in_real_time_where_realtime_is_refused(model):
    """20 +/- 2 ms of round trip, twice pi-lead's critical delay: with the jitter buffer and the
    Smith predictor the run completes in real time with criteria close to the local run's."""
    ctrl = make_controller("pi-lead", DT)
    seconds = 8.0
    local, ag = _lockstep(ctrl, seconds)
    xr = reference_response(CASE, BENCHMARK_PARAMS, ag, DT)
    up, down = WanProfile.round_trip(20.0, 2.0, seed=1), WanProfile.round_trip(20.0, 2.0, seed=2)
    _, one_way, _ = probe_round_trip(up, down, n=4000, spacing_s=DT)
    run = simulate_predicted(_numerical(seconds)[0], benchmark_setup(dt=DT, seed=0), ctrl, up, down,
                             ModelLab(copy.deepcopy(ctrl), model, DT), playout_s=one_way.p99_s + 0.002)
    assert not run.void and run.slowdown == pytest.approx(1.0, rel=1e-3)
    got, base = run.criteria(xr), evaluate(DT, local.xd, local.xm, local.x_hybrid, xr)
    assert abs(got["J4"] - base["J4"]) < 2.0
    assert run.counters["smith_model_error"] < 0.05
    assert run.counters["round_trip_periods"] * DT > 0.01  # the targets really waited about 12 ms


@pytest.mark.slow
def test_continuous_completes_over_a_long_link_and_reports_its_slowdown(model):
    """40 ms of round trip, four times pi-lead's critical delay: continuous testing at the pace
    the round trip allows completes; the simulated time no longer carries the link's delay, so
    the response is at least as close to the reference as the local real-time run's."""
    ctrl = make_controller("pi-lead", DT)
    seconds, ratio = 3.0, 16
    local, ag = _lockstep(ctrl, seconds)
    xr_local = reference_response(CASE, BENCHMARK_PARAMS, ag, DT)
    up, down = WanProfile.round_trip(40.0, 4.0, seed=1), WanProfile.round_trip(40.0, 4.0, seed=2)
    rtt, _, _ = probe_round_trip(up, down, n=500, spacing_s=0.01)
    pace = continuous_pace(rtt.p99_s, ratio * DT, DT)
    num, ag16 = _numerical(seconds, ratio, "cr")
    sp = model.specimen
    M = num.integrator.M.copy()
    M[0, 0] += sp["m"]
    C = num.integrator.C.copy()
    C[0, 0] += sp["c"]
    num = IntegratedSubstructure(make_integrator("cr", M, C, num.integrator.K, ratio * DT), num.load, CASE.Gamma)
    run = simulate_continuous(num, benchmark_setup(dt=DT, seed=0), ctrl, up, down, pace, rate_forces=(sp["m"], sp["c"]))
    assert not run.void
    assert run.slowdown == pytest.approx(pace / ratio, rel=0.05) and run.slowdown > 10
    got = run.criteria(reference_response(CASE, BENCHMARK_PARAMS, ag16, ratio * DT))
    base = evaluate(DT, local.xd, local.xm, local.x_hybrid, xr_local)
    assert got["J4"] < base["J4"]


def test_the_policies_are_experimental_sites_that_run_hybrid_drives():
    """The link policies are sites behind the one seam; their runs are the one result type,
    whose JSON form reads back (no NaN, numpy numbers as Python's)."""
    ctrl = make_controller("pi-lead", DT)
    assert isinstance(ClockedLinkSite(benchmark_setup(dt=DT), ctrl, NONE, NONE, 10), ExperimentalSite)
    assert isinstance(ContinuousLinkSite(benchmark_setup(dt=DT), ctrl, NONE, NONE, 10, 4, 4 * DT), ExperimentalSite)
    link = WanProfile(delay_ms=2.0, distribution="constant")
    run = simulate_continuous(_numerical(0.5, ratio=4, integrator="cr")[0], benchmark_setup(dt=DT, seed=1), ctrl,
                              link, link, 4)
    assert run.policy == "continuous" and run.dt_step == 4 * DT and run.ticks > run.steps
    back = json.loads(json.dumps(run.to_dict(arrays=True), allow_nan=False))
    assert back["steps"] == run.steps and back["ticks"] == len(back["xd"]) == run.ticks
    assert back["counters"]["pace"] == 4 and back["slowdown"] == pytest.approx(run.slowdown)
    np.testing.assert_array_equal(back["x_hybrid"], run.x_hybrid)
    # the lab held while each target crossed the 4 ms round trip: 2 ms each way, 16 periods of
    # 1/4096 s per target at most, so the run is slower than the 4 planned periods per step
    assert run.lab_s > run.sim_s
