"""The critical delay against the closed-form SDOF result, python-control's margins, the exact
discrete-time loop, and time-domain runs just below and above it; link statistics and the
policy check."""

import math
from collections import deque

import numpy as np
import pytest

from rths.analysis.stability import (
    LinkStats,
    PolicyRefused,
    check_policy,
    critical_delay,
    discrete_critical_delay,
    ideal_lab,
    link_stats,
    partition_margin,
    plant_lab,
    recommend_policy,
    sampled_lab,
    sdof_critical_delay,
    sdof_critical_delay_approx,
    smith_loop,
    vrths_margin,
)
from rths.structures.models import LinearStructure

DT = 1 / 4096


def sdof(m, c, k):
    return LinearStructure(np.array([[m]]), np.array([[c]]), np.array([[k]]))


def sdof_params(zeta, alpha, fn=4.0, m=100.0):
    """(m, c, k_n, k_e) with zeta, w_n of the whole structure and alpha = k_e / (k_n + k_e)."""
    wn = 2 * math.pi * fn
    k = m * wn * wn
    return m, 2 * zeta * math.sqrt(m * k), (1 - alpha) * k, alpha * k


@pytest.mark.parametrize("zeta,alpha", [(0.02, 0.5), (0.05, 0.3), (0.05, 0.9), (0.01, 0.1)])
def test_root_crossing_matches_the_closed_form(zeta, alpha):
    m, c, kn, ke = sdof_params(zeta, alpha)
    tau, w = sdof_critical_delay(m, c, kn, ke)
    # independent check of the closed form itself: s = j w solves the characteristic equation
    assert abs(-m * w * w + 1j * c * w + kn + ke * np.exp(-1j * w * tau)) < 1e-9 * ke
    got = partition_margin(sdof(m, c, kn), [1.0], ideal_lab(ke))
    assert got.stable_at_zero
    assert got.tau_s == pytest.approx(tau, rel=1e-10)
    assert got.omega_rad_s == pytest.approx(w, rel=1e-10)


def test_python_control_margins_agree():
    """Delay margin = phase margin / crossover frequency, from control.stability_margins."""
    import control

    m, c, kn, ke = sdof_params(0.03, 0.4)
    L = control.tf([ke], [m, c, kn])
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(L, returnall=True)
    expected = min(math.radians(p) % (2 * math.pi) / w for p, w in zip(pm, wgc))
    assert partition_margin(sdof(m, c, kn), [1.0], ideal_lab(ke)).tau_s == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("zeta,alpha", [(0.01, 0.8), (0.02, 0.5), (0.05, 0.9)])
def test_small_delay_approximation_holds_when_two_zeta_over_alpha_is_small(zeta, alpha):
    m, c, kn, ke = sdof_params(zeta, alpha)
    exact, _ = sdof_critical_delay(m, c, kn, ke)
    approx = sdof_critical_delay_approx(m, c, kn, ke)
    assert approx == pytest.approx(2 * zeta / (alpha * math.sqrt((kn + ke) / m)))
    eps = 2 * zeta / alpha  # the crossing's phase w_n tau
    assert abs(approx / exact - 1) < 0.5 * eps**2 + 1e-3


def test_approximation_fails_outside_its_regime():
    """A soft specimen on a damped structure: 2 zeta / alpha ~ 1 or more; the small-delay formula
    is then far off, or the loop is stable at any delay (no crossing: |k_e| < min |Z_n(j w)|)."""
    m, c, kn, ke = sdof_params(0.1, 0.2)  # 2 zeta / alpha = 1
    exact, _ = sdof_critical_delay(m, c, kn, ke)
    assert math.isfinite(exact) and abs(sdof_critical_delay_approx(m, c, kn, ke) / exact - 1) > 0.2
    m, c, kn, ke = sdof_params(0.2, 0.15)
    tau, _ = sdof_critical_delay(m, c, kn, ke)
    assert tau == math.inf
    assert partition_margin(sdof(m, c, kn), [1.0], ideal_lab(ke)).tau_s == math.inf


def _free_vibration_growth(m, c, kn, ke, delay_steps, dt, seconds):
    """RK4-integrated SDOF whose restoring force k_e x is fed back ``delay_steps`` late."""
    from rths.structures.integrators import make_integrator

    integ = make_integrator("rk4", [[m]], [[c]], [[kn]], dt)
    integ.reset(x0=[1e-3])
    q = deque([1e-3] * delay_steps)
    x = []
    for _ in range(int(seconds / dt)):
        q.append(float(integ.x[0]))
        x.append(integ.step([0.0], [ke * q.popleft()])[0])
    x = np.abs(np.array(x))
    n = len(x) // 4
    return x[-n:].max() / x[n:2 * n].max()


def test_time_domain_decays_below_and_grows_above_the_critical_delay():
    """A pure delay in the loop, integrated in time: 10 % below tau_cr the free vibration decays,
    10 % above it grows (the explicit loop's own lag, half a step of held force, is counted)."""
    m, c, kn, ke = sdof_params(0.05, 0.5, fn=5.0)
    dt = 1e-4
    tau, _ = sdof_critical_delay(m, c, kn, ke)
    below = int(round((0.9 * tau - 0.5 * dt) / dt))
    above = int(round((1.1 * tau - 0.5 * dt) / dt))
    assert _free_vibration_growth(m, c, kn, ke, below, dt, 4.0) < 0.8
    assert _free_vibration_growth(m, c, kn, ke, above, dt, 4.0) > 1.2


def test_benchmark_margins_agree_with_the_exact_discrete_loop():
    """pi-lead on the benchmark plant: the continuous analysis minus the sampled loop's one period
    lands within one period of the discrete loop's first unstable delay (python-control
    eigenvalues); the sampled-lab analysis (impulse response of the real controller code)
    predicts that delay exactly."""
    from rths.controllers import make_controller
    from rths.emulator.transfer_system import BENCHMARK_PARAMS, LinearTransferSystem
    from rths.structures.benchmark import vrths_case

    d_cr = discrete_critical_delay(1, "pi-lead", dt=DT)
    cont = vrths_margin(1, "pi-lead", dt=DT)
    assert abs(cont.link_delay_s / DT - d_cr) < 1.5
    bc = vrths_case(1)
    lab = sampled_lab(make_controller("pi-lead", DT), LinearTransferSystem(BENCHMARK_PARAMS, DT))
    samp = partition_margin(bc.numerical, bc.Gamma, lab, dt=DT)
    assert math.ceil(samp.link_delay_s / DT) == d_cr


def _lockstep_growth(delay, seconds=8.0):
    from rths.controllers import make_controller
    from rths.emulator.setup import benchmark_setup
    from rths.sites.loop.hybrid import run_hybrid
    from rths.sites.loop.local import LocalSite
    from rths.structures.benchmark import vrths_case
    from rths.structures.integrators import make_integrator
    from rths.structures.substructure import IntegratedSubstructure

    class Late:
        uses_trial_derivatives = False

        def __init__(self, ctrl, d):
            self.ctrl, self.d = ctrl, d

        def reset(self):
            self.ctrl.reset()
            self.q = deque([0.0] * self.d)

        def step(self, xd, xm, fm, vd=None, ad=None):
            self.q.append(xd)
            return self.ctrl.step(self.q.popleft(), xm, fm)

    bc = vrths_case(1)
    n = int(seconds / DT)
    ag = np.zeros(n)
    ag[: int(0.05 / DT)] = 1.0  # a short pulse, then free vibration
    load = np.outer(ag, -bc.reference.M @ bc.iota)
    integ = make_integrator("rk4", bc.numerical.M, bc.numerical.C, bc.numerical.K, DT)
    run = run_hybrid(IntegratedSubstructure(integ, load, bc.Gamma),
                     LocalSite(Late(make_controller("pi-lead", DT), delay), benchmark_setup(dt=DT, noise=False, quantize=False)))
    x = np.abs(run.xd)
    q = len(x) // 4
    return x[-q:].max() / x[q:2 * q].max()


def test_benchmark_lockstep_runs_decay_below_and_grow_above_the_predicted_delay():
    """The real loop code (emulated benchmark setup, pi-lead, case 1) with the target delayed
    four periods (10 %) below and above the predicted critical link delay."""
    d = vrths_margin(1, "pi-lead", dt=DT).link_delay_s / DT
    assert _lockstep_growth(int(d) - 4) < 0.9
    assert _lockstep_growth(int(d) + 5) > 1.1


def test_issue_figures_the_partitions_critical_delays():
    """Ideal actuator: 8.5-14.4 ms of round trip for cases 4..1 (the issue's 9-15 ms); the
    benchmark plant without compensation is unstable already (its ~22 ms lag exceeds them)."""
    ideal = [vrths_margin(c, "ideal").link_delay_s * 1e3 for c in (1, 2, 3, 4)]
    assert ideal == pytest.approx([14.4, 12.0, 9.7, 8.5], abs=0.1)
    none = vrths_margin(1, "none")
    assert not none.stable_at_zero and none.tau_s < 0


def test_smith_loop_with_an_exact_model_is_stable_at_any_delay_and_with_error_is_finite():
    m, c, kn, ke = sdof_params(0.03, 0.5)
    st = sdof(m, c, kn)
    exact = partition_margin(st, [1.0], ideal_lab(ke))
    perfect = critical_delay(smith_loop(st, [1.0], ideal_lab(ke), ideal_lab(ke * (1 + 1e-12))))
    assert perfect.tau_s == math.inf
    off = critical_delay(smith_loop(st, [1.0], ideal_lab(ke), ideal_lab(0.7 * ke)))
    assert math.isfinite(off.tau_s) and off.tau_s > exact.tau_s


def test_link_stats_against_numpy():
    rng = np.random.default_rng(0)
    x = rng.normal(0.02, 0.002, 5000)
    s = link_stats(x)
    assert s.p50_s == pytest.approx(np.median(x)) and s.p99_s == pytest.approx(np.percentile(x, 99))
    assert s.jitter_s == pytest.approx(0.002, rel=0.05) and s.n == 5000
    with pytest.raises(ValueError, match="at least 2"):
        link_stats([0.01])
    with pytest.raises(ValueError, match="finite"):
        link_stats([0.01, -1.0])


def _link(p50, p99):
    return LinkStats(100, p50, p50, p99, (p99 - p50) / 2.33, p50 * 0.8, p99 * 1.1)


def test_policy_refuses_realtime_over_a_long_link_and_names_what_works():
    margin = vrths_margin(1, "pi-lead")
    short = recommend_policy(margin, _link(0.003, 0.004))
    assert short.realtime_ok and short.allowed[0] == "realtime"
    check_policy("realtime", short)
    far = recommend_policy(margin, _link(0.020, 0.024), step_s=1 / 1024)
    assert not far.realtime_ok and far.margin_s < 0
    assert "realtime refused" in far.text and "--policy continuous" in far.text and "--policy predicted" in far.text
    assert "9.8 ms" in far.text and "24.0 ms" in far.text
    with pytest.raises(PolicyRefused, match="realtime refused") as err:
        check_policy("realtime", far)
    assert isinstance(err.value, ValueError)
    check_policy("realtime", far, force=True)
    check_policy("continuous", far)
    with pytest.raises(ValueError, match="unknown"):
        check_policy("fast", far)


def test_policy_when_the_loop_is_unstable_without_the_link():
    adv = recommend_policy(vrths_margin(1, "none"), _link(0.001, 0.002))
    assert not adv.realtime_ok and "unstable even without the link" in adv.text


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="stiffness"):
        ideal_lab(-1.0)
    with pytest.raises(ValueError, match="controller"):
        plant_lab(controller="magic")
    with pytest.raises(ValueError, match="one actuator"):
        partition_margin(sdof(1, 1, 1), np.ones((1, 2)), ideal_lab(1.0))
    with pytest.raises(ValueError, match="w_range"):
        critical_delay(lambda s: s, w_range=(10.0, 1.0))


@pytest.mark.parametrize("mode", ["normal", "two-mode"])
def test_the_playout_delay_bounds_the_uplink_p99_from_round_trips(mode):
    from rths.analysis.stability import link_stats, playout_delay_s

    rng = np.random.default_rng(7)
    n = 20000
    if mode == "normal":   # 30 +/- 7 ms each way, independent
        up, down = (np.clip(rng.normal(0.030, 0.007, n), 0.005, None) for _ in range(2))
    else:                  # a route that switches: 60 ms, or 80 ms one time in five
        up, down = (0.060 + 0.020 * (rng.random(n) < 0.2) + rng.normal(0, 0.002, n) for _ in range(2))
    stats = link_stats(up + down)
    true_p99 = np.quantile(up, 0.99)
    assert playout_delay_s(stats, 0.0) >= true_p99
    if mode == "normal":   # half the round trip's p99 averages the two directions' jitter away
        assert 0.5 * stats.p99_s < true_p99


def test_the_playout_delay_of_a_link_without_jitter_is_half_its_round_trip():
    from rths.analysis.stability import link_stats, playout_delay_s

    stats = link_stats(np.full(100, 0.020))
    assert playout_delay_s(stats, 0.002) == pytest.approx(0.012)
