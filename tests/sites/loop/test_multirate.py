"""``MultiRate`` behind the one hybrid loop: identical to the single-rate loop at ratio 1, the
physics of the held force at higher ratios, and the soak's late targets without a kink.

Oracles: the single-rate lockstep loop (bit for bit at ratio 1); the same loop with the target
delayed by whole periods (a ratio ``r`` holds the measured force over ``r`` periods instead of
one: ``(r - 1) / 2`` periods more delay, so ``r = 3`` and ``r = 5`` equal one and two periods);
and the on-time run of the same test (what a late-target run must come back to).
"""

from collections import deque

import numpy as np
import pytest

from rths.analysis.criteria import evaluate
from rths.controllers import make_controller
from rths.controllers.base import design_controller
from rths.emulator import BENCHMARK_PARAMS
from rths.emulator.limits import Limits
from rths.emulator.setup import benchmark_setup
from rths.experiments.vrths import identify_nominal
from rths.seams import NO_DEADLINE
from rths.sites.loop.hybrid import run_hybrid
from rths.sites.loop.local import LocalSite
from rths.sites.loop.multirate import MultiRate
from rths.structures.benchmark import reference_response, vrths_case
from rths.structures.ground_motion import elcentro
from rths.structures.integrators import make_integrator
from rths.structures.substructure import IntegratedSubstructure

CASE = vrths_case(1)


class DelayedTarget:
    """The controller sees the target ``d`` periods late (a pure delay in the loop)."""

    uses_trial_derivatives = False

    def __init__(self, ctrl, d):
        self.ctrl, self.d = ctrl, d

    def reset(self):
        self.ctrl.reset()
        self.q = deque([0.0] * self.d)

    def step(self, xd, xm, fm, vd=None, ad=None):
        self.q.append(xd)
        return self.ctrl.step(self.q.popleft(), xm, fm)


def _numerical(rate, seconds, integrator="rk4"):
    ag = elcentro().scaled(0.4).resampled(rate).accel[: int(seconds * rate)]
    load = np.outer(ag, -CASE.reference.M @ CASE.iota)
    num = CASE.numerical
    return IntegratedSubstructure(make_integrator(integrator, num.M, num.C, num.K, 1 / rate), load, CASE.Gamma), ag


@pytest.mark.parametrize("name", ["pi-lead", "linear-acceleration"])
def test_ratio_one_is_the_single_rate_loop_bit_for_bit(name):
    """Same command, measurement, force and response arrays; linear-acceleration checks that the
    trial velocity and acceleration reach the controller as in the single-rate loop."""
    fast = 4096.0
    ctrl = make_controller(name, 1 / fast)
    num, _ = _numerical(fast, 5.0)
    ref = run_hybrid(num, LocalSite(ctrl, benchmark_setup(dt=1 / fast, seed=7)))
    num, _ = _numerical(fast, 5.0)
    mr = MultiRate(LocalSite(ctrl, benchmark_setup(dt=1 / fast, seed=7)), 1, 1 / fast)
    mr.prepare(num.n_steps)
    run = run_hybrid(num, mr)
    assert not run.void and run.steps == ref.steps
    for key in ("xd", "xm", "fm", "u", "x_hybrid", "true_x"):
        np.testing.assert_array_equal(getattr(run, key), getattr(ref, key), err_msg=key)
    g = mr.generators[0]
    assert g.late_steps == g.extrapolated == g.held == 0 and g.blends == 0


@pytest.mark.slow
def test_higher_ratios_add_the_delay_of_the_held_force():
    """Ratio r holds the measured force over r periods instead of one: (r - 1) / 2 periods more
    delay in the loop, which is negative damping on the first mode.  At r = 3 and 5 the response
    criteria equal those of the single-rate loop with 1 and 2 periods of extra delay (within 0.05
    points), while the tracking at the actuator's rate stays that of the single-rate run (the
    generated command is C2 and exact at the targets)."""
    fast, seconds = 4096.0, 20.0
    ctrl = make_controller("pi-lead", 1 / fast)
    crit = {}
    for d in (0, 1, 2):
        num, ag = _numerical(fast, seconds)
        run = run_hybrid(num, LocalSite(DelayedTarget(ctrl, d) if d else ctrl, benchmark_setup(dt=1 / fast, seed=0)))
        xr = reference_response(CASE, BENCHMARK_PARAMS, ag, 1 / fast)
        crit[("lockstep", d)] = evaluate(1 / fast, run.xd, run.xm, run.x_hybrid, xr)
    assert crit[("lockstep", 1)]["J4"] - crit[("lockstep", 0)]["J4"] > 1.0   # the comparison can fail
    for r, d in ((3, 1), (5, 2)):
        num, ag = _numerical(fast / r, seconds)
        mr = MultiRate(LocalSite(ctrl, benchmark_setup(dt=1 / fast, seed=0)), r, 1 / fast)
        mr.prepare(num.n_steps)
        run = run_hybrid(num, mr)
        assert not run.void
        got = evaluate(r / fast, run.xd, run.xm, run.x_hybrid, reference_response(CASE, BENCHMARK_PARAMS, ag, r / fast))
        for key in ("J4", "J5", "J6", "J7", "J8", "J9"):
            assert got[key] == pytest.approx(crit[("lockstep", d)][key], abs=0.05), (r, key)
        assert mr.tracking_criteria()["J2"] == pytest.approx(crit[("lockstep", 0)]["J2"], abs=0.05)


class LateLink:
    """The numerical site's trials reach a multi-rate lab on a schedule (as over a link): trial
    ``k`` is handed to the lab at actuator period ``arrival(k)`` (the lab's ``source``)."""

    def __init__(self, lab: MultiRate, arrival) -> None:
        self.lab, self.arrival = lab, arrival
        self.n_actuators = lab.n_actuators
        lab.attach(None, source=self.release)
        self.pending: dict[int, tuple] = {}

    def release(self) -> None:
        j = self.lab.tick
        for k in [k for k in self.pending if self.arrival(k) <= j]:
            self.lab.set_trial(k, *self.pending.pop(k))

    def reset(self, period=0.0):
        self.lab.reset(period)
        self.pending.clear()

    def set_trial(self, k, xd, vd=None, ad=None, aux=None):
        if k == 0:
            self.lab.set_trial(0, xd, vd, ad)
        else:
            self.pending[k] = (xd, vd, ad)

    def get_daq(self, k, deadline=NO_DEADLINE):
        return self.lab.get_daq(k)

    def __getattr__(self, name):   # void, command, truth, late, latency: the lab's
        return getattr(self.lab, name)


def _soak_arrivals(n_steps, ratio, dt, seed=5):
    """The soak's pattern: a trial normally arrives a period after the measurement it answers;
    one in ten a step or two later; link spikes of 20 ms (the soak's spike:link) every 2 s, and
    one of 60 ms, during which nothing arrives."""
    rng = np.random.default_rng(seed)
    normal = (np.arange(n_steps + 1) - 1) * ratio + 1
    late = rng.random(n_steps + 1) < 0.1
    arrive = normal + late * rng.integers(ratio, 2 * ratio + 1, n_steps + 1)
    spikes = [(s, 0.02) for s in np.arange(1.0, n_steps * ratio * dt, 2.0)] + [(4.5, 0.06)]
    for start, length in spikes:
        a, b = int(start / dt), int((start + length) / dt)
        arrive = np.where((arrive >= a) & (arrive < b), b, arrive)
    return lambda k: int(arrive[k])


def test_the_multi_rate_lab_rides_the_soak_s_late_targets_without_a_kink():
    """The lab (model-based-fffb on the benchmark plant, 1024 Hz, numerical site at 256 Hz)
    through the soak's late-target pattern: the run completes within the plant's limits, the
    command's jerk stays within the generator's bound (where the old predictor-corrector's hold
    stopped the command's velocity in one period and the feedforward turned it into an 88.7 mm
    spike), and the feedforward's command follows the on-time run's, but for the holds."""
    fast, ratio, seconds = 1024.0, 4, 8.0
    dt = 1 / fast
    ctrl = design_controller("model-based-fffb", dt, identify=identify_nominal)
    runs = {}
    for late in (False, True):
        num, _ = _numerical(fast / ratio, seconds)
        setup = benchmark_setup(dt=dt, seed=0, limits=Limits(7e-3, 0.3, 8900.0))
        lab = MultiRate(LocalSite(ctrl, setup), ratio, dt)
        lab.prepare(num.n_steps)
        site = LateLink(lab, _soak_arrivals(num.n_steps, ratio, dt)) if late else lab
        run = run_hybrid(num, site)
        assert not run.void, run.void_reason
        runs[late] = (lab, run, lab.tracking())
    lab, run, fast_rec = runs[True]
    g = lab.generators[0]
    assert g.late_steps > 50 and g.held > 0 and g.monitor.late_episodes >= 4
    xd = fast_rec["xd"]
    jerk = np.diff(xd, 3) / dt ** 3
    assert np.max(np.abs(jerk)) < 2 * g.j_lim
    # away from the holds the lab's command (the feedforward and feedback's) is the on-time run's
    on_time = runs[False][2]["xd"]
    t = np.arange(xd.size) * dt
    calm = (t > 0.5) & (t < 0.95)
    assert np.max(np.abs(xd[calm] - on_time[calm])) < 2e-5
    # and the actuator follows the braking and rejoining command: its worst error a tenth of a mm
    assert np.max(np.abs(fast_rec["x_true"] - xd)) < 2e-4
    assert abs(lab.tracking_criteria()["J2_true"] - runs[False][0].tracking_criteria()["J2_true"]) < 0.5


def test_a_lab_whose_targets_stop_aborts_after_the_hold_with_the_reason():
    """Trials stop after step 20: the lab extrapolates, brakes to rest, holds, then stops the
    run with the late-data reason (the numerical loop sees the site void)."""
    fast, ratio = 1024.0, 4
    dt = 1 / fast
    num, _ = _numerical(fast / ratio, 3.0)
    lab = MultiRate(LocalSite(make_controller("pi-lead", dt), benchmark_setup(dt=dt, seed=0)), ratio, dt,
                    extrapolate_s=0.01, hold_s=0.05)
    lab.prepare(num.n_steps)
    run = run_hybrid(num, LateLink(lab, lambda k: (k - 1) * ratio + 1 if k <= 20 else 10 ** 9))
    assert run.void and "no trial from the numerical site for" in run.void_reason
    assert run.steps == pytest.approx(21 + 0.06 / (ratio * dt), abs=2)
