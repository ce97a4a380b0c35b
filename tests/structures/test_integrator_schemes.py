"""Each integrator module on its own, against closed forms and scipy (not against rths).

Oracles, all written here:
- ``scipy.signal.lsim`` (matrix exponential with the input linear between samples, hence exact
  for a ramp load) for the forced, damped 2-DOF response; the published orders of accuracy
  (second order for every scheme but Newmark with gamma != 1/2, first, and RK4, fourth);
- the textbook recurrences of Chopra, *Dynamics of Structures* (2012), Table 5.3.1 (central
  difference) and Table 5.4.2 (Newmark, incremental form), coded independently;
- the amplification of RK4 on a linear ODE (the degree-4 Taylor polynomial of ``A dt``) and of
  the trapezoidal rule (``scipy.signal.cont2discrete(method="bilinear")``);
- the definition of "explicit in displacement": the target ``x_{k+1}`` does not depend on the
  load at ``t_{k+1}``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from rths.structures.integrators.base import Integrator, as_square, as_vector, check_range, predictor_acceleration
from rths.structures.integrators.explicit import CentralDifference, CentralDifferenceRST, Chang, ChenRicles, NewmarkExplicit
from rths.structures.integrators.first_order import RungeKutta4, Tustin
from rths.structures.integrators.implicit import AlphaOS, ConstantAverageAcceleration, HHTAlpha, KRAlpha, Newmark

# a 2-DOF shear frame: 1.6 Hz and 4.6 Hz, 3 % Rayleigh damping at both
M2 = np.diag([1.0, 1.5])
K2 = np.array([[400.0, -150.0], [-150.0, 150.0]]) * 2.0
_w = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(M2, K2)).real))
_a0, _a1 = 2 * 0.03 * _w[0] * _w[1] / (_w[0] + _w[1]), 2 * 0.03 / (_w[0] + _w[1])
C2 = _a0 * M2 + _a1 * K2
X0, V0 = np.array([0.01, -0.005]), np.array([0.0, 0.05])


def _load(t):
    """A ramp on both floors: linear between samples, so lsim is exact for it."""
    t = np.asarray(t, dtype=float)
    return np.stack([3.0 + 20.0 * t, -1.0 + 10.0 * t], axis=-1)


# scheme, parameters, published order (Hilber & Hughes 1978; Chang 2002; Chen & Ricles 2008;
# Kolay & Ricles 2014; Butcher 2016 for RK4)
SCHEMES = [
    (CentralDifference, {}, 2), (CentralDifferenceRST, {}, 2), (NewmarkExplicit, {}, 2),
    (Chang, {}, 2), (ChenRicles, {}, 2), (ConstantAverageAcceleration, {}, 2),
    (Newmark, {"beta": 1 / 6, "gamma": 0.5}, 2), (Newmark, {"beta": 0.3025, "gamma": 0.6}, 1),
    (HHTAlpha, {"alpha": -0.1}, 2), (AlphaOS, {"alpha": -0.1}, 2), (KRAlpha, {"rho_inf": 0.7}, 2),
    (RungeKutta4, {}, 4), (Tustin, {}, 2),
]
IDS = [f"{cls.__name__}{par or ''}" for cls, par, _ in SCHEMES]
#: explicit in displacement, from the papers (alpha-OS: the predictor is the target)
EXPLICIT = {CentralDifference, CentralDifferenceRST, NewmarkExplicit, Chang, ChenRicles, AlphaOS, KRAlpha}


def _lsim_reference(t):
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(M2, K2), -np.linalg.solve(M2, C2)]])
    B = np.vstack([np.zeros((2, 2)), np.linalg.inv(M2)])
    sys = signal.StateSpace(A, B, np.hstack([np.eye(2), np.zeros((2, 2))]), np.zeros((2, 2)))
    _, y, _ = signal.lsim(sys, _load(t), t, X0=np.concatenate([X0, V0]))
    return y


def _simulate(cls, par, dt, t_end):
    it = cls(M2, C2, K2, dt, **par)
    n = int(round(t_end / dt))
    t = np.arange(n + 1) * dt
    p = _load(t)
    it.reset(x0=X0, v0=V0, p0=p[0])
    x = np.empty((n + 1, 2))
    x[0] = X0
    for k in range(n):
        x[k + 1] = it.step(p[k + 1], np.zeros(2))
    return t, x


@pytest.mark.parametrize("cls,par,order", SCHEMES, ids=IDS)
def test_forced_damped_2dof_converges_to_lsim_at_the_published_order(cls, par, order):
    errs = []
    for dt in (1 / 200, 1 / 400, 1 / 800):
        t, x = _simulate(cls, par, dt, 1.0)
        errs.append(np.max(np.abs(x - _lsim_reference(t))))
    observed = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] < 5e-4, errs  # under 5 % of the 1 cm initial displacement at 800 Hz (first order: 1.7 %)
    np.testing.assert_allclose(observed, order, atol=0.3, err_msg=f"errors {errs}")


@pytest.mark.parametrize("cls,par,order", SCHEMES, ids=IDS)
def test_explicit_in_displacement_means_the_target_ignores_the_next_load(cls, par, order):
    it = cls(M2, C2, K2, 0.01, **par)
    T = it.transition_matrix
    ns = T.shape[1] - 4  # the inputs [p_{k+1}; r_k] are the last 2 n columns
    d_target_d_next_load = T[:2, ns:ns + 2]
    if cls in EXPLICIT:
        assert it.explicit
        np.testing.assert_array_equal(d_target_d_next_load, 0.0)
    else:
        assert not it.explicit
        assert np.abs(d_target_d_next_load).max() > 1e-8


# ------------------------------------------------------------------ textbook recurrences
def _chopra_cdm(m, c, k, dt, u0, v0, p):
    """Chopra (2012) Table 5.3.1."""
    a0 = (p[0] - c * v0 - k * u0) / m
    u_prev = u0 - dt * v0 + dt**2 / 2 * a0
    kh, a, b = m / dt**2 + c / (2 * dt), m / dt**2 - c / (2 * dt), k - 2 * m / dt**2
    u = [u0]
    for i in range(len(p) - 1):
        u_next = (p[i] - a * u_prev - b * u[i]) / kh
        u_prev = u[i]
        u.append(u_next)
    return np.array(u)


def _chopra_newmark(m, c, k, dt, u0, v0, p, beta, gamma):
    """Chopra (2012) Table 5.4.2 (incremental form, linear system)."""
    u, v, acc = u0, v0, (p[0] - c * v0 - k * u0) / m
    a1 = m / (beta * dt) + gamma / beta * c
    b1 = m / (2 * beta) + dt * (gamma / (2 * beta) - 1) * c
    kh = k + gamma / (beta * dt) * c + m / (beta * dt**2)
    out = [u]
    for i in range(len(p) - 1):
        dp = p[i + 1] - p[i] + a1 * v + b1 * acc
        du = dp / kh
        dv = gamma / (beta * dt) * du - gamma / beta * v + dt * (1 - gamma / (2 * beta)) * acc
        da = du / (beta * dt**2) - v / (beta * dt) - acc / (2 * beta)
        u, v, acc = u + du, v + dv, acc + da
        out.append(u)
    return np.array(out)


SDOF = {"m": 2.0, "c": 0.8, "k": 300.0, "dt": 0.02, "u0": 0.03, "v0": -0.1}
P_SDOF = 5.0 * np.sin(7.0 * np.arange(200) * SDOF["dt"])


def _run_sdof(it, p):
    it.reset(x0=[SDOF["u0"]], v0=[SDOF["v0"]], p0=[p[0]])
    return np.array([SDOF["u0"]] + [it.step([q], [0.0])[0] for q in p[1:]])


def test_central_difference_is_chopras_table_5_3_1():
    it = CentralDifference(SDOF["m"], SDOF["c"], SDOF["k"], SDOF["dt"])
    np.testing.assert_allclose(_run_sdof(it, P_SDOF), _chopra_cdm(**SDOF, p=P_SDOF), rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("beta,gamma", [(0.25, 0.5), (1 / 6, 0.5), (0.3025, 0.6)])
def test_newmark_is_chopras_table_5_4_2(beta, gamma):
    it = Newmark(SDOF["m"], SDOF["c"], SDOF["k"], SDOF["dt"], beta=beta, gamma=gamma)
    ref = _chopra_newmark(**SDOF, p=P_SDOF, beta=beta, gamma=gamma)
    np.testing.assert_allclose(_run_sdof(it, P_SDOF), ref, rtol=1e-10, atol=1e-13)


def test_hht_with_alpha_zero_is_the_average_acceleration_method():
    hht = HHTAlpha(SDOF["m"], SDOF["c"], SDOF["k"], SDOF["dt"], alpha=0.0)
    ref = _chopra_newmark(**SDOF, p=P_SDOF, beta=0.25, gamma=0.5)
    np.testing.assert_allclose(_run_sdof(hht, P_SDOF), ref, rtol=1e-10, atol=1e-13)


# ------------------------------------------------------------------ first-order schemes
def _first_order_matrix():
    return np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(M2, K2), -np.linalg.solve(M2, C2)]])


def test_rk4_free_step_is_the_degree4_taylor_polynomial():
    dt = 0.01
    Ad = _first_order_matrix() * dt
    R = sum(np.linalg.matrix_power(Ad, j) / math.factorial(j) for j in range(5))
    it = RungeKutta4(M2, C2, K2, dt)
    it.reset(x0=X0, v0=V0)
    it.step(np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(np.concatenate([it.x, it.v]), R @ np.concatenate([X0, V0]), rtol=1e-12)


def test_tustin_free_step_is_scipys_bilinear_discretisation():
    dt = 0.01
    A = _first_order_matrix()
    Ad, *_ = signal.cont2discrete((A, np.zeros((4, 1)), np.eye(4), np.zeros((4, 1))), dt, method="bilinear")
    it = Tustin(M2, C2, K2, dt)
    it.reset(x0=X0, v0=V0)
    for _ in range(3):
        it.step(np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(np.concatenate([it.x, it.v]),
                               np.linalg.matrix_power(Ad, 3) @ np.concatenate([X0, V0]), rtol=1e-11)


# ------------------------------------------------------------------ the base class
class _SymplecticEuler(Integrator):
    """A scheme written only for this test: v1 = v + dt a, x1 = x + dt v1."""

    name = "test-symplectic-euler"
    explicit = True
    order = 1
    reference = "test"
    stability = "omega dt <= 2"
    numerical_damping = "none"

    def _advance(self, x, v, a, p, extra, p_next, r, first):
        a_k = self._Minv @ (p - self.C @ v - self.K @ x - r)
        v1 = v + self.dt * a_k
        x1 = x + self.dt * v1
        return x1, v1, self._trial_accel(x1, v1, p_next, x, r), []


def test_base_builds_the_transition_matrix_of_the_written_recurrence():
    m, c, k, dt = 2.0, 0.4, 50.0, 0.05
    it = _SymplecticEuler(m, c, k, dt)
    T = it.transition_matrix  # columns [x, v, a, p, p_next, r]
    # x1 = x + dt v + dt^2 (p - c v - k x - r)/m, by hand
    np.testing.assert_allclose(T[0], [1 - dt**2 * k / m, dt - dt**2 * c / m, 0.0, dt**2 / m, 0.0, -dt**2 / m])
    np.testing.assert_allclose(T[3], [0, 0, 0, 0, 1, 0])  # the load block carries p_next
    A, B, Cx, D = it.state_space()
    np.testing.assert_array_equal(np.hstack([A, B]), T)
    np.testing.assert_array_equal(np.hstack([Cx, D]), T[:1])
    # reset closes equilibrium at t_0
    it.reset(x0=[0.1], v0=[0.2], p0=[3.0], r0=[0.5])
    assert it.a[0] == pytest.approx((3.0 - 0.4 * 0.2 - 50.0 * 0.1 - 0.5) / 2.0)
    assert (it.k, it.t) == (0, 0.0)
    it.step([3.0], [0.5])
    assert it.x[0] == pytest.approx(0.1 + dt * (0.2 + dt * (3.0 - 0.08 - 5.0 - 0.5) / 2.0))
    assert it.t == pytest.approx(dt)
    # the class gained a Notes section from its properties
    assert "Notes" in _SymplecticEuler.__doc__ and "order 1" in _SymplecticEuler.__doc__


def test_predictor_acceleration_solves_equilibrium_with_the_predicted_force():
    it = Newmark(M2, C2, K2, 0.01, K_exp=np.eye(2) * 30.0)
    gamma, dt = 0.5, 0.01
    Gc = np.linalg.inv(M2 + gamma * dt * C2)
    rng = np.random.default_rng(3)
    x1, vt1, p1, x, r = rng.normal(size=(5, 2))
    a = predictor_acceleration(it, Gc, x1, vt1, p1, x, r)
    residual = M2 @ a + C2 @ (vt1 + gamma * dt * a) + K2 @ x1 + r + 30.0 * (x1 - x) - p1
    np.testing.assert_allclose(residual, 0.0, atol=1e-12)


def test_base_input_checks_name_the_field():
    np.testing.assert_array_equal(as_square(3.0, "M"), [[3.0]])
    np.testing.assert_array_equal(as_vector(None, "x0", 3), np.zeros(3))
    np.testing.assert_array_equal(as_vector(2.0, "x0", 1), [2.0])
    assert check_range("alpha", -0.1, -1 / 3, 0.0) == -0.1
    with pytest.raises(ValueError, match=r"K must be 2 x 2 like M"):
        as_square(np.eye(3), "K", 2)
    with pytest.raises(ValueError, match=r"C must be a square"):
        as_square(np.ones((2, 3)), "C")
    with pytest.raises(ValueError, match=r"M contains NaN"):
        as_square([[np.nan]], "M")
    with pytest.raises(ValueError, match=r"M must be a numeric matrix"):
        as_square("heavy", "M")
    with pytest.raises(ValueError, match=r"v0 must have 2 entries"):
        as_vector([1.0, 2.0, 3.0], "v0", 2)
    with pytest.raises(ValueError, match=r"x0 contains NaN or inf"):
        as_vector([np.inf], "x0", 1)
    with pytest.raises(ValueError, match=r"alpha must lie in \[-0.333333, 0\]"):
        check_range("alpha", 0.2, -1 / 3, 0.0)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) gamma .* valid: alpha"):
        HHTAlpha(1.0, 0.0, 1.0, 0.01, gamma=0.5)
    with pytest.raises(ValueError, match=r"M must be nonsingular"):
        CentralDifference(np.diag([1.0, 0.0]), np.zeros((2, 2)), np.eye(2), 0.01)
