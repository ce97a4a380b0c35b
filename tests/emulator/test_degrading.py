"""The degrading frame behind the benchmark actuators, against an independent integration (scipy)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rths.emulator import BENCHMARK_PARAMS, LinearTransferSystem, benchmark_setup
from rths.emulator.degrading import DegradingFrame, DegradingTransferSystem, StiffnessDegradation

DT = 1 / 4096
M = np.eye(3) * 30.0
C = np.array([[314.97, -127.32, 0.0], [-127.32, 314.97, -127.32], [0.0, -127.32, 187.64]])
K0 = (1.0e6, 1.0e6, 1.0e6)
FRAME = DegradingFrame(M, C, K0)


def benchmark_rates(t, s, u, law, p=BENCHMARK_PARAMS):
    """The benchmark plant's equations written out (Silva et al. 2020), with the storey damage law.

    State: Q, Q', f, x, v (3 each), cumulative absolute drift D (3).  Independent of
    LinearTransferSystem: the specimen term uses the storey stiffness directly.
    """
    q, dq, f, x, v, cum = s.reshape(6, 3)
    d = law.damage(t, cum)
    k = np.array(K0) * (1 - d)
    drift = x - np.r_[0.0, x[:-1]]
    storey = k * drift                                # storey shear forces
    restoring = storey - np.r_[storey[1:], 0.0]       # net spring force on each floor
    ddq = p.a1b0 * (p.gain * u - x) - p.b1 * dq - p.b2 * q
    df = q - p.a3 * f - p.a2 * v
    dv = np.linalg.solve(M, f - C @ v - restoring)
    ddrift = v - np.r_[0.0, v[:-1]]
    return np.concatenate([dq, ddq, df, v, dv, np.abs(ddrift)])


def reference(u_seq, law, t_end_samples):
    s = np.zeros(18)
    xs, fs = [], []
    for k in range(t_end_samples):
        sol = solve_ivp(benchmark_rates, (k * DT, (k + 1) * DT), s, args=(u_seq[k], law),
                        method="DOP853", rtol=1e-10, atol=1e-14)
        s = sol.y[:, -1]
        xs.append(s[9:12].copy())
        fs.append(s[6:9].copy())
    return np.array(xs), np.array(fs), s[15:18]


def commands(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    base = 3e-3 * np.sin(2 * np.pi * 6 * t)
    return np.column_stack([base * 0.5, base * 0.9, base]) + 2e-4 * rng.standard_normal((n, 3))


@pytest.mark.parametrize("law", [StiffnessDegradation("drift", loss=0.4, drift_scale=0.01),
                                 StiffnessDegradation("time", loss=0.3, start_s=0.05, end_s=0.2)])
def test_matches_independent_integration(law):
    n = 1200
    u = commands(n)
    ts = DegradingTransferSystem(FRAME, law, dt=DT, refresh=0.0)
    x = np.array([ts.step(uk)[0] for uk in u])
    f = ts.force
    xr, fr, cum = reference(u, law, n)
    assert ts.damage.max() > 0.1  # the stiffness really degraded within the run
    scale = np.abs(xr).max()
    assert np.abs(x - xr).max() < 2e-3 * scale
    np.testing.assert_allclose(f, fr[-1], atol=2e-3 * np.abs(fr).max())
    if law.kind == "drift":  # the sampled total variation of the drift matches the integral of |drift'|
        np.testing.assert_allclose(ts.cumulative_drift, cum, rtol=2e-3)


def test_refresh_tolerance_keeps_the_response():
    law = StiffnessDegradation("drift", loss=0.4, drift_scale=0.01)
    u = commands(1200, seed=1)
    exact = DegradingTransferSystem(FRAME, law, dt=DT, refresh=0.0)
    coarse = DegradingTransferSystem(FRAME, law, dt=DT, refresh=1e-3)
    xe = np.array([exact.step(uk)[0] for uk in u])
    xc = np.array([coarse.step(uk)[0] for uk in u])
    assert coarse.refreshes < exact.refreshes / 3
    assert np.abs(xe - xc).max() < 5e-3 * np.abs(xe).max()


def test_without_loss_it_is_the_linear_plant():
    u = commands(800, seed=2)
    ts = DegradingTransferSystem(FRAME, StiffnessDegradation("drift", loss=0.0), dt=DT)
    lin = LinearTransferSystem([BENCHMARK_PARAMS] * 3, DT, FRAME.specimen())
    for uk in u:
        x1, f1 = ts.step(uk)
        x2, f2 = lin.step(uk)
    np.testing.assert_allclose(x1, x2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(f1, f2, rtol=1e-12, atol=1e-9)


def test_static_response_of_the_degraded_frame():
    # constant command after a time-law ramp to 30 % loss: at rest, the servo loop gives
    # f = k_s (g u - x) with k_s = a1b0 / (b2 a3) and the frame K_d x = f (closed form)
    law = StiffnessDegradation("time", loss=0.3, start_s=0.0, end_s=0.05)
    ts = DegradingTransferSystem(FRAME, law, dt=DT, refresh=0.0)
    u = np.array([1e-3, 2e-3, 3e-3])
    for _ in range(int(3.0 / DT)):
        x, f = ts.step(u)
    p = BENCHMARK_PARAMS
    ks = p.a1b0 / (p.b2 * p.a3)
    kd = FRAME.stiffness(np.full(3, 0.3))
    x_static = np.linalg.solve(kd + ks * np.eye(3), ks * p.gain * u)
    np.testing.assert_allclose(x, x_static, rtol=1e-6)
    np.testing.assert_allclose(f, kd @ x_static, rtol=1e-5)
    np.testing.assert_allclose(ts.stiffness_factor, 0.7)


def test_drops_into_the_emulated_setup():
    ts = DegradingTransferSystem(FRAME, StiffnessDegradation(), dt=DT)
    setup = benchmark_setup(transfer_system=ts, seed=0)
    xm, fm = setup.step(np.array([1e-4, 1e-4, 1e-4]))
    assert xm.shape == (3,) and not setup.void
    setup.reset()
    assert ts.refreshes == 1 and np.all(ts.damage == 0)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="loss"):
        StiffnessDegradation(loss=1.2)
    with pytest.raises(ValueError, match="kind"):
        StiffnessDegradation(kind="cycles")
    with pytest.raises(ValueError, match="storey_stiffness"):
        DegradingFrame(M, C, (1e6, -1.0, 1e6))
    with pytest.raises(ValueError, match="one per floor"):
        DegradingTransferSystem(FRAME, StiffnessDegradation(), [BENCHMARK_PARAMS] * 2)
