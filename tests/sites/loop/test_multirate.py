"""The multi-rate loop against the single-rate lockstep loop: identical at ratio 1, and at higher
ratios equal to the lockstep loop with the extra delay that holding the force over the longer
step adds ((ratio - 1) / 2 actuator periods)."""

from collections import deque

import numpy as np
import pytest

from rths.analysis.criteria import evaluate
from rths.controllers import make_controller
from rths.emulator import BENCHMARK_PARAMS
from rths.emulator.setup import benchmark_setup
from rths.sites.loop.hybrid import run_hybrid
from rths.sites.loop.local import LocalSite
from rths.sites.loop.multirate import run_multirate
from rths.structures.benchmark import reference_response, vrths_case
from rths.structures.ground_motion import elcentro
from rths.structures.integrators import make_integrator
from rths.structures.substructure import IntegratedSubstructure

FAST = 4096.0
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


def _numerical(ratio, seconds, integrator="rk4"):
    h = ratio / FAST
    ag = elcentro().scaled(0.4).resampled(FAST / ratio).accel[: int(seconds * FAST / ratio)]
    load = np.outer(ag, -CASE.reference.M @ CASE.iota)
    num = CASE.numerical
    return IntegratedSubstructure(make_integrator(integrator, num.M, num.C, num.K, h), load, CASE.Gamma), ag


def _lockstep(ctrl, seconds, delay=0, seed=0):
    num, ag = _numerical(1, seconds)
    run = run_hybrid(num, LocalSite(DelayedTarget(ctrl, delay) if delay else ctrl, benchmark_setup(dt=1 / FAST, seed=seed)))
    return run, ag


@pytest.mark.parametrize("name", ["pi-lead", "linear-acceleration"])
def test_ratio_one_is_the_lockstep_loop_bit_for_bit(name):
    """Same command, measurement, force and response arrays; linear-acceleration checks that the
    trial velocity and acceleration reach the controller as in the lockstep loop."""
    ctrl = make_controller(name, 1 / FAST)
    ref, _ = _lockstep(ctrl, 5.0, seed=7)
    num, _ = _numerical(1, 5.0)
    mr = run_multirate(num, benchmark_setup(dt=1 / FAST, seed=7), ctrl, 1)
    assert not mr.void and mr.ticks == ref.steps == mr.steps
    for key in ("xd", "xm", "fm", "u", "x_hybrid", "sensor_error"):
        np.testing.assert_array_equal(getattr(mr, key), getattr(ref, key), err_msg=key)
    assert mr.extrapolated_ticks == mr.held_ticks == 0 and mr.slowdown == 1.0


@pytest.mark.slow
def test_higher_ratios_add_the_delay_of_the_held_force():
    """Ratio r holds the measured force over r periods instead of one: (r - 1) / 2 periods more
    delay in the loop, which is negative damping on the first mode.  At r = 3 and 5 the response
    criteria equal those of the lockstep loop with 1 and 2 periods of extra delay (within 0.1
    points), the tracking criterion J2 (a local, fast-rate matter) stays that of the single-rate
    run, and at r = 2 and 4 J4 lies on the same line (about 2 points per period of delay for
    case 1 with pi-lead)."""
    seconds = 20.0
    ctrl = make_controller("pi-lead", 1 / FAST)
    crit = {}
    for d in (0, 1, 2):
        run, ag = _lockstep(ctrl, seconds, delay=d)
        xr = reference_response(CASE, BENCHMARK_PARAMS, ag, 1 / FAST)
        crit[("lockstep", d)] = evaluate(1 / FAST, run.xd, run.xm, run.x_hybrid, xr)
    for r in (2, 3, 4, 5):
        num, ag = _numerical(r, seconds)
        mr = run_multirate(num, benchmark_setup(dt=1 / FAST, seed=0), ctrl, r)
        assert not mr.void
        crit[("multirate", r)] = mr.criteria(reference_response(CASE, BENCHMARK_PARAMS, ag, r / FAST))
    base = crit[("lockstep", 0)]
    slope = crit[("lockstep", 1)]["J4"] - base["J4"]
    assert slope > 1.0  # one period of delay costs points of J4: the comparison can fail
    for r, d in ((3, 1), (5, 2)):
        for key in ("J4", "J5", "J6", "J7", "J8", "J9"):
            assert crit[("multirate", r)][key] == pytest.approx(crit[("lockstep", d)][key], abs=0.1), (r, key)
    for r in (2, 3, 4, 5):
        assert crit[("multirate", r)]["J2"] == pytest.approx(base["J2"], abs=0.05)
        assert crit[("multirate", r)]["J4"] - base["J4"] == pytest.approx((r - 1) / 2 * slope, abs=0.25)


def test_late_targets_hold_the_actuator_and_slow_the_test():
    """Targets arriving after the extrapolation limit: the generator holds, the run completes
    at a measured slowdown, and the command never jumps."""
    ratio, delay, seconds = 4, 6, 3.0
    num, ag = _numerical(ratio, seconds)
    ctrl = make_controller("pi-lead", 1 / FAST)
    mr = run_multirate(num, benchmark_setup(dt=1 / FAST, seed=0, noise=False), ctrl, ratio,
                       extrapolation_limit=0.5, target_delay_ticks=delay)
    assert not mr.void and mr.steps == num.n_steps
    # each step: 2 periods extrapolating, 4 holding (arrival with the 7th), 2 correcting
    assert mr.held_ticks == (num.n_steps - 1) * (delay - 2)
    assert mr.slowdown == pytest.approx((delay + ratio - 2) / ratio, rel=1e-3)
    v_max = np.max(np.abs(np.diff(mr.targets))) / ratio  # the targets' pace per period
    assert np.max(np.abs(np.diff(mr.xd))) < 3 * v_max


def test_rates_must_match():
    num, _ = _numerical(4, 1.0)
    with pytest.raises(ValueError, match="ratio x the setup's period"):
        run_multirate(num, benchmark_setup(dt=1 / FAST), make_controller("none", 1 / FAST), 2)
    with pytest.raises(ValueError, match="ratio"):
        run_multirate(num, benchmark_setup(dt=1 / FAST), make_controller("none", 1 / FAST), 0)
