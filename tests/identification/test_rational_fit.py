"""Vector fitting, its realisation and balanced truncation against known rational systems.

References computed here: a 2-output, 1-input modal system (python-control) whose poles and
residues are known by construction; closed-form Gramians of a diagonal system with real poles
(Cauchy matrices ``-b_i b_j / (a_i + a_j)``), hence its Hankel singular values; Glover's (1984)
bound on the error of a truncation; python-control's frequency response.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from rths.identification.rational_fit import balanced_truncation, pole_residue_realisation, ss_response, vector_fit

#: two modes (4 Hz, 2 %; 23 Hz, 5 %) and a real pole at -30 rad/s, common to both outputs
POLES = np.array([-30.0 + 0j,
                  -0.02 * 2 * np.pi * 4 + 1j * 2 * np.pi * 4 * np.sqrt(1 - 0.02**2),
                  -0.05 * 2 * np.pi * 23 + 1j * 2 * np.pi * 23 * np.sqrt(1 - 0.05**2)])
RESIDUES = np.array([[[40.0], [-15.0]],
                     [[3.0 - 20.0j], [8.0 + 5.0j]],
                     [[-50.0 + 90.0j], [30.0 - 10.0j]]], dtype=complex)  # (pole, output, input)


def _known_system():
    """The transfer matrix sum R/(s - a) + conj, as python-control transfer functions."""
    s = control.tf("s")
    rows = []
    for out in range(2):
        g = 0 * s
        for a, r in zip(POLES, RESIDUES[:, out, 0]):
            if a.imag == 0:
                g = g + r.real / (s - a.real)
            else:  # R/(s-a) + R*/(s-a*) = (2 Re R s - 2 Re(R a*)) / (s^2 - 2 Re a s + |a|^2)
                g = g + (2 * r.real * s - 2 * (r * np.conj(a)).real) / (s**2 - 2 * a.real * s + abs(a) ** 2)
        rows.append(g)
    return rows


def _sampled(f):
    rows = _known_system()
    return np.stack([[[complex(g(2j * np.pi * fk))] for g in rows] for fk in f])


def test_vector_fit_recovers_known_poles_and_residues():
    f = np.linspace(0.5, 60.0, 300)
    poles, residues = vector_fit(f, _sampled(f), n_poles=5, iterations=10)
    assert poles.shape == (3,)
    order = np.argsort(poles.imag)
    np.testing.assert_allclose(poles[order], POLES, rtol=1e-7)
    np.testing.assert_allclose(residues[order], RESIDUES, rtol=1e-6)


def test_realised_fit_reproduces_python_controls_frequency_response():
    f = np.linspace(0.5, 60.0, 200)
    poles, residues = vector_fit(f, _sampled(f), n_poles=5, iterations=10)
    A, B, C, D = pole_residue_realisation(poles, residues)
    assert A.shape == (5, 5) and np.all(np.linalg.eigvals(A).real < 0)
    f_check = np.array([0.1, 3.9, 11.0, 23.0, 80.0])  # in and beyond the fitted band
    got = ss_response(A, B, C, D, 2j * np.pi * f_check)
    np.testing.assert_allclose(got, _sampled(f_check), rtol=1e-6)


def test_ss_response_is_python_controls_evaluation():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(6, 6)) - 6 * np.eye(6)
    B, C, D = rng.normal(size=(6, 3)), rng.normal(size=(2, 6)), rng.normal(size=(2, 3))
    sys = control.ss(A, B, C, D)
    s = 1j * np.array([0.3, 2.0, 17.0])
    np.testing.assert_allclose(ss_response(A, B, C, D, s), np.stack([sys(sk) for sk in s]), rtol=1e-9, atol=1e-12)


def _diagonal_real_system():
    a = np.array([-1.0, -3.0, -20.0, -70.0])
    b = np.array([1.0, 2.0, 0.5, 3.0])
    c = np.array([2.0, -1.0, 4.0, 0.3])
    return a, b, c


def test_hankel_singular_values_are_those_of_the_closed_form_gramians():
    a, b, c = _diagonal_real_system()
    wc = -np.outer(b, b) / np.add.outer(a, a)
    wo = -np.outer(c, c) / np.add.outer(a, a)
    expected = np.sort(np.sqrt(np.linalg.eigvals(wc @ wo).real))[::-1]
    *_, hsv = balanced_truncation(np.diag(a), b[:, None], c[None, :], order=4)
    np.testing.assert_allclose(hsv, expected, rtol=1e-9)
    # first order: h = |b c| / (2 |a|)
    *_, h1 = balanced_truncation([[-5.0]], [[2.0]], [[3.0]])
    assert h1[0] == pytest.approx(6.0 / 10.0)


def test_truncation_error_is_within_glovers_bound_and_a_duplicate_state_is_dropped():
    a, b, c = _diagonal_real_system()
    A, B, C = np.diag(a), b[:, None], c[None, :]
    Ar, Br, Cr, Dr, hsv = balanced_truncation(A, B, C, order=2)
    s = 1j * np.logspace(-2, 3, 400)
    err = np.abs(ss_response(Ar, Br, Cr, Dr, s) - ss_response(A, B, C, np.zeros((1, 1)), s)).max()
    assert err <= 2 * hsv[2:].sum() * (1 + 1e-9)
    assert err > 0.1 * hsv[2]  # the bound is not vacuous: a truncation does cost
    # a non-minimal realisation (a pole duplicated with split residue) reduces to the minimal order
    A2 = np.diag([-2.0, -2.0, -9.0])
    B2, C2 = np.array([[1.0], [1.0], [1.0]]), np.array([[0.5, 1.5, 1.0]])
    Ar2, *_ = balanced_truncation(A2, B2, C2, rtol=1e-6)
    assert Ar2.shape == (2, 2)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(Ar2).real), [-9.0, -2.0], rtol=1e-6)


def test_bad_input_is_named():
    f = np.linspace(1, 10, 5)
    with pytest.raises(ValueError, match="response must be"):
        vector_fit(f, np.ones((5, 2)))
    with pytest.raises(ValueError, match="n_poles must be an integer >= 2"):
        vector_fit(f, np.ones((5, 1, 1)), n_poles=1)
    with pytest.raises(ValueError, match="fewer data than unknowns"):
        vector_fit(f, np.ones((5, 1, 1)), n_poles=8)
    with pytest.raises(ValueError, match="needs a stable system"):
        balanced_truncation([[1.0]], [[1.0]], [[1.0]])
