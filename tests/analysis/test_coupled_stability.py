"""The critical delay of a partition with several interfaces, against closed forms and against a
time-domain simulation of the delay differential equation."""

import math

import numpy as np
import pytest

from rths.analysis.coupled import coupled_margin, coupled_margins
from rths.analysis.stability import ideal_lab, partition_margin, plant_lab, sdof_critical_delay
from rths.structures.benchmark import vrths_case
from rths.structures.models import LinearStructure


@pytest.mark.parametrize("controller", ["pi-lead", "ideal"])
def test_one_interface_is_the_partitions_delay_margin(controller):
    bc = vrths_case(1)
    lab = ideal_lab(bc.ke, bc.ce, bc.me) if controller == "ideal" else plant_lab(None, controller)
    want = partition_margin(bc.numerical, bc.Gamma, lab, dt=1 / 4096)
    got = coupled_margin(bc.numerical, bc.Gamma, [lab], dt=1 / 4096)
    assert got.tau_s == pytest.approx(want.tau_s, rel=1e-9)
    assert got.link_delay_s == pytest.approx(want.link_delay_s, rel=1e-9)
    assert got.omega_rad_s == pytest.approx(want.omega_rad_s, rel=1e-6)


def test_two_uncoupled_oscillators_have_their_own_closed_forms():
    """Two SDOF structures that share nothing: link i alone is oscillator i's closed form
    (Wallace et al. 2005), every link alike the smaller of the two."""
    m, c, kn, ke = np.array([1000.0, 600.0]), np.array([3000.0, 900.0]), np.array([4e5, 2e5]), np.array([3e5, 2.5e5])
    structure = LinearStructure(np.diag(m), np.diag(c), np.diag(kn))
    labs = {"A": ideal_lab(ke[0]), "B": ideal_lab(ke[1])}
    margins = coupled_margins(structure, np.eye(2), labs)
    closed = [sdof_critical_delay(m[i], c[i], kn[i], ke[i]) for i in range(2)]
    for i, name in enumerate("AB"):
        assert margins.alone[name].tau_s == pytest.approx(closed[i][0], rel=1e-9)
        assert margins.alone[name].omega_rad_s == pytest.approx(closed[i][1], rel=1e-6)
    assert margins.uniform.tau_s == pytest.approx(min(t for t, _ in closed), rel=1e-9)


def _dde_growth(structure, gamma, ke, delays, *, seconds=3.0, h=5e-4):
    """Peak |x1| in the last quarter over the first of ``M x'' + C x' + K x = -Gamma ke Gamma^T
    x(t - tau)`` (each interface's own delay), integrated with semi-implicit Euler."""
    Minv = np.linalg.inv(structure.M)
    A1, A2, B = -Minv @ structure.C, -Minv @ structure.K, -Minv @ gamma * ke
    lags = [int(round(t / h)) for t in delays]
    n = int(seconds / h)
    X = np.zeros((n + 1, structure.ndof))
    X[0] = x = np.array([1e-3, 2e-3, 3e-3])
    v = np.zeros(structure.ndof)
    for i in range(n):
        xd = np.array([X[max(i - lag, 0)] @ gamma[:, j] for j, lag in enumerate(lags)])
        v = v + h * (A1 @ v + A2 @ x + B @ xd)
        x = x + h * v
        X[i + 1] = x
    q = n // 4
    return np.abs(X[-q:, 0]).max() / np.abs(X[:q, 0]).max()


@pytest.mark.parametrize("direction", [None, (1.0, 0.3)])
def test_the_coupled_critical_delay_separates_decay_from_growth(direction):
    """The benchmark frame with two stiffness specimens (floor 1's, and one added at floor 2): at
    85 % of the critical delays the free response decays, at 115 % it grows."""
    two = vrths_case(1, floors=(0, 1), added=(1,))
    margin = coupled_margin(two.numerical, two.Gamma, [ideal_lab(two.ke)] * 2, direction=direction)
    assert margin.stable_at_zero and 1e-3 < margin.tau_s < 0.05
    d = np.ones(2) if direction is None else np.asarray(direction) / max(direction)
    assert _dde_growth(two.numerical, two.Gamma, two.ke, 0.85 * margin.tau_s * d) < 0.8
    assert _dde_growth(two.numerical, two.Gamma, two.ke, 1.15 * margin.tau_s * d) > 1.3


def test_the_second_specimen_costs_the_partition_most_of_its_delay_margin():
    """A delay at any interface destabilises the whole partition: with the second specimen the
    ideal actuators' round trip shrinks from 14.6 ms (REFERENCE's single specimen) to about 4.4 ms,
    and two benchmark PI + lead labs are unstable without any link (their lag alone exceeds it)."""
    one, two = vrths_case(1), vrths_case(1, floors=(0, 1), added=(1,))
    ideal = coupled_margin(two.numerical, two.Gamma, [ideal_lab(two.ke, two.ce, two.me)] * 2)
    single = partition_margin(one.numerical, one.Gamma, ideal_lab(one.ke, one.ce, one.me))
    assert single.tau_s == pytest.approx(14.6e-3, abs=0.1e-3) and ideal.tau_s < 0.35 * single.tau_s
    pi_lead = coupled_margin(two.numerical, two.Gamma, [plant_lab(None, "pi-lead")] * 2, dt=1 / 4096)
    assert not pi_lead.stable_at_zero and pi_lead.tau_s == -math.inf


def test_a_soft_specimen_is_stable_at_every_delay():
    structure = LinearStructure(np.diag([1000.0, 1000.0]), np.diag([2000.0, 2000.0]), np.diag([4e5, 4e5]))
    margin = coupled_margin(structure, np.eye(2), [ideal_lab(2e4), ideal_lab(3e4)])
    assert margin.stable_at_zero and margin.tau_s == math.inf
    with pytest.raises(ValueError, match="direction"):
        coupled_margin(structure, np.eye(2), [ideal_lab(1e5)] * 2, direction=[0, 0])


@pytest.mark.parametrize("direction", [None, (1.0, 0.0), (0.0, 1.0)])
def test_the_exact_crossings_equal_the_scan(direction):
    """Every link alike (characteristic loci) and one link alone (the scalar loop it sees with
    the other lab attached) are solved exactly; a scan of the delay scale finds the same."""
    two = vrths_case(1, floors=(0, 1), added=(1,))
    labs = [ideal_lab(two.ke, two.ce, two.me)] * 2
    exact = coupled_margin(two.numerical, two.Gamma, labs, direction=direction, dt=1 / 2048)
    scan = coupled_margin(two.numerical, two.Gamma, labs, direction=direction, dt=1 / 2048, method="scan")
    assert exact.tau_s == pytest.approx(scan.tau_s, rel=1e-7)
    assert exact.omega_rad_s == pytest.approx(scan.omega_rad_s, rel=1e-5)
