"""The MR damper test's numerical side (rths.experiments.mr_damper.model) against Dyke, Spencer,
Sain & Carlson (1996)'s building, scipy.linalg.eigh and scipy.signal.lsim."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy import signal

from rths.controllers.semiactive import PassiveOff, PassiveOn
from rths.emulator.mr_damper import LARGE_SCALE_DRIVER
from rths.experiments.mr_damper.model import (
    RATE_HZ,
    AuxiliarySubstructure,
    SemiActiveCommand,
    absolute_accelerations,
    building,
    building_substructure,
    make_law,
    uncontrolled_histories,
)

# Dyke et al. (1996): 98.3 kg floors, storeys 5.16, 6.84, 6.84 x 10^5 N/m; scaled 500 in mass, 5 in time
MASS = 98.3 * 500
STOREYS = np.array([5.16e5, 6.84e5, 6.84e5]) * 500 / 25


def _hand_built_K():
    k1, k2, k3 = STOREYS
    return np.array([[k1 + k2, -k2, 0.0], [-k2, k2 + k3, -k3], [0.0, -k3, k3]])


def test_building_is_dykes_scaled_three_storey_frame():
    s = building()
    np.testing.assert_allclose(s.M, MASS * np.eye(3))
    np.testing.assert_allclose(s.K, _hand_built_K())
    w2, phi = sla.eigh(_hand_built_K(), s.M)
    f = np.sqrt(w2) / (2 * np.pi)
    np.testing.assert_allclose(f, [1.09, 3.16, 4.73], atol=0.005)      # the module's figures
    # modal damping: phi^T C phi = diag(2 zeta w m_n), 2 % unless asked otherwise
    for zeta in (0.02, 0.05):
        modal = phi.T @ building(zeta).C @ phi
        np.testing.assert_allclose(np.diag(modal), 2 * zeta * np.sqrt(w2), rtol=1e-9)
        assert np.abs(modal - np.diag(np.diag(modal))).max() < 1e-9 * np.abs(modal).max()


def _ground(n, dt):
    t = np.arange(n) * dt
    return t, 2.0 * np.sin(2 * np.pi * 1.5 * t) * np.exp(-0.5 * t)


def test_uncontrolled_histories_match_lsim():
    s, dt = building(), 1.0 / RATE_HZ
    t, ag = _ground(2048, dt)
    x, acc = uncontrolled_histories(s, ag, dt)
    Minv = np.linalg.inv(s.M)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ s.K, -Minv @ s.C]])
    B = np.vstack([np.zeros((3, 1)), -np.ones((3, 1))])          # -iota a_g per unit mass
    Cout = np.vstack([np.hstack([np.eye(3), np.zeros((3, 3))]), np.hstack([-Minv @ s.K, -Minv @ s.C])])
    _, y, _ = signal.lsim(signal.StateSpace(A, B, Cout, np.zeros((6, 1))), ag, t)
    np.testing.assert_allclose(x, y[:, :3], atol=1e-6 * np.abs(y[:, :3]).max())
    # absolute acceleration = relative + ground = -M^-1 (K x + C v)
    np.testing.assert_allclose(acc, y[:, 3:], atol=1e-5 * np.abs(y[:, 3:]).max())


def test_absolute_accelerations_close_equilibrium():
    s = building()
    gamma = np.eye(3)[0]
    accel = absolute_accelerations(s, gamma)
    x, v, f = np.array([0.01, 0.02, 0.025]), np.array([0.1, -0.2, 0.3]), 5e4
    a = accel(x, v, f)
    np.testing.assert_allclose(s.M @ a + s.C @ v + s.K @ x + gamma * f, 0.0, atol=1e-6)


def test_the_command_rides_with_each_trial():
    s, dt = building(), 1.0 / RATE_HZ
    _, ag = _ground(50, dt)
    command = SemiActiveCommand(PassiveOn(2.5), s, np.eye(3)[0])
    aux = AuxiliarySubstructure(building_substructure(s, ag, dt), command)
    assert (aux.dt, aux.n_steps, aux.n_actuators) == (dt, 50, 1)
    aux.reset()
    for k in range(1, 10):
        aux.step(k, 1e3 * k)
    assert aux.commands == [2.5] * 10 and aux.aux.tolist() == [2.5]
    assert len(command.accel) == 10 and command.target == [2.5] * 10
    # the last recorded accelerations: equilibrium with the force the building was advanced with
    num = aux.numerical
    expected = absolute_accelerations(s, np.eye(3)[0])(num.response, num.integrator.v, 9e3)
    np.testing.assert_allclose(command.accel[-1], expected)


def test_make_law_gives_the_passive_currents_and_names_a_wrong_strategy():
    dt = 1.0 / RATE_HZ
    assert isinstance(make_law("passive_off", dt), PassiveOff)
    on = make_law("passive_on", dt)
    assert on.step(np.zeros(4), 0.0) == LARGE_SCALE_DRIVER.rated_current
    with pytest.raises(ValueError, match="strategy 'lqr': choose one of passive_off, passive_on"):
        make_law("lqr", dt)
