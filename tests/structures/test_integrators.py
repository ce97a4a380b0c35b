"""Interface, bad input and the measured-force path of rths.structures.integrators."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg as sla

from rths.structures.integrators import INTEGRATORS, Integrator, make_integrator

NAMES = ["cdm", "cdm-rst", "newmark-explicit", "caam", "newmark", "chang", "cr", "hht-alpha",
         "alpha-os", "kr-alpha", "rk4", "tustin"]
EXPLICIT = {"cdm", "cdm-rst", "newmark-explicit", "chang", "cr", "alpha-os", "kr-alpha"}

KR = np.array([[26054883.879604, -23133938.877108, 5937035.463339],
               [-23133938.877108, 32560774.18638, -14419970.777237],
               [5937035.463339, -14419970.777237, 9267275.506224]])


def _structure(m=1000.0, zeta=0.05):
    M = m * np.eye(3)
    w2, Phi = sla.eigh(KR, M)
    Pinv = Phi.T @ M
    return M, Pinv.T @ np.diag(2 * zeta * np.sqrt(w2)) @ Pinv, KR.copy()


# ------------------------------------------------------------------------------- registry
def test_registry_has_exactly_the_cli_names():
    assert list(INTEGRATORS) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_class_documents_its_properties(name):
    cls = INTEGRATORS[name]
    assert issubclass(cls, Integrator) and cls.name == name
    assert isinstance(cls.explicit, bool) and cls.explicit == (name in EXPLICIT)
    assert cls.order in (2, 4)
    for field in ("reference", "stability", "numerical_damping"):
        assert isinstance(getattr(cls, field), str) and len(getattr(cls, field)) > 10
    assert cls.__doc__ and "References" in cls.__doc__


def test_unknown_name_lists_valid_names():
    with pytest.raises(ValueError, match="unknown integrator 'foo'.*cdm-rst.*tustin"):
        make_integrator("foo", 1.0, 0.0, 1.0, 0.01)


# ------------------------------------------------------------------------------- interface
@pytest.mark.parametrize("name", NAMES)
def test_step_interface(name):
    M, C, K = _structure()
    it = make_integrator(name, M, C, K, 1 / 4096)
    p0, x0, v0 = np.array([1.0, -2.0, 3.0]), np.array([1e-3, 0, 0]), np.array([0, 1e-2, 0])
    it.reset(x0=x0, v0=v0, p0=p0)
    # a0 from equilibrium
    assert it.a == pytest.approx(np.linalg.solve(M, p0 - C @ v0 - K @ x0), rel=1e-12)
    assert it.k == 0 and it.t == 0.0
    x1 = it.step(p0, K[:, :1].ravel() * 0.0)
    assert x1.shape == (3,) and it.x.shape == it.v.shape == it.a.shape == (3,)
    assert it.k == 1 and it.t == pytest.approx(1 / 4096)
    kept = x1.copy()
    it.step(p0, np.zeros(3))
    assert np.array_equal(x1, kept)  # returned targets are fresh arrays
    it.reset()
    assert np.all(it.x == 0) and it.k == 0


def test_scalar_sdof():
    it = make_integrator("caam", 2.0, 0.1, 50.0, 0.01)
    it.reset(x0=0.1)
    x = it.step(0.0, 0.0)
    assert x.shape == (1,) and it.ndof == 1


@pytest.mark.parametrize("name", NAMES)
def test_state_space_reproduces_step_with_python_control(name):
    """control.forced_response of state_space() = the step loop, from rest."""
    M, C, K = _structure()
    dt = 1 / 1024
    it = make_integrator(name, M, C, K, dt, K_exp=np.diag([1.19e6, 0, 0]))
    rng = np.random.default_rng(3)
    n = 200
    P = rng.normal(size=(n, 3)) * 1e3
    R = rng.normal(size=(n, 3)) * 1e2
    R[0] = 0.0  # at rest
    it.reset()
    y = np.array([it.step(P[k], R[k]) for k in range(n)])
    A, B, Cm, D = it.state_space()
    sys = control.ss(A, B, Cm, D, dt)
    resp = control.forced_response(sys, T=np.arange(n) * dt, U=np.hstack([P, R]).T)
    assert resp.outputs.T == pytest.approx(y, rel=1e-9, abs=1e-12 * np.abs(y).max())


# ------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs,field", [
    ({"C": np.zeros((2, 2))}, "C"),
    ({"K": np.zeros((3, 2))}, "K"),
    ({"M": np.zeros((3, 3))}, "M"),
    ({"M": [[1.0, np.nan, 0], [0, 1, 0], [0, 0, 1]]}, "M"),
    ({"dt": 0.0}, "dt"),
    ({"dt": -1e-3}, "dt"),
    ({"dt": float("nan")}, "dt"),
    ({"dt": "fast"}, "dt"),
    ({"K_exp": np.zeros((2, 2))}, "K_exp"),
])
def test_bad_matrices_and_dt(kwargs, field):
    args = {"M": np.eye(3), "C": np.zeros((3, 3)), "K": np.eye(3), "dt": 0.01}
    args.update(kwargs)
    with pytest.raises(ValueError, match=field):
        make_integrator("cdm", args.pop("M"), args.pop("C"), args.pop("K"), args.pop("dt"),
                        **args)


@pytest.mark.parametrize("name,params,field", [
    ("hht-alpha", {"alpha": 0.1}, "alpha"),
    ("hht-alpha", {"alpha": -0.5}, "alpha"),
    ("alpha-os", {"alpha": -0.34}, "alpha"),
    ("kr-alpha", {"rho_inf": 1.5}, "rho_inf"),
    ("kr-alpha", {"rho_inf": -0.1}, "rho_inf"),
    ("newmark", {"gamma": 0.4}, "gamma"),
    ("newmark", {"beta": -0.1}, "beta"),
    ("newmark", {"beta": "x"}, "beta"),
    ("cdm", {"alpha": -0.1}, "alpha"),
    ("hht-alpha", {"rho_inf": 0.5}, "rho_inf.*valid: alpha"),
])
def test_bad_scheme_parameters(name, params, field):
    with pytest.raises(ValueError, match=field):
        make_integrator(name, 1.0, 0.0, 1.0, 0.01, **params)


def test_bad_reset_and_step_shapes():
    it = make_integrator("cr", np.eye(3), np.zeros((3, 3)), np.eye(3), 0.01)
    with pytest.raises(ValueError, match="x0"):
        it.reset(x0=[1.0, 2.0])
    with pytest.raises(ValueError, match="r0"):
        it.reset(r0=np.zeros(4))
    with pytest.raises(ValueError, match="p_next"):
        it.step(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="r "):
        it.step(np.zeros(3), np.zeros(5))
    with pytest.raises(ValueError, match="p_next"):
        it.step("load", np.zeros(3))
    with pytest.raises(ValueError, match="v0"):
        it.reset(v0="fast")


def test_newmark_parameters_set_properties():
    nm = make_integrator("newmark", 1.0, 0.0, 1.0, 0.01, beta=0.0, gamma=0.5)
    assert nm.explicit is True and nm.order == 2
    nm = make_integrator("newmark", 1.0, 0.0, 1.0, 0.01, beta=0.3025, gamma=0.6)
    assert nm.explicit is False and nm.order == 1


# ------------------------------------------------------------------------------- measured force
WN, ZETA, KE_RATIO = 2 * np.pi * 2.0, 0.03, 0.4


def _split_run(name, dt, split, K_exp_exact, t_end=2.0):
    """SDOF x'' + 2 zeta w x' + w^2 x = p(t); with split, k_e x is fed back as measured r."""
    k = WN**2
    k_e = KE_RATIO * k if split else 0.0
    K_exp = k_e if K_exp_exact else 0.0
    it = make_integrator(name, 1.0, 2 * ZETA * WN, k - k_e, dt, K_exp=K_exp)
    p = lambda t: 50.0 * np.sin(2 * np.pi * 1.3 * t)  # noqa: E731
    x0 = 0.01
    it.reset(x0=[x0], p0=[p(0.0)], r0=[k_e * x0])
    target = np.array([x0])
    out = []
    for j in range(int(round(t_end / dt))):
        target = it.step(p((j + 1) * dt), k_e * target)  # measured at the last target
        out.append(target[0])
    return np.array(out)


@pytest.mark.parametrize("name", NAMES)
def test_split_with_exact_stiffness_estimate_equals_combined(name):
    """r = k_e x measured and K_exp = k_e: identical to the scheme on the combined K."""
    combined = _split_run(name, 1 / 512, split=False, K_exp_exact=False)
    split = _split_run(name, 1 / 512, split=True, K_exp_exact=True)
    assert split == pytest.approx(combined, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("name", ["cdm", "cdm-rst", "newmark-explicit"])
def test_explicit_split_without_estimate_equals_combined(name):
    """Explicit in displacement and no K in their parameters: the measured force is exact."""
    combined = _split_run(name, 1 / 512, split=False, K_exp_exact=False)
    split = _split_run(name, 1 / 512, split=True, K_exp_exact=False)
    assert split == pytest.approx(combined, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_split_without_estimate_converges_to_combined(name):
    """K_exp = 0 (lagged force for implicit schemes): the split converges as dt -> 0."""
    errs = []
    for rate in (1024, 2048):
        dt = 1 / rate
        combined = _split_run(name, dt, split=False, K_exp_exact=False)
        split = _split_run(name, dt, split=True, K_exp_exact=False)
        errs.append(np.abs(split - combined).max() / np.abs(combined).max())
    assert errs[0] < 0.05
    assert errs[1] < 0.7 * errs[0] or errs[1] < 1e-9, errs
