"""The multi-rate command generator: exact where it can be, C2 always, and a hold that brakes.

Oracles: scipy's ``BPoly.from_derivatives`` (an independent Hermite interpolation), polynomial
trajectories the generator reproduces exactly (a quintic between known targets; a cubic, whose
Taylor extrapolation with the jerk from two accelerations is exact, however late the targets
come), and the braking profile's closed form (a cubic velocity from ``(v, a)`` to rest reaches
``p + v T / 2 + a T^2 / 12``).
"""

import numpy as np
import pytest
from scipy.interpolate import BPoly

from rths.controllers.predictor_corrector import PredictorCorrector
from rths.sites.loop.command_generator import CommandGenerator, brake_duration, hermite_quintic
from rths.sites.loop.timescale import ABORTED, EXTRAPOLATING, HOLDING, ON_TIME

DT = 1 / 1024
RATIO = 4
H = RATIO * DT


def _run(trajectory, arrival, n_steps, **kw):
    """Commands of ``n_steps`` steps; target ``i`` of ``trajectory(t) -> (x, v, a)`` is pushed
    before tick ``arrival(i)``."""
    g = CommandGenerator(RATIO, DT, **kw)
    g.reset(trajectory(0.0)[0])
    due: dict[int, list[int]] = {}
    for i in range(1, n_steps + 1):
        due.setdefault(arrival(i), []).append(i)
    out = np.empty((n_steps * RATIO, 3))
    for j in range(n_steps * RATIO):
        for i in due.get(j, ()):
            g.push(i, *trajectory(i * H))
        out[j] = g.step()
    return out, g


def _jerk(x):
    return np.diff(x, 3) / DT ** 3


def test_hermite_quintic_is_scipy_s_hermite_interpolant():
    q = hermite_quintic(0.2, 0.01, (1.0, 2.0, -3.0), (1.5, -1.0, 4.0))
    ref = BPoly.from_derivatives([0.2, 0.21], [[1.0, 2.0, -3.0], [1.5, -1.0, 4.0]])
    for t in np.linspace(0.2, 0.21, 11):
        np.testing.assert_allclose(q.at(t), [ref(t), ref(t, 1), ref(t, 2)], rtol=1e-9, atol=1e-9)
    assert q.peak_jerk() == pytest.approx(np.max(np.abs(ref(np.linspace(0.2, 0.21, 2001), 3))), rel=1e-6)


def test_targets_known_ahead_give_the_quintic_trajectory_exactly():
    """Lockstep (target i + 1 known when step i begins): between two targets the command is the
    quintic through both, so a quintic trajectory is reproduced at every period, with its rates."""
    c = np.array([0.0, 0.0, 0.0, 0.3, -2.0, 5.0])   # at rest at t = 0

    def quintic(t):
        p = np.polynomial.Polynomial(c)
        return float(p(t)), float(p.deriv(1)(t)), float(p.deriv(2)(t))

    out, g = _run(quintic, lambda i: (i - 1) * RATIO, 60)
    t = np.arange(out.shape[0]) * DT
    np.testing.assert_allclose(out, np.array([quintic(ti) for ti in t]), atol=1e-12)
    assert g.late_steps == g.extrapolated == g.held == 0 and g.state == ON_TIME


@pytest.mark.parametrize("delay", [1, 2, 3, 5, 7])
def test_a_cubic_is_followed_exactly_however_late_its_targets_come(delay):
    """The newest target's Taylor expansion (jerk from the last two accelerations) is exact on a
    cubic, and so is every blend: late targets (up to almost two steps) change nothing."""
    def cubic(t):
        return 2.0 * t ** 3, 6.0 * t ** 2, 12.0 * t

    out, g = _run(cubic, lambda i: (i - 1) * RATIO + delay, 50)
    t = np.arange(out.shape[0]) * DT
    exact = np.array([cubic(ti) for ti in t])
    # the first step extrapolates target 0 without a jerk (no target before it): its small error
    # is blended out over the next steps, then the command is the cubic
    np.testing.assert_allclose(out[12 * RATIO:], exact[12 * RATIO:], rtol=1e-12, atol=1e-13)
    assert (g.late_steps > 0) == (delay >= RATIO)


def _seismic(t):
    """A benchmark-like interface motion: 3 mm at 3.6 Hz and 0.1 mm at 16 Hz, from rest."""
    out = np.zeros(3)
    for amp, f in ((3e-3, 3.6), (1e-4, 16.0)):
        w = 2 * np.pi * f
        out += amp * np.array([1 - np.cos(w * t), w * np.sin(w * t), w * w * np.cos(w * t)])
    return tuple(out)


def _soak_pattern(seed=3, n_steps=2048):
    """When target i arrives (tick): normally 0.3 of a step after the measurement it answers,
    one step in ten a step or two late, and two link spikes of 20 ms and 60 ms (everything sent
    meanwhile arrives at the spike's end), as the soak's spike:link and this machine's stalls."""
    rng = np.random.default_rng(seed)
    normal = (np.arange(n_steps + 1) - 1) * RATIO + 1
    late = rng.random(n_steps + 1) < 0.1
    arrive = normal + late * rng.integers(RATIO, 2 * RATIO + 1, n_steps + 1)
    for start_s, length_s in ((1.0, 0.02), (3.0, 0.06)):
        a, b = int(start_s / DT), int((start_s + length_s) / DT)
        arrive = np.where((arrive >= a) & (arrive < b), b, arrive)
    return lambda i: int(arrive[i]), n_steps


def _assert_c2(out, jerk_limit):
    """The command's acceleration never jumps (it changes by at most about ``jerk_limit dt`` per
    period), and its velocity and acceleration are those of its displacement."""
    v, a = out[:, 1], out[:, 2]
    assert np.max(np.abs(np.diff(a))) < 3 * jerk_limit * DT
    np.testing.assert_allclose(np.diff(out[:, 0]) / DT, 0.5 * (v[1:] + v[:-1]), atol=2 * jerk_limit * DT * DT)
    np.testing.assert_allclose(np.diff(v) / DT, 0.5 * (a[1:] + a[:-1]), atol=3 * jerk_limit * DT)


def test_the_soak_s_late_targets_give_a_command_without_kinks():
    """Through the soak's pattern of late targets and link spikes the command's velocity never
    steps and its jerk stays within the generator's bound (the limits size each blend and brake,
    each of an offset's three initial values alone: the bound holds within a factor 3); the old
    predictor-corrector, whose hold stops the
    command's velocity in one period, fails the same check by orders of magnitude."""
    arrival, n = _soak_pattern()
    jerk_limit = 1000.0
    out, g = _run(_seismic, arrival, n, jerk_limit=jerk_limit)
    assert g.held > 0 and g.late_steps > 0 and g.blends > 0 and not g.aborted
    own = np.max(np.abs(_jerk(np.array([_seismic(t)[0] for t in np.arange(4000) * DT]))))
    assert own < 0.2 * jerk_limit
    jerk = _jerk(out[:, 0])
    assert np.max(np.abs(jerk)) < 3 * jerk_limit
    _assert_c2(out, jerk_limit)
    # the targets are rejoined: away from the spikes the command is back on the trajectory, within
    # the error of extrapolating it for up to three steps (the 16 Hz part, to fourth order: 8 um)
    t = np.arange(out.shape[0]) * DT
    exact = np.array([_seismic(ti)[0] for ti in t])
    for window in ((0.5, 0.95), (1.3, 2.9)):
        sel = (t > window[0]) & (t < window[1])
        assert np.max(np.abs(out[sel, 0] - exact[sel])) < 1e-5

    # the same stream through OpenFresco's predictor-corrector (the old multi-rate lab)
    pc = PredictorCorrector(RATIO, 2, 0.6, dt=DT)
    pc.reset(0.0)
    due: dict[int, list[int]] = {}
    for i in range(1, n + 1):
        due.setdefault(arrival(i), []).append(i)
    old = []
    for j in range(n * RATIO):
        for i in due.get(j, ()):
            pc.push(_seismic(i * H)[0])
        old.append(pc.step())
    assert np.max(np.abs(_jerk(np.array(old)))) > 20 * jerk_limit


def test_a_late_target_is_extrapolated_then_braked_to_rest_then_the_run_aborts():
    """No target after step 10: extrapolated for ``extrapolate_s``, then the command decelerates
    along the cubic velocity profile from the extrapolation's velocity and acceleration (its
    velocity continuous, then zero), holds, and the monitor aborts after ``extrapolate_s +
    hold_s``; every transition is an event."""
    events = []
    g = CommandGenerator(RATIO, DT, extrapolate_s=0.01, hold_s=0.05, brake_s=0.02, on_event=events.append)
    g.reset(0.0)
    for i in range(1, 11):
        g.push(i, *_seismic(i * H))
    cmds, states = [], []
    while not g.aborted and len(cmds) < 1000:
        cmds.append(g.step())
        states.append(g.state)
    cmds = np.array(cmds)
    assert [e.state for e in events] == [EXTRAPOLATING, HOLDING, ABORTED]
    t_abort = len(cmds) * DT - 11 * H
    assert t_abort == pytest.approx(0.06, abs=2 * DT)
    start = states.index(HOLDING)
    p0, v0, a0 = cmds[start]   # the extrapolation where the brake begins
    T = brake_duration(v0, a0, 0.02, g.j_lim)
    end = start + int(round(T / DT))
    _assert_c2(cmds[2:], g.j_lim)
    assert abs(v0) > 0.01 and abs(cmds[end + 5, 1]) < 1e-12 and abs(cmds[end + 5, 2]) < 1e-9
    assert cmds[-1, 0] == pytest.approx(p0 + v0 * T / 2 + a0 * T * T / 12, abs=1e-12)


def test_rejoining_after_a_hold_is_smooth_and_bounded():
    """Targets resume 80 ms after they stopped: the command leaves its rest without a velocity
    step and rejoins them within the longest blend."""
    g = CommandGenerator(RATIO, DT, extrapolate_s=0.01, hold_s=0.2)
    g.reset(0.0)
    resume = int(round((10 * H + 0.08) / DT))
    out = []
    for j in range(resume + 400):
        if j % RATIO == 1:
            i = j // RATIO + 1
            if i <= 10 or j >= resume:
                g.push(i, *_seismic(i * H))
        out.append(g.step())
    out = np.array(out)
    t = np.arange(out.shape[0]) * DT
    _assert_c2(out[2:], g.j_lim)
    assert np.max(np.abs(_jerk(out[:, 0]))) < 2 * g.j_lim
    joined = t > resume * DT + g.MAX_BLEND_S + 2 * H
    exact = np.array([_seismic(ti)[0] for ti in t[joined]])
    assert np.max(np.abs(out[joined, 0] - exact)) < 1e-6


def test_bad_parameters_and_targets_are_named():
    with pytest.raises(ValueError, match="ratio"):
        CommandGenerator(0, DT)
    with pytest.raises(ValueError, match="dt"):
        CommandGenerator(4, -1.0)
    with pytest.raises(ValueError, match="jerk_limit"):
        CommandGenerator(4, DT, jerk_limit=0.0)
    g = CommandGenerator(4, DT)
    with pytest.raises(ValueError, match="target 3 must be finite"):
        g.push(3, float("nan"))
