"""Linear MDOF models: checked against closed forms (Chopra 2012, ch. 10-11)."""

import dataclasses

import numpy as np
import pytest

from rths.structures.models import LinearStructure, modal_damping, rayleigh_damping, shear_building, shear_building_stiffness


def test_sdof_frequency_and_mass_normalised_mode():
    s = LinearStructure([[4.0]], [[0.0]], [[400.0]])
    f, phi = s.modes()
    assert s.ndof == 1
    assert f[0] == pytest.approx(10.0 / (2 * np.pi), rel=1e-14)
    assert phi[0, 0] == pytest.approx(0.5, rel=1e-14)  # phi^2 m = 1


def test_two_storey_shear_building_closed_form():
    # Equal floor masses m and storey stiffnesses k: w^2 = (3 -+ sqrt 5)/2 k/m (Chopra ex. 10.4).
    m, k = 2.0e3, 3.0e6
    s = shear_building([m, m], [k, k])
    np.testing.assert_allclose(s.K, [[2 * k, -k], [-k, k]])
    f, phi = s.modes()
    w_exact = np.sqrt(np.array([(3 - 5 ** 0.5) / 2, (3 + 5 ** 0.5) / 2]) * k / m)
    np.testing.assert_allclose(2 * np.pi * f, w_exact, rtol=1e-12)
    np.testing.assert_allclose(phi.T @ s.M @ phi, np.eye(2), atol=1e-12)
    # First mode shape ratio x2/x1 = (1 + sqrt 5)/2 (golden ratio).
    assert phi[1, 0] / phi[0, 0] == pytest.approx((1 + 5 ** 0.5) / 2, rel=1e-12)


def test_shear_building_stiffness_floor1_at_ground_storey():
    K = shear_building_stiffness([5.0, 3.0, 2.0])
    np.testing.assert_array_equal(K, [[8, -3, 0], [-3, 5, -2], [0, -2, 2]])


def test_modal_damping_per_mode_is_diagonal_in_modal_coordinates():
    M = np.diag([1000.0, 1200.0, 800.0])
    K = shear_building_stiffness([3e7, 2e7, 1e7])
    zeta = [0.02, 0.05, 0.10]
    C = modal_damping(M, K, zeta)
    s = LinearStructure(M, C, K)
    f, phi = s.modes()
    w = 2 * np.pi * f
    np.testing.assert_allclose(phi.T @ C @ phi, np.diag(2 * np.array(zeta) * w),
                               atol=1e-9 * np.max(np.abs(C)))
    np.testing.assert_allclose(s.modal_damping_ratios(), zeta, rtol=1e-10)


def test_modal_damping_scalar_and_formula_with_unnormalised_modes():
    # C = Phi^-T diag(2 zeta w_i m_i) Phi^-1 with arbitrary (unit-norm) mode scaling.
    M = np.diag([2.0, 1.0])
    K = np.array([[3.0, -1.0], [-1.0, 1.0]]) * 100
    w2, V = np.linalg.eig(np.linalg.solve(M, K))
    V = V / np.linalg.norm(V, axis=0)
    mi = np.diag(V.T @ M @ V)
    C_ref = np.linalg.inv(V).T @ np.diag(2 * 0.05 * np.sqrt(w2) * mi) @ np.linalg.inv(V)
    np.testing.assert_allclose(modal_damping(M, K, 0.05), C_ref, rtol=1e-10)


def test_rayleigh_damping_matches_two_frequencies_and_closed_form_elsewhere():
    M = np.diag([1000.0, 1000.0, 1000.0])
    K = shear_building_stiffness([3e7, 3e7, 3e7])
    zeta = 0.05
    s0 = LinearStructure(M, np.zeros((3, 3)), K)
    w = 2 * np.pi * s0.modes()[0]
    C = rayleigh_damping(M, K, zeta, modes=(0, 2))
    z = s0.with_damping(C).modal_damping_ratios()
    # a0 = 2 zeta wi wj / (wi + wj), a1 = 2 zeta / (wi + wj)  (Chopra eq. 11.4.10)
    a0 = 2 * zeta * w[0] * w[2] / (w[0] + w[2])
    a1 = 2 * zeta / (w[0] + w[2])
    np.testing.assert_allclose(C, a0 * M + a1 * K, rtol=1e-12)
    np.testing.assert_allclose(z, [zeta, a0 / (2 * w[1]) + a1 * w[1] / 2, zeta], rtol=1e-10)
    C2 = rayleigh_damping(M, K, zeta, freqs_hz=w[[0, 2]] / (2 * np.pi))
    np.testing.assert_allclose(C2, C, rtol=1e-10)


def test_rayleigh_sdof_single_frequency():
    C = rayleigh_damping([[2.0]], [[200.0]], 0.1)
    assert C[0, 0] == pytest.approx(2 * 0.1 * 10.0 * 2.0)


def test_state_space_eigenvalues_are_damped_poles():
    m, k, zeta = 3.0, 300.0, 0.1
    w = np.sqrt(k / m)
    s = LinearStructure([[m]], [[2 * zeta * w * m]], [[k]])
    A, B = s.state_space()
    lam = np.sort_complex(np.linalg.eigvals(A))
    wd = w * np.sqrt(1 - zeta ** 2)
    np.testing.assert_allclose(lam, [-zeta * w - 1j * wd, -zeta * w + 1j * wd], rtol=1e-12)
    np.testing.assert_allclose(B, [[0.0], [1 / m]])
    # Static gain of x for a unit load is 1/k: -C_x A^-1 B.
    assert (-np.linalg.solve(A, B))[0, 0] == pytest.approx(1 / k, rel=1e-12)


def test_state_space_input_matrix():
    s = shear_building([1.0, 2.0], [10.0, 10.0])
    A, B = s.state_space(np.array([1.0, 1.0]))
    assert A.shape == (4, 4) and B.shape == (4, 1)
    np.testing.assert_allclose(B[2:, 0], [1.0, 0.5])
    with pytest.raises(ValueError, match="Bp must have 2 rows"):
        s.state_space(np.ones((3, 1)))


def test_frozen_and_read_only():
    s = LinearStructure(np.eye(2), np.zeros((2, 2)), np.eye(2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.M = np.eye(2)
    with pytest.raises(ValueError):
        s.K[0, 0] = 5.0


@pytest.mark.parametrize("M, C, K, match", [
    (np.ones((2, 3)), np.zeros((2, 2)), np.eye(2), "M must be a square"),
    (np.eye(2), np.zeros((3, 3)), np.eye(2), "C must be 2x2"),
    (np.eye(2), np.zeros((2, 2)), [[1.0, 2.0], [0.0, 1.0]], "K must be symmetric"),
    (np.diag([1.0, 0.0]), np.zeros((2, 2)), np.eye(2), r"M must be positive definite.*\[1\]"),
    (np.eye(2), np.zeros((2, 2)), [[np.nan, 0], [0, 1]], "K contains NaN"),
])
def test_validation_errors_name_the_field(M, C, K, match):
    with pytest.raises(ValueError, match=match):
        LinearStructure(M, C, K)


def test_massless_allowed_only_on_request():
    s = LinearStructure(np.diag([1.0, 0.0]), np.zeros((2, 2)), np.eye(2), allow_massless=True)
    with pytest.raises(ValueError, match="massless"):
        s.modes()
    with pytest.raises(ValueError, match="semi-definite"):
        LinearStructure(np.diag([1.0, -1.0]), np.zeros((2, 2)), np.eye(2), allow_massless=True)


def test_damping_argument_errors():
    with pytest.raises(ValueError, match="zeta must be a scalar or one value per mode"):
        modal_damping(np.eye(3), np.eye(3), [0.1, 0.2])
    with pytest.raises(ValueError, match="masses must be positive"):
        shear_building([1.0, -1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="stiffnesses must have one value per storey"):
        shear_building([1.0, 1.0], [1.0])
    with pytest.raises(ValueError, match="kind must be"):
        shear_building([1.0], [1.0], damping=0.05, kind="viscous")
    with pytest.raises(ValueError, match="modes must be two mode indices"):
        rayleigh_damping(np.eye(2), np.eye(2), 0.05, modes=(0, 5))


def test_sum_and_difference():
    a = shear_building([2.0, 2.0], [10.0, 10.0])
    b = LinearStructure(np.diag([1.0, 0.0]), np.zeros((2, 2)), np.diag([1.0, 0.0]),
                        allow_massless=True)
    d = a - b
    np.testing.assert_allclose(d.M, np.diag([1.0, 2.0]))
    np.testing.assert_allclose((d + b).K, a.K)


def test_value_equality_and_hash():
    a = shear_building([1.0, 2.0], [3.0, 4.0])
    b = shear_building([1.0, 2.0], [3.0, 4.0])
    c = shear_building([1.0, 2.0], [3.0, 5.0])
    assert a == b and hash(a) == hash(b) and a != c
