"""The MR damper model checked against scipy's solve_ivp, closed-form limits and its published fits."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rths.emulator.mr_damper import (
    LAB_DAMPER,
    LARGE_SCALE_DAMPER,
    LARGE_SCALE_DRIVER,
    CurrentDriver,
    MRDamper,
    MRDamperParams,
    Polynomial,
    Saturating,
)

DT = 1 / 1024


def _ivp_force(params, driver, x, v, i_sp, t_end, n):
    """The same ODE (z, y and the driver's current) by LSODA at tight tolerance: F at the samples."""
    tau = driver.time_constant

    def rhs(t, s):
        z, y, i = s
        zd, yd, _ = params.derivatives(z, y, x(t), v(t), i)
        return [zd, yd, (i_sp(t) - i) / tau]

    t = np.arange(1, n + 1) * t_end / n
    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0, 0.0], method="LSODA", rtol=1e-11, atol=1e-13,
                    t_eval=t, max_step=t_end / n)
    f = [params.derivatives(z, y, x(tk), v(tk), i)[2] for tk, (z, y, i) in zip(sol.t, sol.y.T)]
    return t, np.array(f), sol.y[2]


@pytest.mark.parametrize("params", [LARGE_SCALE_DAMPER, LAB_DAMPER], ids=["large", "lab"])
def test_force_matches_solve_ivp(params):
    """Sine motion with a current set-point switching mid-cycle (below the driver's limit)."""
    amp = 0.02 if params is LARGE_SCALE_DAMPER else 0.005
    w = 2 * np.pi * 1.5
    x = lambda t: amp * np.sin(w * t)  # noqa: E731
    v = lambda t: amp * w * np.cos(w * t)  # noqa: E731
    n = 1024
    t_switch = 256 * DT
    i_sp = lambda t: 0.8 if t < t_switch else 0.3  # noqa: E731
    driver = CurrentDriver(0.025, 2.5, 5.0)
    t, f_ref, i_ref = _ivp_force(params, driver, x, v, i_sp, n * DT, n)
    d = MRDamper(params, driver, DT, substeps=8)
    d.reset()
    d._v = v(0.0)  # the motion starts at x = 0 with its velocity
    f = np.empty(n)
    cur = np.empty(n)
    for k, tk in enumerate(t):
        d.set_current_command(i_sp(tk - DT))  # the set-point held over the sample
        f[k], cur[k] = d.step(x(tk), v(tk)), d.current
    np.testing.assert_allclose(cur, i_ref, atol=1e-9)
    assert np.max(np.abs(f - f_ref)) < 1e-6 * np.max(np.abs(f_ref))


@pytest.mark.parametrize("current", [0.0, 1.0, 2.5])
@pytest.mark.parametrize("velocity", [0.001, 0.05, -0.2])
def test_steady_force_velocity_is_the_closed_form(current, velocity):
    """At constant velocity the model settles on F = c1 v (below v_y) or the post-yield line."""
    p = LARGE_SCALE_DAMPER
    d = MRDamper(p, LARGE_SCALE_DRIVER, DT, substeps=2)
    d.set_current_command(current)
    d.reset()  # the current at its set-point
    d._v = velocity
    n = 2048  # 2 s: many times the z and y time scales
    for k in range(1, n + 1):
        f = d.step(velocity * k * DT, velocity)
    assert f == pytest.approx(p.steady_force(velocity, current), rel=1e-6)


def test_passive_off_force_velocity_branches():
    """Zero current: the pre-yield slope c1(0) and the post-yield slope c0 c1 / (c0 + c1) (per m/s)."""
    p = LARGE_SCALE_DAMPER
    a, c0, c1, _, _ = p.at(0.0)
    vy = a * p.z_ultimate(0.0) / c1
    lo = np.array([0.2, 0.5, 0.9]) * vy
    hi = np.array([2.0, 5.0, 10.0]) * vy
    np.testing.assert_allclose(np.diff(p.steady_force(lo)) / np.diff(lo), c1, rtol=1e-12)
    np.testing.assert_allclose(np.diff(p.steady_force(hi)) / np.diff(hi), c0 * c1 / (c0 + c1), rtol=1e-12)
    # continuous at the yield velocity
    assert p.steady_force(vy * (1 - 1e-12)) == pytest.approx(p.steady_force(vy * (1 + 1e-12)), rel=1e-9)


def test_published_fits_in_si():
    """The fits converted from (N, mm) and (kN, mm) to SI."""
    lab = LAB_DAMPER
    alpha, c0, c1, beta, gamma = lab.at(0.0)
    assert (alpha, c0, c1) == pytest.approx((15.221e3, 0.92491e3, 9.8671e3))
    assert beta == gamma == pytest.approx(1.8941e6)
    assert lab.at(1.0)[0] == pytest.approx((-38.152 + 41.508 + 15.221) * 1e3)
    assert lab.at(3.0) == lab.at(1.0)  # the fit is not extrapolated beyond its 1 A
    assert (lab.k0, lab.k1, lab.x0) == pytest.approx((1.501e-1, 1.2388e3, 2.309e-6))
    big = LARGE_SCALE_DAMPER
    assert big.at(0.0) == pytest.approx((0.11e6, 0.080e6, 3.0e6, 0.05e6, 0.05e6))
    assert big.at(1e3) == pytest.approx((0.55e6, 0.32e6, 15.0e6, 0.002e6, 0.002e6))
    # a 200 kN damper: about 207 kN at 0.3 m/s and 2.5 A
    assert 190e3 < big.steady_force(0.3, 2.5) < 220e3


@pytest.mark.parametrize("current", [0.0, 0.7, 2.5])
def test_bouc_wen_variable_stays_within_its_bound(current):
    """|z| <= (A / (beta + gamma))^(1/n) for any motion starting from z = 0 (Ikhouane & Rodellar 2007)."""
    p = LARGE_SCALE_DAMPER
    rng = np.random.default_rng(3)
    d = MRDamper(p, LARGE_SCALE_DRIVER, DT, substeps=2)
    d.set_current_command(current)
    d.reset()  # the current at its set-point
    zu = p.z_ultimate(current)
    t = np.arange(2048) * DT
    # a random motion of a few cm at 0.2-5 Hz, velocities up to about 0.5 m/s
    f_hz = rng.uniform(0.2, 5.0, 8)
    amp = rng.uniform(2e-3, 1e-2, 8)
    phase = rng.uniform(0, 2 * np.pi, 8)
    x = (amp * np.sin(2 * np.pi * np.outer(t, f_hz) + phase)).sum(axis=1) - (amp * np.sin(phase)).sum()
    v = (amp * 2 * np.pi * f_hz * np.cos(2 * np.pi * np.outer(t, f_hz) + phase)).sum(axis=1)
    d._v = v[0]
    zmax = 0.0
    for xk, vk in zip(x, v):
        d.step(xk, vk)
        zmax = max(zmax, abs(d.z))
    assert 0.5 * zu < zmax <= zu * (1 + 1e-9)


def test_energy_dissipated_per_cycle_is_positive_and_grows_with_current():
    p = LARGE_SCALE_DAMPER
    w, amp = 2 * np.pi, 0.02
    energies = []
    for current in (0.0, 0.5, 2.5):
        d = MRDamper(p, LARGE_SCALE_DRIVER, DT, substeps=2)
        d.set_current_command(current)
        d.reset()
        d._v = amp * w
        n = int(3 / DT)
        t = np.arange(1, n + 1) * DT
        x, v = amp * np.sin(w * t), amp * w * np.cos(w * t)
        f = np.array([d.step(a, b) for a, b in zip(x, v)])
        last = t >= 2.0  # the third cycle
        energies.append(float(np.sum(f[last] * v[last]) * DT))
    assert energies[0] > 0
    assert energies[0] < energies[1] < energies[2]
    # passive-on dissipates about 4 F_y x_0 + pi c w x0^2 per cycle: order 10 kJ here
    assert 5e3 < energies[2] < 30e3


def test_current_step_response_is_first_order():
    drv = CurrentDriver(time_constant=0.02, rated_current=2.0, setpoint_range=4.0)
    d = MRDamper(LARGE_SCALE_DAMPER, drv, DT)
    d.set_current_command(1.5)
    cur = []
    for _ in range(100):
        d.step(0.0, 0.0)
        cur.append(d.current)
    t = np.arange(1, 101) * DT
    np.testing.assert_allclose(cur, 1.5 * (1 - np.exp(-t / 0.02)), rtol=1e-12, atol=1e-15)


def test_over_drive_reaches_the_limit_in_tau_ln2_and_stays_there():
    drv = CurrentDriver(time_constant=0.02, rated_current=2.0, setpoint_range=4.0)
    t_hit = 0.02 * math.log(2.0)  # 4 (1 - exp(-t / tau)) = 2
    assert drv.current(0.0, 4.0, t_hit * 0.999) < 2.0
    assert drv.current(0.0, 4.0, t_hit * 1.001) == 2.0
    assert drv.current(0.0, 4.0, 1.0) == 2.0
    assert drv.clip_setpoint(9.0) == 4.0 and drv.clip_setpoint(-9.0) == -4.0
    assert drv.clip_setpoint(float("nan")) == 0.0
    # back-driving from 2 A with -4 A: zero at tau ln(6/4)
    assert drv.current(2.0, -4.0, 0.02 * math.log(1.5)) == pytest.approx(0.0, abs=1e-12)


def test_current_dependences_and_bad_input():
    assert Polynomial((2.0, 1.0))(-3.0) == 7.0  # |i|
    assert Saturating(1.0, 3.0, 2.0)(0.0) == 1.0
    assert Saturating(1.0, 3.0, 2.0)(np.array([0.0, 50.0])) == pytest.approx([1.0, 3.0])
    with pytest.raises(ValueError, match="rate"):
        Saturating(1.0, 2.0, -1.0)
    with pytest.raises(ValueError, match="n must be >= 1"):
        MRDamperParams(1.0, 1.0, 1.0, 1.0, 1.0, n=0.5)
    with pytest.raises(ValueError, match="alpha"):
        MRDamperParams("soft", 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="beta \\+ gamma"):
        MRDamperParams(1.0, 1.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="setpoint_range"):
        CurrentDriver(0.02, 2.0, 1.0)
    with pytest.raises(ValueError, match="time_constant"):
        CurrentDriver(0.0)
    with pytest.raises(ValueError, match="substeps"):
        MRDamper(substeps=0)
    with pytest.raises(ValueError, match="steady_force"):
        LAB_DAMPER.steady_force(0.1)
