"""Bouc-Wen storeys (Bouc 1967; Wen 1976) against scipy's ODE solver and closed forms."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rths.structures.hysteresis import BoucWenStorey, HystereticShearBuilding, drift_matrix
from rths.structures.models import shear_building_stiffness


def wen_time_rhs(U, omega, dy, A, beta, gamma, n):
    """dz/dt = (A u' - beta |u'| |z|^(n-1) z - gamma u' |z|^n) / dy, u = U sin(omega t)."""
    def rhs(t, y):
        z = y[0]
        du = U * omega * np.cos(omega * t)
        return [(A * du - beta * abs(du) * abs(z) ** (n - 1) * z - gamma * du * abs(z) ** n) / dy]
    return rhs


@pytest.mark.parametrize("n, beta, gamma, A", [(1.0, 0.5, 0.5, 1.0), (2.0, 0.6, 0.4, 1.0),
                                               (3.0, 0.25, 0.75, 1.2)])
def test_sinusoidal_drift_matches_solve_ivp(n, beta, gamma, A):
    k0, alpha, dy = 2.0e6, 0.1, 2.0e-3
    U, omega = 3 * dy, 2 * np.pi * 1.0
    t = np.arange(0, 801) / 400.0  # two cycles, the drift peaks fall on samples
    sol = solve_ivp(wen_time_rhs(U, omega, dy, A, beta, gamma, n), (0, t[-1]), [0.0], t_eval=t,
                    rtol=1e-11, atol=1e-13, max_step=1e-3, method="DOP853")
    u = U * np.sin(omega * t)
    f_ref = alpha * k0 * u + (1 - alpha) * k0 * dy * sol.y[0]
    s = BoucWenStorey(k0, alpha, dy, A=A, beta=beta, gamma=gamma, n=n)
    f = np.array([s.step(ui) for ui in u])
    np.testing.assert_allclose(f, f_ref, atol=1e-8 * np.max(np.abs(f_ref)))


def test_large_increment_matches_closed_form_n1():
    # n = 1, monotonic loading from z = 0: z(u) = A/(b+g) (1 - exp(-(b+g) u / dy)).
    k0, alpha, dy, A, b, g = 1e6, 0.05, 1e-3, 1.0, 0.7, 0.3
    s = BoucWenStorey(k0, alpha, dy, A=A, beta=b, gamma=g, n=1)
    u = 5 * dy
    f = s.step(u)  # one increment of five yield drifts
    z = A / (b + g) * (1 - np.exp(-(b + g) * u / dy))
    assert s.z == pytest.approx(z, rel=1e-9)
    assert f == pytest.approx(alpha * k0 * u + (1 - alpha) * k0 * dy * z, rel=1e-9)


def test_large_increment_matches_solve_ivp_n2():
    dy, A, b, g, n = 1e-3, 1.0, 0.5, 0.5, 2.0
    s = BoucWenStorey(1e6, 0.0, dy, A=A, beta=b, gamma=g, n=n)
    s.step(2 * dy)
    s.step(-1.5 * dy)  # one unloading increment of 3.5 dy
    def rhs(u, z, sgn):
        return [(A - abs(z[0]) ** n * (g + b * sgn * np.sign(z[0]))) / dy]
    z1 = solve_ivp(rhs, (0, 2 * dy), [0.0], args=(1.0,), rtol=1e-12, atol=1e-14).y[0, -1]
    z2 = solve_ivp(rhs, (2 * dy, -1.5 * dy), [z1], args=(-1.0,), rtol=1e-12, atol=1e-14,
                   max_step=dy / 100).y[0, -1]
    assert s.z == pytest.approx(z2, rel=1e-7, abs=1e-9)


def test_alpha_one_is_linear():
    s = BoucWenStorey(3e6, 1.0, 1e-3, beta=0.5, gamma=0.5, n=2)
    rng = np.random.default_rng(1)
    for u in rng.normal(0, 5e-3, 50):
        assert s.step(u) == pytest.approx(3e6 * u, rel=1e-14)
        assert s.tangent() == pytest.approx(3e6, rel=1e-14)


@pytest.mark.parametrize("A, beta, gamma, n", [(1.0, 0.5, 0.5, 1.0), (1.5, 0.3, 0.2, 2.0),
                                               (1.0, 0.1, 0.9, 4.0)])
def test_ultimate_z(A, beta, gamma, n):
    s = BoucWenStorey(1e6, 0.0, 1e-3, A=A, beta=beta, gamma=gamma, n=n)
    z_ult = (A / (beta + gamma)) ** (1 / n)
    assert s.z_ultimate == pytest.approx(z_ult)
    s.step(60e-3)
    assert s.z == pytest.approx(z_ult, rel=1e-9)
    assert s.tangent() == pytest.approx(0.0, abs=1e-6 * 1e6)  # alpha = 0: perfectly plastic
    s.step(-60e-3)
    assert s.z == pytest.approx(-z_ult, rel=1e-9)


def test_small_amplitude_tangent_is_k0():
    k0, dy = 2.5e6, 2e-3
    s = BoucWenStorey(k0, 0.2, dy, A=1.0, beta=0.5, gamma=0.5, n=2)
    assert s.tangent() == pytest.approx(k0)
    du = 1e-7 * dy
    assert s.step(du) / du == pytest.approx(k0, rel=1e-6)


def test_unloading_tangent_n1_beta_equals_gamma():
    # At z = z_ult on unloading: dz/du = (A + beta z - gamma z)/dy = A/dy -> tangent k0.
    s = BoucWenStorey(1e6, 0.1, 1e-3, beta=0.5, gamma=0.5, n=1)
    s.step(0.05)
    assert s.tangent(direction=-1) == pytest.approx(1e6, rel=1e-9)
    assert s.tangent(direction=+1) == pytest.approx(0.1e6, rel=1e-6)


def test_trial_does_not_commit_and_reset():
    s = BoucWenStorey(1e6, 0.1, 1e-3)
    f_trial, _ = s.trial(2e-3)
    assert s.z == 0.0 and s.u == 0.0
    assert s.step(2e-3) == f_trial
    s.reset()
    assert (s.u, s.z) == (0.0, 0.0)


@pytest.mark.parametrize("kw, match", [({"k0": -1}, "k0 must be a positive"),
                                       ({"alpha": 1.5}, "alpha must be in"),
                                       ({"dy": 0}, "dy must be a positive"),
                                       ({"n": 0.5}, "n must be >= 1"),
                                       ({"beta": -0.5, "gamma": 0.2}, "beta \\+ gamma")])
def test_bad_parameters(kw, match):
    args = {"k0": 1e6, "alpha": 0.1, "dy": 1e-3, **kw}
    with pytest.raises(ValueError, match=match):
        BoucWenStorey(**args)


def test_building_splits_linear_and_hysteretic_parts():
    bw1 = BoucWenStorey(4e6, 0.2, 2e-3, n=2)
    bw3 = BoucWenStorey(2e6, 0.5, 1e-3, n=1)
    b = HystereticShearBuilding([1000.0, 900.0, 800.0], [bw1, 3e6, bw3], zeta=0.05)
    np.testing.assert_allclose(b.K_lin, shear_building_stiffness([0.8e6, 3e6, 1e6]))
    np.testing.assert_allclose(b.K0, shear_building_stiffness([4e6, 3e6, 2e6]))
    np.testing.assert_allclose(b.tangent_stiffness(), b.K0)
    np.testing.assert_allclose(b.initial_structure().modal_damping_ratios(), 0.05, rtol=1e-9)
    x = np.array([3e-3, 4e-3, 6e-3])
    r_trial = b.trial_restoring_force(x)
    assert bw1.z == 0.0 and bw3.z == 0.0  # not committed
    r = b.restoring_force(x)
    np.testing.assert_array_equal(r, r_trial)
    # Independent storeys at drifts 3, 1, 2 mm; floor forces r_i = f_i - f_{i+1}.
    s1 = BoucWenStorey(4e6, 0.2, 2e-3, n=2)
    s3 = BoucWenStorey(2e6, 0.5, 1e-3, n=1)
    s1.step(3e-3)
    s3.step(2e-3)
    h1, h3 = s1.hysteretic_force(), s3.hysteretic_force()
    np.testing.assert_allclose(r, [h1, -h3, h3], rtol=1e-14)
    # total storey shears: linear + hysteretic
    np.testing.assert_allclose(b.storey_forces(), [s1.force_of(3e-3, s1.z), 3e6 * 1e-3,
                                                   s3.force_of(2e-3, s3.z)], rtol=1e-14)
    # equilibrium: floor forces are K_lin x + r_nl = T.T f_storey
    np.testing.assert_allclose(b.K_lin @ x + r, drift_matrix(3).T @ b.storey_forces(),
                               rtol=1e-12)
    b.reset()
    assert bw1.z == 0.0 and bw3.z == 0.0


def test_building_all_linear_limit():
    b = HystereticShearBuilding([1.0, 1.0], [BoucWenStorey(10.0, 1.0, 1e-3), 5.0])
    np.testing.assert_array_equal(b.restoring_force([1.0, 3.0]), [0.0, 0.0])
    np.testing.assert_allclose(b.linear_part().K, [[15, -5], [-5, 5]])
    with pytest.raises(ValueError, match="x must have 2 floor displacements"):
        b.restoring_force([1.0])
    with pytest.raises(ValueError, match="storeys must have one entry per floor"):
        HystereticShearBuilding([1.0, 1.0], [5.0])


def test_sdof_hysteretic_oscillator_energy_dissipation():
    # Free vibration of an undamped Bouc-Wen SDOF with scipy's solver on (x, v, z): the
    # hysteresis dissipates energy, the linear limit (alpha = 1) does not.
    m, k0, dy = 100.0, 1e5, 1e-3
    def rhs(t, y, alpha):
        x, v, z = y
        dz = (v - 0.5 * abs(v) * z - 0.5 * v * abs(z)) / dy
        f = alpha * k0 * x + (1 - alpha) * k0 * dy * z
        return [v, -f / m, dz]
    for alpha, lost in ((1.0, False), (0.1, True)):
        sol = solve_ivp(rhs, (0, 1.0), [5 * dy, 0.0, 0.0], args=(alpha,), rtol=1e-9,
                        atol=1e-12, max_step=1e-3)
        # Replay the solver's displacement history through the storey: same z at the end.
        s = BoucWenStorey(k0, alpha, dy)
        s.reset(drift=5 * dy)
        for x in sol.y[0][1:]:
            s.step(x)
        assert s.z == pytest.approx(sol.y[2, -1], abs=2e-4)
        amp = np.max(np.abs(sol.y[0][sol.t > 0.8]))
        assert (amp < 4 * dy) == lost


def test_mdof_split_reproduces_coupled_ode():
    # M a + C v + K_lin x + r_nl(x) = p, stepped with a central-difference loop written here,
    # against scipy's solution of the coupled ODE in (x, v, z) with the full storey law.
    m, k0, alpha, dy, k2 = 500.0, 2e6, 0.1, 1e-3, 1.5e6
    b = HystereticShearBuilding([m, m], [BoucWenStorey(k0, alpha, dy, n=1), k2], zeta=0.02)
    M, C, K = b.M, b.C, b.K_lin
    def ag(t):
        return 6.0 * np.sin(2 * np.pi * 2.0 * t)  # m/s^2
    def p(t):
        return -M @ np.ones(2) * ag(t)

    def rhs(t, y):
        x, v, z = y[:2], y[2:4], y[4]
        du = v[0]
        dz = (du - 0.5 * abs(du) * z - 0.5 * du * abs(z)) / dy
        f1 = alpha * k0 * x[0] + (1 - alpha) * k0 * dy * z
        f2 = k2 * (x[1] - x[0])
        force = np.array([f1 - f2, f2])
        a = np.linalg.solve(M, p(t) - C @ v - force)
        return np.concatenate([v, a, [dz]])

    dt, T = 1e-4, 1.0
    t = np.arange(int(T / dt) + 1) * dt
    sol = solve_ivp(rhs, (0, T), np.zeros(5), t_eval=t, rtol=1e-10, atol=1e-13, max_step=1e-3)
    Keff = M / dt ** 2 + C / (2 * dt)
    x_prev, x = np.zeros(2), np.zeros(2)
    xs = [x]
    b.reset()
    for k in range(len(t) - 1):
        r = b.restoring_force(x)
        rhs_k = p(t[k]) - K @ x - r + 2 * M @ x / dt ** 2 - (M / dt ** 2 - C / (2 * dt)) @ x_prev
        x_prev, x = x, np.linalg.solve(Keff, rhs_k)
        xs.append(x)
    xs = np.array(xs)
    assert np.max(np.abs(sol.y[4])) > 0.9  # the storey yielded
    scale = np.max(np.abs(sol.y[:2]))
    np.testing.assert_allclose(xs, sol.y[:2].T, atol=1e-5 * scale)
