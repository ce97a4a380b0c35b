"""The shake table (actuator + platform + payload with CSI) against independent solutions.

The linear tables are checked against scipy's ``lsim`` of the same physics written
independently here, in relative payload coordinates with the base shear as the coupling
(Chopra, *Dynamics of Structures*, 4th ed., §9.4); the yielding table against ``solve_ivp`` of
the Bouc-Wen law written in its time form (Wen 1976); the CSI against its closed form: the table
displacement response has zeros at the payload's fixed-base poles (Dyke et al. 1995).
"""

import control
import numpy as np
import pytest
from scipy import integrate, signal

from rths.emulator.setup import benchmark_setup
from rths.emulator.shake_table import (
    ACCEL_NOISE_RMS,
    TABLE_PARAMS,
    LinearPayload,
    LinearShakeTable,
    TableParams,
    YieldingShakeTable,
    make_shake_table,
    payload,
    shake_table_setup,
    two_storey_building,
    yielding_storey,
)

DT = 1 / 4096


def independent_rates(table: TableParams, M, C, K):
    """Right-hand side of the table ODE in relative coordinates: state [Q, Q', f, x, v, y, y']."""
    p = table.actuator
    n = M.shape[0]
    Minv = np.linalg.inv(M) if n else np.zeros((0, 0))
    one = np.ones(n)

    def table_accel(f, x, v, y, yd):
        base_shear = one @ (C @ yd + K @ y) if n else 0.0
        return (f - table.damping * v - table.stiffness * x + base_shear) / table.mass

    def rates(s, u, r=0.0):
        q, qd, f, x, v = s[:5]
        y, yd = s[5:5 + n], s[5 + n:]
        at = table_accel(f, x, v, y, yd) + r / table.mass
        qdd = p.a1b0 * (p.gain * u - x - table.pressure_feedback * f) - p.b1 * qd - p.b2 * q
        fd = q - p.a3 * f - p.a2 * v
        ydd = (-Minv @ (C @ yd + K @ y) - one * at) if n else np.zeros(0)
        if n:
            ydd[0] -= r / M[0, 0]
        return np.concatenate([[qd, qdd, fd, v, at], yd, ydd]), at

    return rates


def lsim_table(table, pay, u):
    """Linearise independent_rates exactly (it is linear) and simulate with a ZOH input."""
    n = pay.n
    ns = 5 + 2 * n
    rates = independent_rates(table, pay.M, pay.C, pay.K)
    A = np.column_stack([rates(e, 0.0)[0] for e in np.eye(ns)])
    B = rates(np.zeros(ns), 1.0)[0][:, None]
    Ca = np.array([rates(e, 0.0)[1] for e in np.eye(ns)])[None, :]
    Cx = np.zeros((1, ns))
    Cx[0, 3] = 1
    Cf = np.zeros((1, ns))
    Cf[0, 2] = 1
    sys = signal.StateSpace(A, B, np.vstack([Cx, Cf, Ca]), np.zeros((3, 1)))
    t = np.arange(u.size + 1) * DT
    _, y, _ = signal.lsim(sys, np.append(u, u[-1]), t, interp=False)
    return y[1:]  # values at the end of each sample


def excitation(n, seed=1):
    rng = np.random.default_rng(seed)
    u = signal.sosfilt(signal.butter(4, 40, fs=1 / DT, output="sos"), rng.standard_normal(n))
    return 2e-3 * u / np.std(u)


@pytest.mark.parametrize("name", ["bare", "two_storey"])
def test_linear_table_matches_lsim_of_independent_model(name):
    pay = payload(name)
    ts = LinearShakeTable(pay, TABLE_PARAMS, DT)
    u = excitation(4096)
    got = np.array([(*ts.step(v), ts.acceleration) for v in u])
    ref = lsim_table(TABLE_PARAMS, pay, u)
    for j, label in enumerate(("x", "f", "a")):
        scale = np.max(np.abs(ref[:, j]))
        assert np.max(np.abs(got[:, j] - ref[:, j])) < 1e-7 * scale, label


def test_floor_accelerations_match_relative_motion():
    """Absolute floor acceleration = table acceleration + drift acceleration (finite differences)."""
    ts = LinearShakeTable(two_storey_building(), dt=DT)
    t = np.arange(4096) * DT
    u = 1e-3 * signal.chirp(t, 1.0, t[-1], 12.0)
    rec = []
    for v in u:
        ts.step(v)
        rec.append((ts.acceleration, *ts.payload_acceleration, *ts.payload_drift))
    rec = np.array(rec)
    ydd = np.gradient(np.gradient(rec[:, 3:], DT, axis=0), DT, axis=0)
    err = rec[2:-2, 1:3] - (rec[2:-2, :1] + ydd[2:-2])
    assert np.max(np.abs(err)) < 2e-3 * np.max(np.abs(rec[:, 1:3]))


def test_csi_zeros_are_the_payloads_fixed_base_poles():
    """A payload acts as a vibration absorber: x_t/u vanishes at its fixed-base modes."""
    for pay in (two_storey_building(), yielding_storey().initial()):
        ts = LinearShakeTable(pay)
        A, B, C, D = ts.continuous_state_space()
        zeros = np.sort_complex(control.zeros(control.ss(A, B, C[:1], D[:1])))
        fixed = np.sort_complex(np.linalg.eigvals(np.block([
            [np.zeros((pay.n, pay.n)), np.eye(pay.n)],
            [-np.linalg.solve(pay.M, pay.K), -np.linalg.solve(pay.M, pay.C)]])))
        assert zeros.size == fixed.size
        assert np.allclose(zeros, fixed, rtol=1e-6)


def test_pressure_feedback_is_what_keeps_a_mass_load_stable():
    for name in ("bare", "two_storey"):
        A = LinearShakeTable(payload(name)).continuous_state_space()[0]
        assert np.max(np.linalg.eigvals(A).real) < 0
    A = LinearShakeTable(table=TableParams(pressure_feedback=0.0)).continuous_state_space()[0]
    assert np.max(np.linalg.eigvals(A).real) > 0  # the oil-column mode of a bare 200 kg platform


def test_yielding_table_matches_solve_ivp_and_yields():
    """Bouc-Wen in its time form (Wen 1976) integrated by solve_ivp, sample by sample (ZOH)."""
    dt = 1 / 1024
    pay = yielding_storey()
    s = pay.storey
    ts = YieldingShakeTable(pay, TABLE_PARAMS, dt)
    t = np.arange(int(1.6 / dt)) * dt
    u = 12e-3 * np.sin(2 * np.pi * 2.2 * t) * np.minimum(t / 0.4, 1.0)
    lin = independent_rates(TABLE_PARAMS, np.array([[pay.mass]]), np.array([[pay.damping]]),
                            np.array([[s.alpha * s.k0]]))

    def rhs(_, w, uk):
        z = w[-1]
        r = (1 - s.alpha) * s.k0 * s.dy * z
        d, at = lin(w[:-1], uk, r)
        ydot = w[6]
        zdot = (s.A * ydot - s.beta * abs(ydot) * abs(z) ** (s.n - 1) * z
                - s.gamma * ydot * abs(z) ** s.n) / s.dy
        return np.append(d, zdot)

    w = np.zeros(8)
    ref, got = [], []
    for uk in u:
        sol = integrate.solve_ivp(rhs, (0, dt), w, args=(uk,), method="DOP853", rtol=1e-10, atol=1e-14)
        w = sol.y[:, -1]
        ref.append((w[3], w[2], w[5], w[-1]))
        x, f = ts.step(uk)
        got.append((x, f, ts.payload_drift[0], s.z))
    ref, got = np.array(ref), np.array(got)
    # z is integrated along each sample's net drift, so a reversal inside a sample is seen at its
    # end: z is the least accurate, the motion follows it to 1e-4 of its peaks
    for j, (label, tol) in enumerate((("x", 1e-4), ("f", 1e-4), ("drift", 1e-4), ("z", 3e-4))):
        scale = np.max(np.abs(ref[:, j]))
        assert np.max(np.abs(got[:, j] - ref[:, j])) < tol * scale, label
    assert np.max(np.abs(ref[:, 3])) > 0.95  # the storey yielded (z near its ultimate 1)
    # hysteresis: the work of the hysteretic force exceeds its largest stored (elastic) energy
    hyst = (1 - s.alpha) * s.k0 * s.dy * got[:, 3]
    work = np.trapezoid(hyst, got[:, 2])
    assert work > 4 * (1 - s.alpha) * s.k0 * s.dy ** 2


def test_accelerometer_chain():
    st = shake_table_setup("two_storey", seed=5)
    u = 0.1 * excitation(8192, seed=4)
    err = []
    for v in u:
        st.step(v)
        err.append(st.am - st.true_a)
    err = np.array(err)
    assert abs(np.std(err) / ACCEL_NOISE_RMS - 1) < 0.05
    lsb = st.adc_a.lsb
    assert np.allclose(np.array([st.am]) / lsb, np.round(st.am / lsb))
    clean = shake_table_setup("two_storey", noise=False, quantize=False)
    for v in u[:100]:
        clean.step(v)
    assert clean.am == clean.true_a == clean.transfer_system.acceleration


def test_displacement_and_force_noise_are_the_benchmark_setups():
    """Same seed, same sensor noise as benchmark_setup: the CAN emulator host's chain."""
    a = shake_table_setup("bare", seed=7, quantize=False)
    b = benchmark_setup(seed=7, quantize=False, transfer_system=make_shake_table("bare"),
                        limits=a.limits)
    for v in 0.1 * excitation(500):
        assert a.step(v) == b.step(v)


def test_stroke_limit_voids_the_run():
    st = shake_table_setup("bare", noise=False)
    for k in range(3 * 4096):
        st.step(min(k * DT * 0.02, 0.028))  # 20 mm/s ramp to 28 mm
        if st.void:
            break
    assert st.void and "stroke" in st.void_reason


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="payload must be one of"):
        payload("three_storey")
    with pytest.raises(ValueError, match="TableParams.mass"):
        TableParams(mass=0.0)
    with pytest.raises(ValueError, match="payload C"):
        LinearPayload([[1.0, 0], [0, 1]], [[0.0]], [[0.0]])
    with pytest.raises(ValueError, match="dt"):
        LinearShakeTable(dt=-1.0)
