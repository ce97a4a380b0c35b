"""The predictor-corrector against closed forms: Lagrange exactness and remainder on targets
that are polynomials or sinusoids, continuity, the hold, and bad input."""

import math

import numpy as np
import pytest

from rths.controllers.predictor_corrector import PredictorCorrector, lagrange_weights


def drive(pc: PredictorCorrector, f, n_steps: int, delay_ticks, x0=None):
    """Event-driven delivery: target i+1 = f(i+1) arrives ``delay_ticks(i)`` periods after the
    generator reached target i (0: with the first period of the step).

    Returns per period: command, simulation time (steps) and mode.
    """
    pc.reset(f(0.0) if x0 is None else x0)
    cmds, times, modes = [], [], []
    i, wait = 0, delay_ticks(0)
    for _ in range(100 * n_steps * pc.ratio):
        new = None
        if i < n_steps and wait == 0:
            new, wait = f(i + 1.0), -1
        elif wait > 0:
            wait -= 1
        c = pc.step(new)
        cmds.append(c)
        times.append(pc.sim_time_steps)
        modes.append(pc.mode)
        if pc.target_reached:
            i = pc.step_index
            if i >= n_steps:
                break
            wait = delay_ticks(i)
    return np.array(cmds), np.array(times), modes


def test_lagrange_weights_reproduce_numpy_polyfit_and_its_derivatives():
    nodes = [1.0, 0.37, -1.0, -2.0]
    y = np.array([0.3, -1.2, 2.0, 0.5])
    fit = np.polynomial.Polynomial.fit(nodes, y, 3).convert()
    for x in (0.1, 0.8, 1.0):
        for d in range(3):
            assert lagrange_weights(nodes, x, d) @ y == pytest.approx(fit.deriv(d)(x), rel=1e-11, abs=1e-11)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
@pytest.mark.parametrize("ratio,delay", [(1, 0), (4, 0), (8, 3), (8, 7), (16, 11)])
def test_exact_on_polynomial_targets_of_its_order(order, ratio, delay):
    """Targets on a degree-``order`` polynomial: the command is that polynomial at the
    simulation time, through extrapolation, hold (delay past the limit) and correction."""
    rng = np.random.default_rng(10 * order + ratio)
    p = np.polynomial.Polynomial(rng.normal(size=order + 1))
    pc = PredictorCorrector(ratio, order=order, extrapolation_limit=0.6)
    # history before t=0 is on the polynomial too: start the generator at step `order` so that
    # its d_{i-1}..d_{i-n} are p's values (reset fills them with x0, which is not)
    offset = float(order)
    cmds, times, modes = drive(pc, lambda s: p(s + offset), 12, lambda i: delay)
    keep = times >= order  # past the reset history
    np.testing.assert_allclose(cmds[keep], p(times[keep] + offset), rtol=1e-11, atol=1e-11)
    if delay > pc.max_predict_ticks:
        assert "hold" in modes and pc.held_ticks > 0
    if delay > 0 and pc.max_predict_ticks > 0:
        assert pc.extrapolated_ticks > 0


@pytest.mark.parametrize("order", [1, 2, 3])
def test_one_degree_higher_the_error_is_the_lagrange_remainder_exactly(order):
    """For f(t) = t^(n+1) the predictor's error is exactly prod_j (x + j) (the (n+1)-th
    derivative is the constant (n+1)!): the closed form of the Lagrange remainder."""
    ratio, delay = 10, 4
    pc = PredictorCorrector(ratio, order=order, extrapolation_limit=0.6)
    f = lambda s: (s + 5.0) ** (order + 1)  # noqa: E731 - shifted so the reset history is irrelevant after 5 steps
    pc.reset(f(0.0))
    cmds, times, modes = drive(pc, f, 20, lambda i: delay)
    for c, t, m in zip(cmds, times, modes):
        if m == "predict" and t > order + 2:
            x = t - math.floor(t)
            assert c - f(t) == pytest.approx(-np.prod([x + j for j in range(order + 1)]), rel=1e-9)


def _bound_pred(x, n, A, wh):
    return A * wh ** (n + 1) / math.factorial(n + 1) * np.prod([abs(x + j) for j in range(n + 1)])


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("delay", [0, 3, 9])
def test_sinusoid_error_within_the_lagrange_remainder_bound(order, delay):
    """A sin(w t): |command - target(t)| <= the Lagrange remainder bound, with the corrector's
    bound carrying the switch point's predicted error through its basis weight."""
    ratio, A = 8, 2e-3
    w_h = 2 * math.pi / 25  # 25 steps per period
    f = lambda s: A * math.sin(w_h * (s + 40.0))  # noqa: E731 - start mid-motion
    pc = PredictorCorrector(ratio, order=order, extrapolation_limit=0.75)
    cmds, times, modes = drive(pc, f, 60, lambda i: delay)
    worst = 0.0
    x_s = min(delay, pc.max_predict_ticks) / ratio
    corr_nodes = [1.0, x_s] + [-float(j) for j in range(1, order)]
    for c, t, m in zip(cmds, times, modes):
        if t < order + 1:
            continue
        x = t - math.floor(t)
        if m in ("predict", "hold"):
            bound = _bound_pred(x, order, A, w_h)
        else:
            x = 1.0 if x == 0.0 else x
            interp = A * w_h ** (order + 1) / math.factorial(order + 1) * np.prod([abs(x - v) for v in corr_nodes])
            bound = interp + abs(lagrange_weights(corr_nodes, x)[1]) * _bound_pred(x_s, order, A, w_h)
        err = abs(c - f(t))
        assert err <= bound * (1 + 1e-9) + 1e-15
        worst = max(worst, err / bound if bound > 0 else 0.0)
    assert worst > 0.05  # the bound is not vacuous: the error comes within range of it


def test_command_is_continuous_at_the_switch_and_at_the_hold():
    """No jump when the target arrives late: the corrector starts from the current command."""
    ratio, A = 16, 1e-3
    f = lambda s: A * math.sin(0.3 * s + 0.4)  # noqa: E731
    pc = PredictorCorrector(ratio, order=2, extrapolation_limit=0.5)
    cmds, times, modes = drive(pc, f, 30, lambda i: 12 if i % 3 else 2)
    jumps = np.abs(np.diff(cmds[times > 3]))  # past the start, whose history is the rest position
    # a step is 0.3 rad of phase: per period the command moves at most about A*0.3/16
    assert jumps.max() < 1.5 * A * 0.3 / ratio
    assert "hold" in modes


def test_ratio_one_returns_the_targets_bit_for_bit():
    rng = np.random.default_rng(1)
    targets = rng.normal(size=50)
    pc = PredictorCorrector(1, order=3)
    pc.reset(0.0)
    out = [pc.step(t) for t in targets]
    assert out == list(targets)


def test_hold_waits_indefinitely_and_never_skips_targets():
    pc = PredictorCorrector(4, order=1, extrapolation_limit=0.5)
    pc.reset(0.0)
    pc.step(1.0)
    pc.step()
    pc.step()
    pc.step()  # reaches 1.0
    assert pc.target_reached and pc.command == 1.0
    held = [pc.step() for _ in range(20)]  # extrapolates 2 periods (to phase 0.5), then holds
    assert held[1] == pytest.approx(1.5) and set(held[2:]) == {1.5}
    assert pc.mode == "hold" and pc.sim_time_steps == pytest.approx(1.5)
    pc.push(2.0)
    pc.push(3.0)  # two targets at once: both executed, in order
    seq = [pc.step() for _ in range(6)]
    assert seq == pytest.approx([1.75, 2.0, 2.25, 2.5, 2.75, 3.0]) and seq[1] == 2.0 and seq[-1] == 3.0
    assert pc.step_index == 3 and pc.pending == 0


def test_several_actuators_and_rates():
    dt = 1 / 1024
    pc = PredictorCorrector(4, order=2, dt=dt)
    v = np.array([0.01, -0.02])  # constant velocity, m/s
    h = 4 * dt
    pc.reset(np.zeros(2))
    for i in range(1, 6):
        for m in range(4):
            c = pc.step(v * i * h if m == 0 else None)
    np.testing.assert_allclose(c, v * 5 * h)
    np.testing.assert_allclose(pc.velocity, v, rtol=1e-9)
    np.testing.assert_allclose(pc.acceleration, 0.0, atol=1e-9)


@pytest.mark.parametrize("kwargs,field", [({"ratio": 0}, "ratio"), ({"ratio": 2.5}, "ratio"),
                                          ({"ratio": 4, "order": 0}, "order"), ({"ratio": 4, "order": 7}, "order"),
                                          ({"ratio": 4, "extrapolation_limit": 1.0}, "extrapolation_limit"),
                                          ({"ratio": 4, "dt": -1.0}, "dt")])
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        PredictorCorrector(**kwargs)


def test_bad_target_shape_is_named():
    pc = PredictorCorrector(2)
    pc.reset(np.zeros(2))
    with pytest.raises(ValueError, match="2 values"):
        pc.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        pc.step(np.array([0.0, np.nan]))
