"""The actuator + MR damper transfer system against PhysicalTransferSystem, python-control and solve_ivp."""

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rths.emulator import PhysicalTransferSystem, Specimen
from rths.emulator.damper_transfer_system import (
    LARGE_SCALE_ACTUATOR,
    LARGE_SCALE_ACTUATOR_TF,
    LARGE_SCALE_MOVING_MASS,
    MRDamperTransferSystem,
    _rates,
    large_scale_actuator,
)
from rths.emulator.mr_damper import LARGE_SCALE_DAMPER, LARGE_SCALE_DRIVER
from rths.emulator.transfer_system import TransferSystem

DT = 1 / 1024


def _command(n, amp=5e-3, f_hz=2.0):
    t = np.arange(n) * DT
    return amp * np.sin(2 * np.pi * f_hz * t) * np.minimum(t / 0.5, 1.0)


def test_without_a_damper_it_is_the_physical_transfer_system():
    """The same actuator equations as PhysicalTransferSystem, whose specimen is the moving mass."""
    ts = MRDamperTransferSystem(damper=None, dt=DT, substeps=8)
    ref = PhysicalTransferSystem(LARGE_SCALE_ACTUATOR, DT, Specimen.sdof(LARGE_SCALE_MOVING_MASS, 0.0, 0.0),
                                 substeps=8)
    for u in _command(1500, amp=0.05):  # large enough to open the spool to its limit
        x, f = ts.step(u)
        xr, _ = ref.step(u)
        assert x == pytest.approx(xr, abs=1e-14)
    assert f == 0.0
    assert ts.actuator_force == pytest.approx(ref.force, rel=1e-12)
    assert isinstance(ts, TransferSystem)


@pytest.mark.parametrize("oil_column_factor", [1.0, 10.0])
def test_linearised_actuator_is_the_reference_model_with_unit_dc_gain(oil_column_factor):
    """Against a rigid, massless specimen the actuator is 1.6e7/((s+151.7)(s^2+250.4s+1.061e5)),
    with its oil column stiffened too (the column only gives under a specimen's force)."""
    num, den = LARGE_SCALE_ACTUATOR_TF
    ref = ct.tf(num, den)
    ref = ref / ct.dcgain(ref)
    actuator = large_scale_actuator(oil_column_factor)
    lin = PhysicalTransferSystem(actuator, DT, Specimen.sdof(1e-6, 0.0, 0.0)).linearised()
    a, b, c, d = lin.continuous_state_space()
    sys = ct.ss(a, b, c[:1], d[:1])
    w = 2 * np.pi * np.array([0.5, 1, 2, 5, 10, 20, 40])
    h_ref = np.array([complex(ref(1j * x)) for x in w])
    h = np.array([complex(sys(1j * x)) for x in w])
    np.testing.assert_allclose(h, h_ref, rtol=2e-3)
    assert ct.dcgain(sys) == pytest.approx(1.0, rel=1e-9)


def _pre_yield_impedance(current):
    """Damper impedance F/X for |z| << z_u (Spencer et al. 1997 linearised): the Bouc-Wen terms in
    z|z| vanish and z' = A (x' - y'), so F/X = c1 s (alpha A + c0 s) / ((c0 + c1) s + alpha A)."""
    alpha, c0, c1, _, _ = LARGE_SCALE_DAMPER.at(current)
    A = LARGE_SCALE_DAMPER.A
    return ct.tf([c1 * c0, c1 * alpha * A, 0.0], [c0 + c1, alpha * A])


def test_stiffer_oil_column_is_a_tenth_of_the_trapped_oil():
    """k_oil = 4 beta A_p^2 / V_t: 144 kN/mm for 4 l; a tenth of the oil, ten times the column."""
    lab, stiff = LARGE_SCALE_ACTUATOR, large_scale_actuator(10.0)
    assert lab.chamber.oil_stiffness == pytest.approx(4 * 1.0e9 * 1.2e-2**2 / 4.0e-3, rel=1e-12)
    assert stiff.chamber.oil_stiffness == pytest.approx(10 * lab.chamber.oil_stiffness, rel=1e-12)
    assert stiff.chamber.volume == pytest.approx(lab.chamber.volume / 10, rel=1e-12)
    assert (stiff.valve, stiff.chamber.piston_area) == (lab.valve, lab.chamber.piston_area)
    with pytest.raises(ValueError, match="oil_column_factor"):
        large_scale_actuator(0.0)


@pytest.mark.parametrize("current, oil_column_factor", [(0.0, 1.0), (2.5, 1.0), (2.5, 10.0)])
def test_small_amplitude_response_is_the_linearised_csi_model(current, oil_column_factor):
    """Tiny motions keep the damper pre-yield: the loop is linear and python-control predicts it.

    Actuator (benchmark form of the linearised actuator) pushing the moving mass and the damper's
    pre-yield impedance, closed by the servo loop; compared at 2, 5 and 10 Hz with the sine
    response of the nonlinear system (amplitude 5 um, |z| below 3 % of z_u).
    """
    actuator = large_scale_actuator(oil_column_factor)
    p = PhysicalTransferSystem(actuator, DT, Specimen.sdof(LARGE_SCALE_MOVING_MASS, 0.0, 0.0)).linearised().params[0]
    s = ct.tf("s")
    valve = p.a1b0 / (s**2 + p.b1 * s + p.b2)
    chamber = 1 / (s + p.a3)
    load = 1 / (p.me * s**2 + _pre_yield_impedance(current))  # x = load * f_e
    x_per_q = ct.feedback(chamber * load, p.a2 * s)
    model = ct.feedback(p.gain * valve * x_per_q, 1 / p.gain)
    ts = MRDamperTransferSystem(actuator, dt=DT, substeps=8)
    ts.set_current_command(current)
    amp = 5e-6
    for f_hz in (2.0, 5.0, 10.0):
        ts.reset()
        t = np.arange(int(6 / DT)) * DT
        x = np.array([ts.step(v)[0] for v in amp * np.sin(2 * np.pi * f_hz * t)])
        last = t >= 3.0  # whole periods after the transient
        # x[k] is read at t_k + DT; the held command's fundamental is U sinc(f DT) exp(-j w DT / 2)
        phasor = 2j * np.mean(x[last] * np.exp(-2j * np.pi * f_hz * t[last]))
        h_sim = phasor / (amp * np.sinc(f_hz * DT) * np.exp(1j * np.pi * f_hz * DT))
        h_model = complex(model(2j * np.pi * f_hz))
        assert abs(h_sim / h_model - 1) < 0.01, (f_hz, h_sim, h_model)
    assert abs(ts.damper_states[0]) < 0.03 * LARGE_SCALE_DAMPER.z_ultimate(current)


def test_the_actuator_slows_down_as_the_current_rises():
    """CSI: the delay of x against the command grows with the damper current (2 Hz, 5 mm)."""
    delays = []
    for current in (0.0, 1.0, 2.5):
        ts = MRDamperTransferSystem(dt=DT)
        ts.set_current_command(current)
        ts.reset()
        n = int(4 / DT)
        t = np.arange(n) * DT
        u = 5e-3 * np.sin(2 * np.pi * 2.0 * t)
        x = np.array([ts.step(v)[0] for v in u])
        last = t >= 2.0
        h = np.mean(x[last] * np.exp(-2j * np.pi * 2.0 * t[last])) / np.mean(u[last] * np.exp(-2j * np.pi * 2.0 * t[last]))
        delays.append(-np.angle(h) / (2 * np.pi * 2.0))
    assert 0.006 < delays[0] < delays[1] < delays[2] < 0.03


def test_coupled_integration_matches_solve_ivp():
    """RK4 of actuator + damper against LSODA on the same equations, the valve current held per sub-step."""
    substeps = 8
    ts = MRDamperTransferSystem(dt=DT, substeps=substeps)
    ts.set_current_command(1.0)
    ts.reset()
    c = ts._c
    kp, g = c[9], c[13]
    damper = ts._damper_at(1.0)
    h = DT / substeps
    s = np.zeros(7)
    u = _command(300, amp=0.01, f_hz=3.0)
    x_ref, f_ref = [], []
    for uk in u:
        for _ in range(substeps):
            iv = min(max(kp * (g * uk - s[3]), -c[14]), c[14])
            sol = solve_ivp(lambda t, y: _rates(*y, iv, damper, c)[:7], (0.0, h), s, method="LSODA",  # noqa: B023 - called within this iteration
                            rtol=1e-12, atol=1e-15)
            s = sol.y[:, -1]
        x_ref.append(s[3])
        f_ref.append(_rates(*s, 0.0, damper, c)[7])
    out = np.array([ts.step(uk) for uk in u])
    assert np.max(np.abs(out[:, 0] - x_ref)) < 1e-6 * np.max(np.abs(x_ref))
    assert np.max(np.abs(out[:, 1] - f_ref)) < 1e-5 * np.max(np.abs(f_ref))


def test_load_cell_reads_the_damper_force_and_reset_keeps_the_current():
    ts = MRDamperTransferSystem(dt=DT)
    ts.set_current_command(9.0)
    assert ts.current_command == LARGE_SCALE_DRIVER.setpoint_range  # clipped to the driver's range
    ts.set_current_command(2.0)
    ts.reset()
    assert ts.current == 2.0
    for u in _command(400, amp=0.02):
        x, f = ts.step(u)
    alpha, c0, c1, beta, gamma = LARGE_SCALE_DAMPER.at(2.0)
    z, y = ts.damper_states
    _, yd, fd = LARGE_SCALE_DAMPER.derivatives(z, y, x, ts.velocity, 2.0)
    assert f == pytest.approx(fd, rel=1e-12)
    assert ts.actuator_force - LARGE_SCALE_MOVING_MASS * ts.acceleration == pytest.approx(f, rel=1e-9)
    with pytest.raises(ValueError, match="moving_mass"):
        MRDamperTransferSystem(moving_mass=0.0)
    with pytest.raises(ValueError, match="damper"):
        MRDamperTransferSystem(damper="big")
