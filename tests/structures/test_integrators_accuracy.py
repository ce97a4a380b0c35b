"""Accuracy of rths.structures.integrators against closed forms, published values and scipy.

Oracles (all computed here, independently of the integrator code):
- closed-form principal eigenvalues of the SDOF amplification: CDM / Newmark explicit
  (omega_bar dt = 2 arcsin(Omega/2) undamped; roots of (1+zeta Omega) z^2 - (2 - Omega^2) z
  + (1 - zeta Omega) damped), CAAM / Tustin / Chang / CR / KR-alpha(rho_inf = 1) (the bilinear map
  z = (1 + s dt/2)/(1 - s dt/2), undamped 2 arctan(Omega/2)), RK4 (z = R(s dt), the degree-4
  Taylor polynomial);
- amplification matrices written from the papers' SDOF equations (Hilber & Hughes 1978 for the
  Newmark/HHT family, Kolay & Ricles 2014 for KR-alpha, the leapfrog recurrences for CDM-RST);
- published spectral radii at Omega -> infinity: HHT (1 + alpha)/(1 - alpha), KR-alpha rho_inf;
- the exact solution (matrix exponential) and scipy.signal.cont2discrete('foh').
The simulated free vibration is reduced to its principal eigenvalue rho exp(i Omega_bar) by a
linear-prediction (Prony) fit; period elongation is Omega/Omega_bar - 1 and algorithmic damping
-ln(rho)/Omega_bar (Hilber & Hughes 1978).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy import signal

from rths.structures.integrators import INTEGRATORS, make_integrator

OMEGAS = [0.01, 0.05, 0.1, 0.3, 0.6, 1.0, 1.5]
ZETAS = [0.0, 0.05]

# scheme name -> (CLI name, parameters)
SCHEMES = {
    "cdm": ("cdm", {}),
    "cdm-rst": ("cdm-rst", {}),
    "newmark-explicit": ("newmark-explicit", {}),
    "caam": ("caam", {}),
    "newmark": ("newmark", {}),
    "newmark(0.3025,0.6)": ("newmark", {"beta": 0.3025, "gamma": 0.6}),
    "chang": ("chang", {}),
    "cr": ("cr", {}),
    "hht-alpha(-0.05)": ("hht-alpha", {"alpha": -0.05}),
    "hht-alpha(-1/3)": ("hht-alpha", {"alpha": -1 / 3}),
    "alpha-os(-0.1)": ("alpha-os", {"alpha": -0.1}),
    "kr-alpha(1)": ("kr-alpha", {"rho_inf": 1.0}),
    "kr-alpha(0.5)": ("kr-alpha", {"rho_inf": 0.5}),
    "kr-alpha(0)": ("kr-alpha", {"rho_inf": 0.0}),
    "rk4": ("rk4", {}),
    "tustin": ("tustin", {}),
}


def test_every_registered_scheme_is_covered():
    assert {cli for cli, _ in SCHEMES.values()} == set(INTEGRATORS)


# ------------------------------------------------------------------------------- oracles
def _continuous_pole(zeta: float) -> complex:
    """Pole of x'' + 2 zeta x' + x = 0 (omega = 1) with positive imaginary part."""
    return complex(-zeta, np.sqrt(1 - zeta**2))


def _pick_principal(roots: np.ndarray) -> complex:
    roots = np.asarray(roots, dtype=complex)
    return complex(roots[np.argmax(roots.imag)])


def _newmark_hht_amplification(Om, zeta, beta, gamma, alpha=0.0):
    """Hilber & Hughes (1978), scaled state y = [x, dt v, dt^2 a] (omega = 1, dt = Om)."""
    c, k = 2 * zeta * Om, Om**2  # dt^2 * (c v, k x) in the scaled variables
    L = np.array([[1.0, 0.0, -beta],
                  [0.0, 1.0, -gamma],
                  [(1 + alpha) * k, (1 + alpha) * c, 1.0]])
    R = np.array([[1.0, 1.0, 0.5 - beta],
                  [0.0, 1.0, 1 - gamma],
                  [alpha * k, alpha * c, 0.0]])
    return np.linalg.solve(L, R)


def _kr_alpha_amplification(Om, zeta, rho):
    """Kolay & Ricles (2014) SDOF recurrences, scaled y = [x, dt v, dt^2 a], omega = 1."""
    am = (2 * rho - 1) / (rho + 1)
    af = rho / (rho + 1)
    gamma = 0.5 - am + af
    beta = 0.25 * (1 - am + af) ** 2
    c, k = 2 * zeta * Om, Om**2
    D = 1 + gamma * c + beta * k
    a1 = 1 / D
    a2 = (0.5 + gamma) * a1
    a3 = (am + af * (gamma * c + beta * k)) / D
    A = np.zeros((3, 3))
    for j, y in enumerate(np.eye(3)):
        x, v, a = y
        x1 = x + v + a2 * a
        v1 = v + a1 * a
        acc = -(a3 * a + c * ((1 - af) * v1 + af * v) + k * ((1 - af) * x1 + af * x)) / (1 - a3)
        A[:, j] = [x1, v1, acc]
    return A


def _cdm_rst_amplification(Om, zeta):
    """Leapfrog CDM with explicit velocity: y = [x, v, a_prev], omega = 1, dt = Om."""
    dt, c = Om, 2 * zeta
    A = np.zeros((3, 3))
    for j, y in enumerate(np.eye(3)):
        x, v, a_prev = y
        a = -(c * v + x)
        v_half = v - 0.5 * dt * a_prev + dt * a
        x1 = x + dt * v_half
        A[:, j] = [x1, v_half + 0.5 * dt * a, a]
    return A


def oracle_eigenvalue(key: str, Om: float, zeta: float) -> complex:
    """Principal eigenvalue of the scheme's amplification, computed independently."""
    cli, par = SCHEMES[key]
    s = _continuous_pole(zeta)
    if cli in ("cdm", "newmark-explicit"):
        return _pick_principal(np.roots([1 + zeta * Om, -(2 - Om**2), 1 - zeta * Om]))
    if cli in ("caam", "tustin", "chang", "cr") or (cli == "kr-alpha" and par["rho_inf"] == 1):
        return (1 + s * Om / 2) / (1 - s * Om / 2)
    if cli == "newmark" and not par:
        return (1 + s * Om / 2) / (1 - s * Om / 2)
    if cli == "rk4":
        q = s * Om
        return 1 + q + q**2 / 2 + q**3 / 6 + q**4 / 24
    if cli == "newmark":
        A = _newmark_hht_amplification(Om, zeta, par["beta"], par["gamma"])
    elif cli in ("hht-alpha", "alpha-os"):
        al = par["alpha"]
        A = _newmark_hht_amplification(Om, zeta, (1 - al) ** 2 / 4, (1 - 2 * al) / 2, al)
    elif cli == "kr-alpha":
        A = _kr_alpha_amplification(Om, zeta, par["rho_inf"])
    elif cli == "cdm-rst":
        A = _cdm_rst_amplification(Om, zeta)
    else:  # pragma: no cover
        raise KeyError(key)
    return _pick_principal(np.linalg.eigvals(A))


# ------------------------------------------------------------------------------- simulation
def free_vibration(key: str, Om: float, zeta: float, nsteps: int) -> np.ndarray:
    cli, par = SCHEMES[key]
    it = make_integrator(cli, 1.0, 2 * zeta, 1.0, Om, **par)
    it.reset(x0=[1.0], v0=[0.3])
    return np.array([1.0] + [it.step(0.0, 0.0)[0] for _ in range(nsteps)])


def prony_principal(x: np.ndarray, order: int = 3, skip: int = 6) -> complex:
    """Principal eigenvalue of a noise-free free response by linear prediction."""
    x = x[skip:]
    X = np.column_stack([x[order - 1 - i:len(x) - 1 - i] for i in range(order)])
    coef = np.linalg.lstsq(X, x[order:], rcond=None)[0]
    return _pick_principal(np.roots(np.r_[1.0, -coef]))


def _nsteps(Om: float) -> int:
    return int(min(2000, max(80, 3 * 2 * np.pi / Om)))


def _period_elongation(z: complex, Om: float) -> float:
    return Om / abs(np.angle(z)) - 1


def _algorithmic_damping(z: complex) -> float:
    return -np.log(abs(z)) / abs(np.angle(z))


@pytest.mark.parametrize("zeta", ZETAS)
@pytest.mark.parametrize("key", list(SCHEMES))
def test_free_vibration_matches_amplification_oracle(key, zeta):
    for Om in OMEGAS:
        z_sim = prony_principal(free_vibration(key, Om, zeta, _nsteps(Om)))
        z_ref = oracle_eigenvalue(key, Om, zeta)
        assert abs(np.angle(z_sim)) == pytest.approx(abs(np.angle(z_ref)), rel=1e-6), (key, Om)
        assert abs(z_sim) == pytest.approx(abs(z_ref), abs=1e-7), (key, Om)
        # period elongation and algorithmic damping (Hilber & Hughes 1978)
        assert _period_elongation(z_sim, Om) == pytest.approx(
            _period_elongation(z_ref, Om), abs=1e-6 * (1 + Om))
        assert _algorithmic_damping(z_sim) == pytest.approx(_algorithmic_damping(z_ref), abs=1e-6)


@pytest.mark.parametrize("key", ["cdm", "cdm-rst", "newmark-explicit"])
def test_undamped_explicit_frequency_is_2_arcsin(key):
    for Om in OMEGAS:
        z = prony_principal(free_vibration(key, Om, 0.0, _nsteps(Om)))
        assert abs(np.angle(z)) == pytest.approx(2 * np.arcsin(Om / 2), rel=1e-7)
        assert abs(z) == pytest.approx(1.0, abs=1e-8)  # no numerical damping


@pytest.mark.parametrize("key", ["caam", "newmark", "chang", "cr", "kr-alpha(1)", "tustin"])
def test_undamped_caam_family_frequency_is_2_arctan(key):
    for Om in OMEGAS:
        z = prony_principal(free_vibration(key, Om, 0.0, _nsteps(Om)))
        assert abs(np.angle(z)) == pytest.approx(2 * np.arctan(Om / 2), rel=1e-7)
        assert abs(z) == pytest.approx(1.0, abs=1e-8)


def test_rk4_undamped_amplitude_decay_is_published_polynomial():
    for Om in OMEGAS:
        z = prony_principal(free_vibration("rk4", Om, 0.0, _nsteps(Om)))
        # |R(i Omega)|^2 = 1 - Omega^6/72 + Omega^8/576
        assert abs(z) ** 2 == pytest.approx(1 - Om**6 / 72 + Om**8 / 576, abs=1e-9)


@pytest.mark.parametrize("cli,par,rho_inf", [
    ("hht-alpha", {"alpha": -0.05}, 0.95 / 1.05),
    ("hht-alpha", {"alpha": -0.2}, 0.8 / 1.2),
    ("hht-alpha", {"alpha": -1 / 3}, 0.5),
    ("alpha-os", {"alpha": -0.1}, 0.9 / 1.1),
    ("alpha-os", {"alpha": -1 / 3}, 0.5),
    ("kr-alpha", {"rho_inf": 0.8}, 0.8),
    ("kr-alpha", {"rho_inf": 0.5}, 0.5),
    ("kr-alpha", {"rho_inf": 0.0}, 0.0),
])
def test_spectral_radius_at_high_frequency_is_published_value(cli, par, rho_inf):
    def oracle_radius(Om):
        if cli == "kr-alpha":
            A = _kr_alpha_amplification(Om, 0.0, par["rho_inf"])
        else:
            al = par["alpha"]
            A = _newmark_hht_amplification(Om, 0.0, (1 - al) ** 2 / 4, (1 - 2 * al) / 2, al)
        return max(abs(np.linalg.eigvals(A)))

    # the papers' equations give the published value as Omega -> infinity
    assert oracle_radius(1e8) == pytest.approx(rho_inf, abs=1e-3)
    # the implementation's transition matrix has the papers' spectral radius
    A, *_ = make_integrator(cli, 1.0, 0.0, 1.0, 300.0, **par).state_space()
    assert max(abs(np.linalg.eigvals(A))) == pytest.approx(oracle_radius(300.0), rel=1e-6,
                                                           abs=1e-9)
    # and the simulated free vibration at very large Omega decays at the published rate
    it = make_integrator(cli, 1.0, 0.0, 1.0, 1e5, **par)
    it.reset(x0=[1.0])
    x = np.array([it.step(0.0, 0.0)[0] for _ in range(400)])
    if rho_inf > 0:
        rate = (abs(x[300:400]).max() / abs(x[200:300]).max()) ** (1 / 100)
        assert rate == pytest.approx(rho_inf, abs=0.02)
    else:
        assert abs(x[50:]).max() < 1e-6


# ------------------------------------------------------------------------------- stability
def _peak(it, nsteps):
    """Largest |x| of a free vibration, stopping once it has clearly blown up."""
    peak = 0.0
    for _ in range(nsteps):
        peak = max(peak, abs(it.step(0.0, 0.0)[0]))
        if peak > 1e7:
            break
    return peak


@pytest.mark.parametrize("cli", ["cdm", "cdm-rst", "newmark-explicit"])
def test_cdm_stability_limit_is_omega_dt_2(cli):
    def peak(Om):
        it = make_integrator(cli, 1.0, 0.0, 1.0, Om)
        it.reset(x0=[1.0])
        return _peak(it, 3000)
    assert peak(1.98) < 20.0
    assert peak(2.02) > 1e6


def test_cdm_rst_damped_stability_limit_follows_its_amplification_matrix():
    """With damping the explicit velocity lowers the limit below 2 (1.81 at 5 %)."""
    zeta = 0.05
    radius = lambda Om: max(abs(np.linalg.eigvals(_cdm_rst_amplification(Om, zeta))))  # noqa: E731
    assert radius(1.79) <= 1.0 < radius(1.83)
    for Om, stable in ((1.79, True), (1.83, False)):
        it = make_integrator("cdm-rst", 1.0, 2 * zeta, 1.0, Om)
        it.reset(x0=[1.0])
        assert (_peak(it, 4000) < 20.0) == stable


def test_rk4_stability_limit_is_2_sqrt2():
    def peak(Om):
        it = make_integrator("rk4", 1.0, 0.0, 1.0, Om)
        it.reset(x0=[1.0])
        return _peak(it, 3000)
    assert peak(2.80) <= 1.0 + 1e-12
    assert peak(2.86) > 1e6


@pytest.mark.parametrize("key", ["caam", "newmark", "chang", "cr", "hht-alpha(-0.05)",
                                 "hht-alpha(-1/3)", "alpha-os(-0.1)", "kr-alpha(1)",
                                 "kr-alpha(0.5)", "tustin", "newmark(0.3025,0.6)"])
def test_unconditionally_stable_schemes_stay_bounded_at_large_omega_dt(key):
    cli, par = SCHEMES[key]
    for Om in (10.0, 1e3):
        it = make_integrator(cli, 1.0, 0.0, 1.0, Om, **par)
        it.reset(x0=[1.0])
        x = np.abs([it.step(0.0, 0.0)[0] for _ in range(2000)])
        # bounded: no growth after the start-up transient (alpha-OS's predictor target
        # carries dt^2 (1/2 - beta) a_0, large for an unresolved mode started displaced)
        assert np.isfinite(x).all()
        assert x[1000:].max() <= 1.0001 * x[:1000].max()


# ------------------------------------------------------------------------------- convergence
W, Z = 2 * np.pi, 0.05  # SDOF: 1 Hz, 5 %


def _exact_sdof(t_end, x0, v0, load_coef):
    """Exact response to p(t) = c0 + c1 t + c2 sin(3 t) (unit mass) via an augmented expm."""
    c0, c1, c2 = load_coef
    # state [x, v, q0 = 1, q1 = t, s = sin 3t, c = cos 3t]
    A = np.zeros((6, 6))
    A[0, 1] = 1.0
    A[1, :] = [-W**2, -2 * Z * W, c0, c1, c2, 0.0]
    A[3, 2] = 1.0
    A[4, 5] = 3.0
    A[5, 4] = -3.0
    z = sla.expm(A * t_end) @ np.array([x0, v0, 1.0, 0.0, 0.0, 1.0])
    return z[0]


def _simulated_sdof(key, dt, t_end, x0, v0, load_coef):
    cli, par = SCHEMES[key]
    c0, c1, c2 = load_coef
    p = lambda t: c0 + c1 * t + c2 * np.sin(3 * t)  # noqa: E731
    it = make_integrator(cli, 1.0, 2 * Z * W, W**2, dt, **par)
    it.reset(x0=[x0], v0=[v0], p0=[p(0.0)])
    n = int(round(t_end / dt))
    for k in range(n):
        x = it.step(p((k + 1) * dt), 0.0)
    return x[0]


ORDERS = {key: (4 if SCHEMES[key][0] == "rk4" else 1 if key == "newmark(0.3025,0.6)" else 2)
          for key in SCHEMES}


@pytest.mark.parametrize("key", list(SCHEMES))
def test_convergence_order_forced_sdof(key):
    """Ramp load (exactly linear within a step) plus initial conditions, error at t = 1 s."""
    cli, par = SCHEMES[key]
    assert make_integrator(cli, 1.0, 0.0, 1.0, 0.01, **par).order == ORDERS[key]
    coef, x0, v0, t_end = (2.0, 30.0, 0.0), 0.01, 0.2, 1.0
    ref = _exact_sdof(t_end, x0, v0, coef)
    dts = [1 / 100, 1 / 200, 1 / 400]
    err = [abs(_simulated_sdof(key, dt, t_end, x0, v0, coef) - ref) for dt in dts]
    orders = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    assert np.all(abs(orders - ORDERS[key]) < 0.25), (key, err, orders)


@pytest.mark.parametrize("key", list(SCHEMES))
def test_convergence_sampled_sinusoidal_load_at_least_second_order(key):
    coef, t_end = (0.0, 0.0, 40.0), 1.0
    ref = _exact_sdof(t_end, 0.0, 0.0, coef)
    err = [abs(_simulated_sdof(key, dt, t_end, 0.0, 0.0, coef) - ref)
           for dt in (1 / 200, 1 / 400)]
    expected = 1 if key == "newmark(0.3025,0.6)" else 2  # RK4 is limited by the interpolation
    assert np.log2(err[0] / err[1]) == pytest.approx(expected, abs=0.3)


# ------------------------------------------------------------------------------- MDOF vs scipy
KR = np.array([[26054883.879604, -23133938.877108, 5937035.463339],
               [-23133938.877108, 32560774.18638, -14419970.777237],
               [5937035.463339, -14419970.777237, 9267275.506224]])


def _benchmark_structure(m=1000.0, zeta=0.05):
    M = m * np.eye(3)
    w2, Phi = sla.eigh(KR, M)  # mass-normalised modes: Phi^T M Phi = I
    w = np.sqrt(w2)
    Phi_inv = Phi.T @ M
    C = Phi_inv.T @ np.diag(2 * zeta * w) @ Phi_inv
    return M, C, KR.copy(), w


def test_benchmark_structure_modes():
    *_, w = _benchmark_structure()
    assert w / (2 * np.pi) == pytest.approx([3.61, 16.00, 38.09], abs=0.01)  # Silva et al. 2020


def _ground_accel(t):
    return 2.0 * np.sin(2 * np.pi * 3.0 * t) + 1.0 * np.sin(2 * np.pi * 11.0 * t) \
        + 0.5 * np.sin(2 * np.pi * 27.0 * t)


def _mdof_error(key, rate, t_end=2.0):
    cli, par = SCHEMES[key]
    M, C, K, _ = _benchmark_structure()
    dt = 1.0 / rate
    n = int(round(t_end * rate))
    t = np.arange(n + 1) * dt
    P = -(M @ np.ones(3))[None, :] * _ground_accel(t)[:, None]
    # exact discretisation for the linearly interpolated load (first-order hold)
    Minv = np.linalg.inv(M)
    Ac = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ K, -Minv @ C]])
    Bc = np.vstack([np.zeros((3, 3)), Minv])
    Cc = np.hstack([np.eye(3), np.zeros((3, 3))])
    sysd = signal.cont2discrete((Ac, Bc, Cc, np.zeros((3, 3))), dt, method="foh")
    _, y_ref, _ = signal.dlsim(sysd[:4] + (dt,), P, t=t)
    it = make_integrator(cli, M, C, K, dt, **par)
    it.reset(p0=P[0])
    y = np.array([np.zeros(3)] + [it.step(P[k + 1], np.zeros(3)) for k in range(n)])
    return np.sqrt(np.mean((y - y_ref) ** 2)) / np.sqrt(np.mean(y_ref**2))


@pytest.mark.parametrize("key", list(SCHEMES))
def test_mdof_forced_response_vs_scipy_foh(key):
    e1, e2 = _mdof_error(key, 1024), _mdof_error(key, 2048)
    order = ORDERS[key]
    assert np.log2(e1 / e2) == pytest.approx(order, abs=0.3), (key, e1, e2)
    assert e2 < (2e-6 if order == 4 else 0.05)


def _exact_sdof_state(t_end, x0, v0, c0, c1):
    """Exact x, v, a at t_end under p = c0 + c1 t (unit mass)."""
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, :] = [-W**2, -2 * Z * W, c0, c1]
    A[3, 2] = 1.0
    x, v = (sla.expm(A * t_end) @ np.array([x0, v0, 1.0, 0.0]))[:2]
    return np.array([x, v, -W**2 * x - 2 * Z * W * v + c0 + c1 * t_end])


@pytest.mark.parametrize("key", list(SCHEMES))
def test_trial_velocity_and_acceleration_converge(key):
    """The trial v, a sent with the target (e.g. to feedforward compensators) converge:
    v at the scheme's order, a at least at first order (HHT-alpha's acceleration is first
    order, Hilber, Hughes & Taylor 1977)."""
    cli, par = SCHEMES[key]
    ref = _exact_sdof_state(1.0, 0.01, 0.2, 2.0, 30.0)
    errs = []
    for dt in (1 / 200, 1 / 400, 1 / 800):
        it = make_integrator(cli, 1.0, 2 * Z * W, W**2, dt, **par)
        it.reset(x0=[0.01], v0=[0.2], p0=[2.0])
        for k in range(int(round(1 / dt))):
            it.step(2.0 + 30.0 * (k + 1) * dt, 0.0)
        errs.append(np.abs(np.array([it.x[0], it.v[0], it.a[0]]) - ref))
    errs = np.array(errs)
    orders = np.log2(errs[:-1] / errs[1:]).min(axis=0)
    assert orders[1] > min(ORDERS[key], 2) - 0.3, orders
    assert orders[2] > 1.0 - 0.3 * (ORDERS[key] == 1), orders


@pytest.mark.parametrize("key", list(SCHEMES))
def test_convergence_order_damped_free_vibration_with_initial_acceleration(key):
    """x0, v0 != 0 with damping (a0 != 0): the start-up must not spoil the order (this is
    what exposes the half-step velocity of CR and KR-alpha)."""
    cli, par = SCHEMES[key]
    zeta, x0, v0, t_end = 0.05, 1.0, 0.5, 10.0
    wd = np.sqrt(1 - zeta**2)
    ref = np.exp(-zeta * t_end) * (x0 * np.cos(wd * t_end)
                                   + (v0 + zeta * x0) / wd * np.sin(wd * t_end))
    err = []
    for n in (800, 1600, 3200):
        it = make_integrator(cli, 1.0, 2 * zeta, 1.0, t_end / n, **par)
        it.reset(x0=[x0], v0=[v0])
        for _ in range(n):
            x = it.step(0.0, 0.0)
        err.append(abs(x[0] - ref))
    orders = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    assert np.all(abs(orders - ORDERS[key]) < 0.2), (key, err, orders)


@pytest.mark.parametrize("key", ["caam", "chang", "cr", "kr-alpha(1)", "kr-alpha(0.5)",
                                 "kr-alpha(0)", "tustin", "hht-alpha(-0.05)"])
def test_no_overshoot_of_unresolved_modes(key):
    """An initial displacement in a mode with omega dt >> 1 never exceeds its start value
    (for CR and KR-alpha this rests on rths's filtered start v_0 - gamma dt A1 a_0)."""
    cli, par = SCHEMES[key]
    for Om in (10.0, 1e3, 1e5):
        it = make_integrator(cli, 1.0, 0.0, 1.0, Om, **par)
        it.reset(x0=[1.0])
        assert max(abs(it.step(0.0, 0.0)[0]) for _ in range(300)) <= 1.0 + 1e-9
