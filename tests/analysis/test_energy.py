"""The energy stability indicator against closed forms, the exact stability boundary of a delayed
SDOF, and the emulated benchmark loop (a run made unstable on purpose and a stable one)."""

import math

import numpy as np
import pytest

from rths.analysis.energy import (
    DISSIPATIVE_THRESHOLD,
    EnergyIndicator,
    critical_loss_factor,
    interface_energy,
    pure_delay_energy_per_cycle,
    pure_delay_loss_factor,
)

DT = 1 / 4096


def _delayed_sine(freq, tau, amplitude, cycles, k_spec=0.0, c_spec=0.0):
    """x_d = X sin(w t); x_m = x_d(t - tau); f_m = k x_m + c dx_m/dt (a stiffness and a damper)."""
    per = round(1 / (freq * DT))
    assert abs(per * freq * DT - 1) < 1e-12, "an integer number of samples per cycle"
    t = np.arange(per * cycles + 1) * DT
    w = 2 * math.pi * freq
    xd = amplitude * np.sin(w * t)
    xm = amplitude * np.sin(w * (t - tau))
    fm = k_spec * xm + c_spec * amplitude * w * np.cos(w * (t - tau))
    return per, xd, xm, fm


def _feed(ind, xd, xm, fm, every=None):
    """Stream the samples through update(); return the cumulative energies at every ``every``-th step."""
    out = []
    for k in range(len(xd)):
        ind.update(k, float(xd[k]), float(xm[k]), float(fm[k]))
        if every and k % every == 0:
            out.append((ind.energy_numerical, ind.energy_specimen, ind.energy, ind.loss_factor))
    return np.array(out)


@pytest.mark.parametrize("freq, tau, k_spec, amp", [(4.0, 0.010, 1.19e6, 1e-3), (2.0, 0.023, 1.19e6, 2e-3),
                                                    (1.0, 0.004, 5e5, 5e-3), (4.0, 0.050, 2e6, 0.5e-3)])
def test_pure_delay_on_a_stiffness_creates_pi_k_x2_sin_wt_per_cycle(freq, tau, k_spec, amp):
    per, xd, xm, fm = _delayed_sine(freq, tau, amp, cycles=6, k_spec=k_spec)
    ind = EnergyIndicator(DT, window=per * DT, threshold=10.0)  # a window of one cycle; never fires
    rec = _feed(ind, xd, xm, fm, every=per)
    per_cycle = np.diff(rec, axis=0)
    w = 2 * math.pi * freq
    expected = math.pi * k_spec * amp**2 * math.sin(w * tau)
    assert expected == pytest.approx(pure_delay_energy_per_cycle(k_spec, amp, w, tau))
    # the numerical substructure receives it, the stiffness stores none of it over a cycle
    np.testing.assert_allclose(per_cycle[:, 0], expected, rtol=1e-4)
    np.testing.assert_allclose(per_cycle[:, 1], 0.0, atol=1e-9 * k_spec * amp**2)
    np.testing.assert_allclose(per_cycle[:, 2], expected, rtol=1e-4)
    # over a whole cycle the loss factor is (pi/2) sin(w tau): created over 2 k X^2 exchanged
    assert rec[-1, 3] == pytest.approx(pure_delay_loss_factor(w, tau), rel=1e-4)
    assert rec[-1, 3] == pytest.approx(0.5 * math.pi * math.sin(w * tau), rel=1e-4)


def test_a_delayed_damper_creates_pi_c_w_x2_one_minus_cos_wt_per_cycle():
    freq, tau, c, amp = 2.0, 0.015, 2e4, 2e-3
    per, xd, xm, fm = _delayed_sine(freq, tau, amp, cycles=4, c_spec=c)
    ind = EnergyIndicator(DT, threshold=10.0)
    rec = _feed(ind, xd, xm, fm, every=per)
    w = 2 * math.pi * freq
    per_cycle = np.diff(rec, axis=0)
    np.testing.assert_allclose(per_cycle[:, 1], math.pi * c * w * amp**2, rtol=1e-4)  # dissipated
    np.testing.assert_allclose(per_cycle[:, 2], math.pi * c * w * amp**2 * (1 - math.cos(w * tau)), rtol=1e-4)


@pytest.mark.parametrize("phase_deg", [30.0, 55.0, 65.0, 89.0, 91.0, 120.0])
def test_a_delayed_damper_turns_the_structure_unstable_at_a_loss_factor_of_one(phase_deg):
    """For a damper ``eta = 1 - cos(w tau)`` and the numerical substructure receives
    ``-pi c w X^2 cos(w tau)`` per cycle: it loses energy to the specimen below 90 degrees of
    phase (eta < 1) and gains it beyond, so a damper's critical loss factor is 1 and the
    threshold of half of it, 0.5, is 60 degrees."""
    freq, c, amp = 2.0, 2e4, 2e-3
    w = 2 * math.pi * freq
    tau = math.radians(phase_deg) / w
    per, xd, xm, fm = _delayed_sine(freq, tau, amp, cycles=4, c_spec=c)
    ind = EnergyIndicator(DT, window=per * DT, threshold=10.0)
    rec = _feed(ind, xd, xm, fm, every=per)
    per_cycle = np.diff(rec, axis=0)
    eta = 1 - math.cos(w * tau)
    assert rec[-1, 3] == pytest.approx(eta, rel=1e-3)
    np.testing.assert_allclose(per_cycle[:, 0], -math.pi * c * w * amp**2 * math.cos(w * tau),
                               rtol=1e-3, atol=1e-6 * c * w * amp**2)
    assert (per_cycle[:, 0] > 0).all() == (phase_deg > 90.0) and (rec[-1, 3] > 1.0) == (phase_deg > 90.0)
    assert (rec[-1, 3] > DISSIPATIVE_THRESHOLD) == (phase_deg > 60.0)


def test_offline_energies_equal_the_streamed_ones():
    per, xd, xm, fm = _delayed_sine(4.0, 0.02, 1e-3, cycles=3, k_spec=1e6)
    ind = EnergyIndicator(DT)
    _feed(ind, xd, xm, fm)
    off = interface_energy(xd, xm, fm)
    assert off.created[-1] == pytest.approx(ind.energy, rel=1e-12)
    assert off.numerical[-1] == pytest.approx(ind.energy_numerical, rel=1e-12)
    assert off.specimen[-1] == pytest.approx(ind.energy_specimen, abs=1e-12)


@pytest.mark.parametrize("freq", [4.0, 3.61, 2.3])  # 2, 1.8 and 1.15 cycles in the 0.5 s window
def test_fires_on_a_destabilising_delay_and_not_on_a_small_one_or_a_lead(freq):
    w = 2 * math.pi * freq
    t = np.arange(8 * 4096) * DT
    for eta, fires in ((0.3, True), (0.15, False), (-0.3, False)):
        tau = math.asin(eta / (0.5 * math.pi)) / w
        xd = 1e-3 * np.sin(w * t)
        xm = 1e-3 * np.sin(w * (t - tau))
        ind = EnergyIndicator(DT)
        _feed(ind, xd, xm, 1.19e6 * xm)
        assert ind.fired is fires, (eta, ind.loss_factor)
        if fires:
            assert "diverging" in ind.reason and f"step {ind.fired_at}" in ind.reason
            assert ind.fired_at == ind.window_steps  # as soon as the first window is full


def test_min_energy_keeps_a_quiet_specimen_from_firing():
    per, xd, xm, fm = _delayed_sine(4.0, 0.012, 2e-6, cycles=8, k_spec=1.19e6)  # 2 um: 0.1 mJ per cycle
    ind = EnergyIndicator(DT)
    _feed(ind, xd, xm, fm)
    assert ind.loss_factor > 0.4 and not ind.fired
    ind = EnergyIndicator(DT, min_energy=0.0)
    _feed(ind, xd, xm, fm)
    assert ind.fired


def test_fired_latches_and_reset_clears():
    per, xd, xm, fm = _delayed_sine(4.0, 0.012, 1e-3, cycles=4, k_spec=1.19e6)
    ind = EnergyIndicator(DT)
    _feed(ind, xd, xm, fm)
    first = ind.fired_at
    for k in range(len(xd), len(xd) + 8192):  # the specimen at rest afterwards
        ind.update(k, 0.0, 0.0, 0.0)
    assert ind.fired and ind.fired_at == first
    ind.reset()
    assert not ind.fired and ind.reason is None and ind.energy == 0.0


def test_several_actuators_add_up():
    _, xd1, xm1, fm1 = _delayed_sine(4.0, 0.01, 1e-3, cycles=2, k_spec=1e6)
    _, xd2, xm2, fm2 = _delayed_sine(4.0, 0.003, 2e-3, cycles=2, k_spec=3e5)
    both = EnergyIndicator(DT, n_actuators=2, threshold=10.0)
    for k in range(len(xd1)):
        both.update(k, np.array([xd1[k], xd2[k]]), np.array([xm1[k], xm2[k]]), np.array([fm1[k], fm2[k]]))
    singles = []
    for xd, xm, fm in ((xd1, xm1, fm1), (xd2, xm2, fm2)):
        one = EnergyIndicator(DT, threshold=10.0)
        _feed(one, xd, xm, fm)
        singles.append(one)
    assert both.energy == pytest.approx(singles[0].energy + singles[1].energy, rel=1e-12)
    assert both.window_work == pytest.approx(singles[0].window_work + singles[1].window_work, rel=1e-9)


@pytest.mark.parametrize("field, kwargs", [("dt", {"dt": 0}), ("threshold", {"threshold": -1}),
                                           ("window", {"window": float("nan")}),
                                           ("min_energy", {"min_energy": -0.1}),
                                           ("n_actuators", {"n_actuators": 0})])
def test_bad_parameters_name_the_field(field, kwargs):
    args = {"dt": DT, **kwargs}
    with pytest.raises(ValueError, match=field):
        EnergyIndicator(args.pop("dt"), **args)


def test_steps_must_increase():
    ind = EnergyIndicator(DT)
    ind.update(0, 0.0, 0.0, 0.0)
    ind.update(1, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="increasing order"):
        ind.update(1, 0.0, 0.0, 0.0)


def _sdof_critical_delay(m, c, k_n, k_e):
    """Exact stability boundary of m x'' + c x' + k_n x + k_e x(t - tau) = 0 (s = i w)."""
    a, b, cc = m * m, c * c - 2 * m * k_n, k_n * k_n - k_e * k_e
    w2 = (-b + math.sqrt(b * b - 4 * a * cc)) / (2 * a)
    w = math.sqrt(w2)
    phase = -math.atan2(-c * w, m * w2 - k_n)  # k_e exp(-i w tau) = m w^2 - k_n - i c w
    return w, (phase % (2 * math.pi)) / w


@pytest.mark.parametrize("zeta, share", [(0.01, 0.1), (0.02, 0.3), (0.05, 0.3), (0.03, 0.6)])
def test_critical_loss_factor_matches_the_exact_delay_stability_boundary(zeta, share):
    m, k = 1000.0, 1e7
    k_e = share * k
    c = 2 * zeta * math.sqrt(k * m)
    w, tau = _sdof_critical_delay(m, c, k - k_e, k_e)
    exact = pure_delay_loss_factor(w, tau)  # the loss factor of the delay at which the loop goes unstable
    assert critical_loss_factor([[m]], [[c]], [[k]], [[k_e]]) == pytest.approx(exact, rel=0.01)


def test_benchmark_critical_loss_factors_lie_above_the_default_threshold():
    from rths.emulator import BENCHMARK_PARAMS as P
    from rths.structures.benchmark import vrths_case

    for case, expected in ((1, 0.51), (3, 0.31)):
        ref = vrths_case(case).partition.reference
        ke = np.zeros_like(ref.K)
        ke[0, 0] = P.ke
        eta = critical_loss_factor(ref.M, ref.C, ref.K, ke)
        assert eta == pytest.approx(expected, abs=0.01)
        assert eta > EnergyIndicator(DT).threshold


def _stream(run, **kwargs):
    ind = EnergyIndicator(run.dt, **kwargs)
    update = ind.update
    for k, (xd, xm, fm) in enumerate(zip(run.xd.tolist(), run.xm.tolist(), run.fm.tolist())):
        if update(k, xd, xm, fm).fired:
            break
    return ind


def _benchmark_run(controller, seconds=None, on_step=None, abort=None, site_out=None):
    """vRTHS case 1 under the built-in El Centro x0.4 through run_hybrid (no reference response)."""
    from rths.controllers.base import make_controller
    from rths.emulator.setup import benchmark_setup
    from rths.sites.loop.hybrid import run_hybrid
    from rths.sites.loop.local import LocalSite
    from rths.structures.benchmark import vrths_case
    from rths.structures.ground_motion import elcentro
    from rths.structures.integrators import make_integrator
    from rths.structures.substructure import IntegratedSubstructure

    case = vrths_case(1)
    part = case.partition
    ag = elcentro().scaled(0.4).resampled(1 / DT).accel
    if seconds is not None:
        ag = ag[: round(seconds / DT)]
    num = part.numerical
    numerical = IntegratedSubstructure(make_integrator("rk4", num.M, num.C, num.K, DT),
                                       np.outer(ag, -part.reference.M @ case.iota), part.Gamma)
    site = LocalSite(make_controller(controller, DT), benchmark_setup(dt=DT, seed=0))
    if site_out is not None:
        site_out.append(site)
    return run_hybrid(numerical, site, on_step=on_step, abort=abort)


def test_fires_before_the_stroke_limit_in_a_benchmark_run_made_unstable():
    """vRTHS case 1, El Centro x0.4, no compensation: 20-25 ms of plant delay, the loop diverges."""
    run = _benchmark_run("none")
    assert run.void and "stroke" in run.void_reason
    limit_step = run.steps - 1
    ind = _stream(run)
    assert ind.fired, ind.loss_factor
    lead_s = (limit_step - ind.fired_at) * run.dt
    assert lead_s > 0.25, f"fired only {lead_s:.3f} s before the stroke limit"
    assert np.max(np.abs(run.xm[: ind.fired_at + 1])) < 0.7 * 7e-3  # well inside the stroke then


def test_online_in_the_hybrid_loop_it_stops_the_run_before_the_stroke_limit():
    """The indicator as run_hybrid's on_step hook, setting its abort event: the run made unstable
    on purpose ends at the indicator's step, with the actuator well inside its stroke."""
    import threading

    indicator = EnergyIndicator(DT)
    abort = threading.Event()

    def on_step(k, trial, xm, fm, ctrl, response, truth):
        if indicator.update(k, trial[0], xm, fm).fired:
            abort.set()

    sites = []
    run = _benchmark_run("none", on_step=on_step, abort=abort, site_out=sites)
    site = sites[0]
    assert indicator.fired and run.void_reason == f"aborted at step {indicator.fired_at}", run.void_reason
    assert not site.void  # no device limit was reached
    assert np.max(np.abs(run.xm)) < 0.7 * 7e-3


def test_does_not_fire_on_a_stable_benchmark_run():
    """The benchmark's PI + lead controller (4.6 ms of residual delay), the strong part of the record."""
    run = _benchmark_run("pi-lead", seconds=20.0)
    assert not run.void
    ind = _stream(run)
    assert not ind.fired, ind.reason
    assert 0.0 < max(interface_energy(run.xd, run.xm, run.fm).created) < 100.0


@pytest.mark.parametrize("freq", [1.0, 3.61])
def test_through_the_emulated_loop_the_energy_matches_the_closed_form(freq):
    """run_hybrid, the benchmark setup (plant, specimen, noise, converters), no compensation.

    The closed form for x_d = X_d sin(w t), x_m = X_m sin(w t - phi) and the specimen
    f = m x'' + c x' + k x is E_num = pi X_d X_m [(k - m w^2) sin(phi) - c w cos(phi)] per cycle;
    X_m and phi are fitted to the measured displacement, k, m, c are the benchmark specimen's.
    """
    from rths.controllers.base import make_controller
    from rths.emulator import BENCHMARK_PARAMS as P
    from rths.emulator.setup import benchmark_setup
    from rths.sites.loop.hybrid import run_hybrid
    from rths.sites.loop.local import LocalSite
    from rths.structures.substructure import PrescribedTrajectory

    w = 2 * math.pi * freq
    amp = 1e-3
    cycles = 8
    n = round(cycles / (freq * DT)) + 1
    x = amp * np.sin(w * np.arange(n) * DT)
    site = LocalSite(make_controller("none", DT), benchmark_setup(dt=DT, seed=3))
    run = run_hybrid(PrescribedTrajectory(x, DT), site)
    assert not run.void and run.steps == n
    start = round(2 / (freq * DT))  # skip the plant's start-up transient
    t = run.t[start:]
    basis = np.column_stack([np.sin(w * t), np.cos(w * t)])
    (a, b), *_ = np.linalg.lstsq(basis, run.xm[start:], rcond=None)  # x_m = a sin + b cos
    x_m, phi = math.hypot(a, b), math.atan2(-b, a)
    assert 0.005 < phi / w < 0.05  # the plant lags by 5-50 ms
    energy = interface_energy(run.xd, run.xm, run.fm)
    end = start + round((cycles - 2) / (freq * DT))
    measured = (energy.numerical[end] - energy.numerical[start]) / (cycles - 2)
    closed = math.pi * amp * x_m * ((P.ke - P.me * w**2) * math.sin(phi) - P.ce * w * math.cos(phi))
    assert measured == pytest.approx(closed, rel=0.01)
    # the brief's pure-stiffness form, within the specimen's small mass and damping terms
    assert measured == pytest.approx(math.pi * P.ke * amp * x_m * math.sin(phi), rel=0.03)
    ind = EnergyIndicator(DT, threshold=10.0)
    _feed(ind, run.xd, run.xm, run.fm)
    assert ind.energy_numerical == pytest.approx(energy.numerical[-1], rel=1e-9)
