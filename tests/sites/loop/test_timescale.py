"""The time-scale policies' numerics: jitter buffer, delay estimate, Smith predictor (exact with
an exact model, its robustness margin from analysis.stability), the model of the lab against
the emulator, the late-data state machine and the continuous clock."""


import numpy as np
import pytest

from rths.analysis.stability import critical_delay, ideal_lab, smith_loop
from rths.sites.loop.timescale import (
    ABORTED,
    EXTRAPOLATING,
    HOLDING,
    ON_TIME,
    ContinuousTimeAdvance,
    DelayEstimator,
    JitterBuffer,
    LateDataMonitor,
    ModelLab,
    RealTimeTargets,
    SmithPredictor,
)
from rths.structures.models import LinearStructure

DT = 1 / 1024


def _run_buffer(buffer, sent, delay, dt=DT):
    """Tick loop: arrivals pushed when they happen, one pop per tick; release times per step."""
    arrival = sent + delay
    order = np.argsort(arrival, kind="stable")
    released = {}
    i = 0
    for tick in range(int((arrival.max() + buffer.playout_s) / dt) + 3):
        now = tick * dt + 1e-9
        while i < len(order) and arrival[order[i]] <= now:
            k = int(order[i])
            buffer.push(k, float(k), sent[k], arrival[k])
            i += 1
        out = buffer.pop(now)
        if out is not None:
            released[out[0]] = tick * dt
    return released


#: a 3 Hz sine of 2 mm sampled at 1024 Hz, and its exact rates (targets for the rejoin tests)
SINE_PERIOD, SINE_AMP, SINE_W = 1 / 1024, 2e-3, 2 * np.pi * 3.0


def _sine_x(k):
    return SINE_AMP * np.sin(SINE_W * k * SINE_PERIOD)


def _sine_v(k):
    return SINE_AMP * SINE_W * np.cos(SINE_W * k * SINE_PERIOD)


def _sine_a(k):
    return -SINE_AMP * SINE_W * SINE_W * np.sin(SINE_W * k * SINE_PERIOD)


def test_jitter_buffer_turns_random_delay_into_the_playout_delay():
    rng = np.random.default_rng(0)
    n = 2000
    sent = np.arange(n) * DT
    delay = np.clip(rng.normal(0.02, 0.003, n), 0, None)
    buf = JitterBuffer(0.035)  # above every delay: nothing late
    rel = _run_buffer(buf, sent, delay)
    assert len(rel) == n and buf.late == 0 and buf.dropped == 0
    np.testing.assert_allclose([rel[k] - sent[k] for k in range(n)], 0.035, atol=DT)


def test_jitter_buffer_counts_late_and_the_latest_wins():
    rng = np.random.default_rng(1)
    n = 3000
    sent = np.arange(n) * DT
    delay = np.clip(rng.normal(0.02, 0.004, n), 0, None)
    buf = JitterBuffer(0.024)
    rel = _run_buffer(buf, sent, delay)
    assert buf.late == int(np.sum(delay > 0.024))
    assert buf.received == n and buf.released + buf.dropped == n
    # a released message is never older than one released before it
    ks = sorted(rel, key=lambda k: (rel[k], k))
    assert all(a < b for a, b in zip(ks, ks[1:]))
    b = JitterBuffer(0.0)
    b.push(5, "five", 0.0, 0.0)
    b.push(4, "four", 0.0, 0.0)
    assert b.pop(0.0) == (5, "five") and b.dropped == 1
    assert not b.push(3, "old", 0.0, 0.0) and not b.push(5, "dup", 0.0, 0.0)


def test_jitter_buffer_from_link_and_errors():
    from rths.analysis.stability import link_stats

    st = link_stats(np.random.default_rng(2).normal(0.03, 0.005, 4000))
    assert JitterBuffer.from_link(st, 0.002).playout_s == pytest.approx(st.p99_s + 0.002)
    with pytest.raises(ValueError, match="playout_s"):
        JitterBuffer(-1.0)


def test_delay_estimator_matches_numpy_and_follows_a_change():
    rng = np.random.default_rng(3)
    est = DelayEstimator(window=1000, memory=100)
    x = rng.normal(0.03, 0.004, 3000)
    for v in x:
        est.add(v)
    assert est.p99_s == pytest.approx(np.quantile(x[-1000:], 0.99))
    assert est.mean_s == pytest.approx(0.03, abs=0.0015) and est.jitter_s == pytest.approx(0.004, rel=0.25)
    for _ in range(500):  # the route changes: +20 ms
        est.add(0.05)
    assert est.mean_s == pytest.approx(0.05, abs=0.001)
    assert est.playout_s(0.002) == pytest.approx(est.p99_s + 0.002)


class Spring:
    """A lab model: an ideal actuator on a spring, f = k x_d (measured at the end of the period)."""

    def __init__(self, k):
        self.k = k

    def reset(self):
        pass

    def step(self, xd):
        return self.k * xd


def _sdof_over_link(m, c, kn, ke, dt, delay_steps, smith_model=None, seconds=3.0):
    """RK4 SDOF (x0 = 1 mm) whose specimen force reaches it ``delay_steps`` late, optionally
    through a Smith predictor with the given lab model."""
    from rths.structures.integrators import make_integrator

    integ = make_integrator("rk4", [[m]], [[c]], [[kn]], dt)
    integ.reset(x0=[1e-3])
    lab = Spring(ke)
    smith = SmithPredictor(smith_model) if smith_model is not None else None
    if smith is not None:
        smith.reset()
    sent = {}
    x = [1e-3]
    for k in range(int(seconds / dt)):
        sent[k] = lab.step(x[-1])  # the lab's force of step k ...
        j = k - delay_steps        # ... arrives delay_steps later
        if smith is None:
            f = sent[j] if j >= 0 else 0.0
        else:
            if j >= 0:
                smith.measured(j, sent[j])
            smith.predict(k, x[-1])
            f = smith.force
        x.append(integ.step([0.0], [f])[0])
    return np.array(x)


def test_smith_predictor_with_an_exact_model_removes_the_delay():
    """An SDOF on a spring over a delay far beyond its critical delay: with the exact model the
    response is the undelayed one (to round-off); with a 20 % stiffness error it stays stable
    because the Smith loop's margin exceeds the delay, and differs."""
    m, c, kn, ke, dt = 100.0, 80.0, 3e4, 3e4, 1e-3
    st = LinearStructure([[m]], [[c]], [[kn]])
    plain = critical_delay(lambda s: ke / (m * s * s + c * s + kn))
    delay = int(3 * plain.tau_s / dt)
    assert np.max(np.abs(_sdof_over_link(m, c, kn, ke, dt, delay)[-500:])) > 1e-2  # unstable without
    ref = _sdof_over_link(m, c, kn, ke, dt, 0)
    exact = _sdof_over_link(m, c, kn, ke, dt, delay, Spring(ke))
    np.testing.assert_allclose(exact, ref, rtol=1e-9, atol=1e-15)
    sm = critical_delay(smith_loop(st, [1.0], ideal_lab(ke), ideal_lab(0.8 * ke)))
    assert sm.tau_s > delay * dt
    off = _sdof_over_link(m, c, kn, ke, dt, delay, Spring(0.8 * ke))
    assert np.max(np.abs(off[-500:])) < 1e-3 and np.max(np.abs(off - ref)) > 1e-6


def test_smith_model_error_is_the_relative_rms_mismatch():
    sp = SmithPredictor(Spring(0.8))
    sp.reset()
    rng = np.random.default_rng(4)
    x = rng.normal(size=500)
    for k, v in enumerate(x):
        sp.predict(k, v)
        if k >= 10:
            sp.measured(k - 10, 1.0 * x[k - 10])
    assert sp.model_error == pytest.approx(0.2 / 1.0, rel=1e-9)
    assert sp.bridged_steps == 10
    assert not sp.measured(3, 0.0)  # older than the newest used: ignored


def test_smith_model_error_leaves_out_the_steps_the_lab_ran_on_another_target():
    # a held target's measurement corrects the force but is the link's error, not the model's
    sp = SmithPredictor(Spring(1.0))
    sp.reset()
    for k in range(100):
        sp.predict(k, 1.0)
        held = 40 <= k < 60
        sp.measured(k, 0.0 if held else 1.1, judge=not held)
        assert sp.correction == pytest.approx(-1.0 if held else 0.1)
    assert sp.model_error == pytest.approx(0.1 / 1.1, rel=1e-12)


def test_model_lab_matches_the_emulated_plant(benchmark_plant_tf):
    """ModelLab on a model whose transfer function is the benchmark plant's (python-control, from
    the block diagram) reproduces the emulator's exact ZOH plant, force included."""
    from rths.controllers import make_controller
    from rths.emulator.transfer_system import BENCHMARK_PARAMS as P
    from rths.emulator.transfer_system import LinearTransferSystem
    from rths.identification.siso import IdentifiedModel

    tf = benchmark_plant_tf
    num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
    model = IdentifiedModel(num=list(num / den[0]), den=list(den / den[0]),
                            specimen={"m": P.me, "c": P.ce, "k": P.ke})
    dt = 1 / 4096
    lab = ModelLab(make_controller("none", dt), model, dt)
    ts = LinearTransferSystem(P, dt)
    u = 1e-3 * np.sin(2 * np.pi * 3 * np.arange(4000) * dt)
    f_model = np.array([lab.step(v) for v in u])
    f_true = np.array([ts.step(v)[1] for v in u])
    np.testing.assert_allclose(f_model, f_true, rtol=0, atol=1e-6 * np.max(np.abs(f_true)))


def test_late_data_monitor_transitions_and_events():
    seen = []
    mon = LateDataMonitor(extrapolate_s=0.01, hold_s=0.02, on_event=seen.append)
    lateness = [0, 0, 0.005, 0.01, 0.015, 0.0, 0.004, 0.029, 0.031, 0.0]
    states = [mon.update(k, k * 0.001, late) for k, late in enumerate(lateness)]
    assert states == [ON_TIME, ON_TIME, EXTRAPOLATING, EXTRAPOLATING, HOLDING, ON_TIME, EXTRAPOLATING, HOLDING,
                      ABORTED, ABORTED]
    assert [(e.step, e.previous, e.state) for e in mon.events] == [
        (2, ON_TIME, EXTRAPOLATING), (4, EXTRAPOLATING, HOLDING), (5, HOLDING, ON_TIME),
        (6, ON_TIME, EXTRAPOLATING), (7, EXTRAPOLATING, HOLDING), (8, HOLDING, ABORTED)]
    assert seen == mon.events and mon.aborted
    summ = mon.summary()
    assert summ["late_episodes"] == 2 and summ["worst_late_ms"] == pytest.approx(31.0)
    assert mon.events[0].as_dict()["to"] == EXTRAPOLATING
    with pytest.raises(ValueError, match="hold_s"):
        LateDataMonitor(0.01, -1)


def test_late_data_monitor_keeps_its_first_events_and_counts_them_all():
    """A half-hour test on a noisy link makes tens of thousands of transitions: every one goes to
    ``on_event`` (the MCAP events), the list kept in memory stays bounded, the counts are exact."""
    seen = []
    mon = LateDataMonitor(extrapolate_s=0.01, hold_s=0.02, on_event=seen.append)
    episodes = 3 * LateDataMonitor.KEEP_EVENTS
    k = 0
    for _ in range(episodes):           # on time, then one late step: two transitions each
        mon.update(k, k * 1e-3, 0.0)
        mon.update(k + 1, (k + 1) * 1e-3, 0.002)
        k += 2
    assert len(seen) == 2 * episodes - 1   # the last episode is still late
    assert len(mon.events) == LateDataMonitor.KEEP_EVENTS and mon.events == seen[:LateDataMonitor.KEEP_EVENTS]
    summ = mon.summary()
    assert summ["late_episodes"] == episodes and summ["events"] == 2 * episodes - 1
    assert summ["periods"] == {ON_TIME: episodes, EXTRAPOLATING: episodes, HOLDING: 0, ABORTED: 0}


def test_real_time_targets_extrapolate_exactly_then_hold_then_abort():
    """Quadratic targets: a late target is extrapolated exactly (order 2) up to the bound, then
    the command holds at the bound's value; a late target resumes; a long gap aborts."""
    period = 0.001
    p = np.polynomial.Polynomial([1e-3, 0.02, -0.5])
    rt = RealTimeTargets(period, extrapolate_s=0.003, hold_s=0.004, order=2)
    rt.reset(p(0.0))
    out = {}
    for k in range(1, 30):
        if k <= 10 or k in (20,):
            new = (k, p(k * period))
        elif k in (21, 22):
            new = (k, p(k * period))
        else:
            new = None
        out[k] = (rt.step(new), rt.state)
    for k in range(3, 11):
        assert out[k][0] == pytest.approx(p(k * period), rel=1e-12)
    for k in (11, 12, 13):  # extrapolating: exact on a quadratic
        assert out[k] == (pytest.approx(p(k * period), rel=1e-9), EXTRAPOLATING)
    for k in (14, 15, 16, 17):  # holding at the value 3 ms past target 10
        assert out[k] == (pytest.approx(p(13 * period), rel=1e-9), HOLDING)
    assert out[18][1] == ABORTED and rt.aborted  # 8 ms > 3 + 4
    assert rt.extrapolated == 3


def test_real_time_targets_resume_when_late_data_comes():
    rt = RealTimeTargets(0.001, extrapolate_s=0.002, hold_s=1.0, order=1)
    rt.reset(0.0)
    for k in range(1, 5):
        rt.step((k, float(k)))
    assert rt.step(None) == pytest.approx(5.0) and rt.state == EXTRAPOLATING
    assert rt.step((5, 5.0)) == pytest.approx(6.0)  # late target 5 arrives at step 6: extrapolate from it
    assert rt.step((7, 7.0)) == 7.0 and rt.state == ON_TIME


def test_targets_each_a_step_late_are_followed_to_third_order_with_their_rates():
    """Every target arrives one period late, with its integrator's rates: the command is its
    Taylor extrapolation (error ~ jerk tau^3 / 6, nanometres), never held, never offset, and the
    command's own velocity and acceleration go with it.  (Treating each late target as a rejoin
    after a hold made a staircase of the command and voided a soak.)"""
    period, amp, w = SINE_PERIOD, SINE_AMP, SINE_W
    x, v, a = _sine_x, _sine_v, _sine_a
    rt = RealTimeTargets(period, extrapolate_s=0.01, hold_s=0.1)
    rt.reset(0.0)
    err = []
    for k in range(1, 2049):
        if k > 1:
            rt.fill(k - 1, x(k - 1), v(k - 1), a(k - 1))
        cmd = rt.step(None)
        if k > 1:
            err.append((cmd - x(k), rt.velocity - v(k), rt.acceleration - a(k)))
    ex, ev, ea = np.abs(np.array(err)).max(axis=0)
    jerk = amp * w ** 3
    assert ex <= 1.01 * jerk * period ** 3 / 6          # 2 nm
    assert ev <= 1.01 * jerk * period ** 2 / 2 and ea <= 1.01 * jerk * period
    assert rt.held == 0 and rt.extrapolated == 2048 and rt.offset == 0.0


def test_continuous_clock_slows_holds_and_aborts():
    events = []
    clock = ContinuousTimeAdvance(ratio=4, dt=0.001, extrapolation_limit=0.5, max_hold_s=0.01, on_event=events.append)
    clock.reset(0.0)
    for i in range(1, 21):  # each target arrives 6 periods after the step began
        for tick in range(8):
            clock.step(float(i) if tick == 6 else None)
    assert clock.generator.step_index == 20
    assert clock.slowdown == pytest.approx(2.0, rel=0.01)
    assert {e.state for e in events} == {HOLDING, ON_TIME} and not clock.aborted
    for _ in range(20):  # no more targets: hold, then give up after 10 ms
        clock.step(None)
    assert clock.aborted and events[-1].state == ABORTED


def test_after_a_hold_the_command_rejoins_the_targets_at_a_bounded_rate():
    """A 40 ms gap on a 0.1 m/s ramp leaves the held command millimetres behind the target that
    arrives next; the command must take that in at <= rejoin_mps above the targets' own rate,
    never in one period, and then follow the targets exactly."""
    period, v = 0.001, 0.1
    rt = RealTimeTargets(period, extrapolate_s=0.005, hold_s=1.0, order=2, rejoin_s=0.02, rejoin_mps=0.05)
    rt.reset(0.0)
    cmds = []
    for k in range(1, 700):
        gap = 100 <= k < 140                       # no target for 40 ms
        cmds.append(rt.step(None if gap else (k, v * k * period)))
    cmds = np.array(cmds)
    rate = np.diff(cmds) / period
    assert np.max(np.abs(rate)) <= v + 0.05 + 1e-9     # never a jump: at most the targets' rate + the bound
    assert cmds[139 - 1] < v * 139 * period - 3e-3       # the hold left the command > 3 mm behind
    k_end = 699
    assert cmds[-1] == pytest.approx(v * k_end * period, abs=1e-12)   # rejoined, exactly
    assert rt.offset == 0.0 and rt.offset_rate == 0.0


def test_after_a_hold_late_targets_rejoin_with_a_continuous_velocity():
    """The lab fills late targets in before its step: those that end a hold must rejoin like an
    on-time one (they once made the command jump), and the rejoin starts from the hold's own
    velocity, so the command's velocity does not jump, and the rates it reports are its own."""
    period, amp, w = SINE_PERIOD, SINE_AMP, SINE_W
    x, v, a = _sine_x, _sine_v, _sine_a
    rt = RealTimeTargets(period, extrapolate_s=0.01, hold_s=1.0, rejoin_s=0.02, rejoin_mps=0.05)
    rt.reset(0.0)
    cmd, vel = [], []
    for k in range(1, 1025):
        if k > 1 and not 300 <= k < 330:           # 30 ms without targets, then one step late
            rt.fill(k - 1, x(k - 1), v(k - 1), a(k - 1))
        cmd.append(rt.step(None))
        vel.append(rt.velocity)
    cmd, vel = np.array(cmd), np.array(vel)
    assert rt.held > 0 and np.max(np.abs(cmd[290:330] - x(np.arange(291, 331)))) > 2e-4   # held 0.2 mm behind
    rejoin = slice(320, 500)   # from inside the hold (cmd[i] is step i + 1; the targets come back at 330)
    fd = np.diff(cmd) / period
    assert np.max(np.abs(fd[rejoin])) <= amp * w + 0.05        # no jump: at most the bounded rate above the targets'
    # velocity continuous: under a quarter of the targets' own velocity per period (a jump from the
    # hold to the targets' velocity would be all of it, 0.038 m/s)
    assert np.max(np.abs(np.diff(vel[rejoin]))) < 0.25 * amp * w
    mid = 0.5 * (vel[1:] + vel[:-1])
    assert np.max(np.abs(fd[rejoin] - mid[rejoin])) < 1e-3      # its rates are its own
    assert cmd[-1] == pytest.approx(x(1024), abs=1e-8) and rt.offset == 0.0

