"""stability_limit: the largest stable step of a scheme for a structure, against closed forms.

Oracles: the undamped closed forms (CDM and Newmark explicit ``omega_max dt = 2``, RK4
``2 sqrt(2)``, Newmark ``1/sqrt(gamma/2 - beta)``; Hilber & Hughes 1978, Newmark 1959) with
``omega_max`` from scipy's generalized eigensolver, and simulated free vibration of the whole
structure just inside and just outside the limit.
"""

import numpy as np
import pytest
from scipy.linalg import eigh

from rths.structures.integrators import INTEGRATORS, check_stability, make_integrator, stability_limit

M = np.diag([1000.0, 1000.0, 1000.0])
K = np.array([[2.6054883879604e7, -2.3133938877108e7, 5.937035463339e6],
              [-2.3133938877108e7, 3.256077418638e7, -1.4419970777237e7],
              [5.937035463339e6, -1.4419970777237e7, 9.267275506224e6]])
W_MAX = float(np.sqrt(eigh(K, M, eigvals_only=True).max()))


@pytest.mark.parametrize("name, params, omega_dt", [
    ("cdm", {}, 2.0),
    ("newmark-explicit", {}, 2.0),
    ("cdm-rst", {}, 2.0),
    ("rk4", {}, 2 * np.sqrt(2)),
    ("newmark", {"beta": 0.0, "gamma": 0.6}, 1 / np.sqrt(0.3)),
    ("newmark", {"beta": 0.1, "gamma": 0.5}, 1 / np.sqrt(0.15)),
])
def test_undamped_limit_is_the_closed_form(name, params, omega_dt):
    assert stability_limit(name, M, np.zeros((3, 3)), K, **params) == pytest.approx(omega_dt / W_MAX, rel=1e-7)


@pytest.mark.parametrize("name", ["caam", "newmark", "hht-alpha", "tustin", "chang", "cr", "kr-alpha",
                                  "alpha-os"])
def test_unconditionally_stable_schemes_have_no_limit(name):
    C = 2e-3 * K  # stiffness-proportional damping
    assert stability_limit(name, M, C, K) == float("inf")


def _grows(name, C, dt, steps=3000):
    it = make_integrator(name, M, C, K, dt)
    phi = eigh(K, M)[1][:, -1]  # start in the highest mode
    it.reset(x0=phi)
    peak = 0.0
    for _ in range(steps):
        peak = max(peak, float(np.max(np.abs(it.step(np.zeros(3), np.zeros(3))))))
        if peak > 1e6:
            return True
    return peak > 10 * np.max(np.abs(phi))


@pytest.mark.parametrize("name", ["cdm", "cdm-rst", "rk4"])
def test_simulated_free_vibration_turns_unstable_at_the_limit(name):
    C = 2e-4 * K + 0.5 * M  # Rayleigh damping: the explicit-velocity CDM-RST limit drops below 2
    dt = stability_limit(name, M, C, K)
    assert np.isfinite(dt)
    assert not _grows(name, C, 0.98 * dt)
    assert _grows(name, C, 1.03 * dt)


def test_check_stability_refuses_before_running():
    limit = stability_limit("cdm", M, np.zeros((3, 3)), K)
    assert check_stability("cdm", M, np.zeros((3, 3)), K, 0.9 * limit) == limit
    with pytest.raises(ValueError, match=r"'cdm' is unstable at dt = .*highest mode 38\.\d+ Hz.*needs dt <= .*"
                                         r"rate of at least .* Hz"):
        check_stability("cdm", M, np.zeros((3, 3)), K, 1 / 100.0)
    assert check_stability("caam", M, np.zeros((3, 3)), K, 1.0) == float("inf")


def test_every_registered_scheme_has_a_limit_or_none():
    C = 2e-3 * K
    for name in INTEGRATORS:
        dt = stability_limit(name, M, C, K)
        assert dt > 0 and (np.isinf(dt) or W_MAX * dt < 10)
