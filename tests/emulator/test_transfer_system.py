"""Transfer-system physics checked against python-control block algebra and closed forms."""

import math

import control as ct
import numpy as np
import pytest

from rths.emulator import (
    BENCHMARK_PARAMS,
    PHYSICAL_ACTUATOR,
    LinearTransferSystem,
    PhysicalTransferSystem,
    ServoHydraulicActuator,
    ServoHydraulicParams,
    Specimen,
)

DT = 1 / 4096
P = BENCHMARK_PARAMS


def benchmark_tf(p=P):
    """Command -> displacement of Silva et al. 2020, built by block algebra (python-control)."""
    servo_valve = ct.tf([p.a1b0], [1, p.b1, p.b2])
    chamber = ct.tf([1], [1, p.a3])
    specimen = ct.tf([1], [p.me, p.ce, p.ke])
    csi = ct.tf([p.a2, 0], [1])
    q_to_x = ct.feedback(ct.series(chamber, specimen), csi)
    return p.gain * ct.feedback(ct.series(servo_valve, q_to_x), 1)


def mimo_benchmark_ss(params, spec):
    """n actuators on one specimen, assembled with control.interconnect from the block diagram."""
    n = len(params)
    blocks = []
    for j, p in enumerate(params):
        blocks.append(ct.tf([p.a1b0 * p.gain], [1, p.b1, p.b2], inputs=f"e{j}", outputs=f"q{j}",
                             name=f"valve{j}"))
        blocks.append(ct.tf([1], [1, p.a3], inputs=f"qn{j}", outputs=f"f{j}", name=f"chamber{j}"))
        blocks.append(ct.summing_junction(inputs=[f"u{j}", f"-xs{j}"], output=f"e{j}", name=f"err{j}"))
        blocks.append(ct.summing_junction(inputs=[f"q{j}", f"-csi{j}"], output=f"qn{j}", name=f"sumq{j}"))
        blocks.append(ct.ss([], [], [], [[p.a2]], inputs=f"v{j}", outputs=f"csi{j}", name=f"a2_{j}"))
        blocks.append(ct.ss([], [], [], [[1 / p.gain]], inputs=f"x{j}", outputs=f"xs{j}", name=f"g{j}"))
    Minv = np.linalg.inv(spec.M)
    Z, I = np.zeros((n, n)), np.eye(n)
    A = np.block([[Z, I], [-Minv @ spec.K, -Minv @ spec.C]])
    B = np.vstack([Z, Minv])
    C = np.eye(2 * n)
    blocks.append(ct.ss(A, B, C, np.zeros((2 * n, n)), inputs=[f"f{j}" for j in range(n)],
                        outputs=[f"x{j}" for j in range(n)] + [f"v{j}" for j in range(n)],
                        name="specimen"))
    return ct.interconnect(blocks, inplist=[f"u{j}" for j in range(n)],
                           outlist=[f"x{j}" for j in range(n)] + [f"f{j}" for j in range(n)])


def balanced_zoh(sys, dt):
    """python-control ZOH of ``sys`` after a diagonal balancing (scipy).

    This plant's states span 20 orders of magnitude; ``c2d`` of an unbalanced realization is only
    good to about 1e-9 relative (checked against an 80-bit scaling-and-squaring expm), which
    would hide errors of that size.
    """
    from scipy.linalg import matrix_balance

    sys = ct.ss(sys)
    _, (s, _) = matrix_balance(sys.A, permute=False, separate=True)
    T = np.diag(s)
    Ti = np.diag(1 / s)
    return ct.c2d(ct.ss(Ti @ sys.A @ T, Ti @ sys.B, sys.C @ T, sys.D), dt, "zoh")


def phase_delay_ms(h, f):
    return -np.angle(h) / (2 * np.pi * f) * 1e3


# --------------------------------------------------------------------------- benchmark plant
def test_block_algebra_reproduces_reference_facts():
    T = benchmark_tf()
    assert T.dcgain() == pytest.approx(1.0075, abs=5e-5)
    for f, delay in ((1, 25.0), (5, 22.7), (10, 19.0)):
        assert phase_delay_ms(T(2j * np.pi * f), f) == pytest.approx(delay, abs=0.05)
    assert ct.bandwidth(T) / (2 * np.pi) == pytest.approx(8.0, abs=0.1)


def test_continuous_state_space_matches_block_algebra():
    A, B, C, D = LinearTransferSystem(P, DT).continuous_state_space()
    sys = ct.ss(A, B, C, D)
    T = benchmark_tf()
    force = T * ct.tf([P.me, P.ce, P.ke], [1])  # f_e = specimen impedance * x
    for f in (0.0, 0.5, 1, 5, 10, 20, 67, 200):
        s = 2j * np.pi * f
        h = sys(s) if f else sys.dcgain()
        hx, hf = np.ravel(h)[:2]
        assert hx == pytest.approx(complex(T(s)), rel=1e-9)
        assert hf == pytest.approx(complex(force(s)), rel=1e-9)
        hv, ha = np.ravel(h)[2:4]
        assert hv == pytest.approx(s * complex(T(s)), rel=1e-9, abs=1e-12)
        assert ha == pytest.approx(s * s * complex(T(s)), rel=1e-9, abs=1e-9)


def test_state_space_reports_reference_delays_and_bandwidth():
    A, B, C, D = LinearTransferSystem(P, DT).continuous_state_space()
    sys = ct.ss(A, B, C[:1], D[:1])
    assert sys.dcgain() == pytest.approx(1.0075, abs=5e-5)
    for f, delay in ((1, 25.0), (5, 22.7), (10, 19.0)):
        assert phase_delay_ms(complex(sys(2j * np.pi * f)), f) == pytest.approx(delay, abs=0.05)
    assert ct.bandwidth(sys) / (2 * np.pi) == pytest.approx(8.0, abs=0.1)


def test_step_matches_python_control_zoh_simulation():
    ts = LinearTransferSystem(P, DT)
    rng = np.random.default_rng(1)
    u = np.cumsum(rng.standard_normal(3000)) * 1e-5
    t = np.arange(u.size) * DT
    T = benchmark_tf()
    x_ref = ct.forced_response(balanced_zoh(T, DT), t, u).outputs
    out = np.array([ts.step(ui) for ui in u])
    # outputs at the end of sample k correspond to python-control's sample k + 1
    np.testing.assert_allclose(out[:-1, 0], x_ref[1:], rtol=0, atol=1e-12 * np.abs(x_ref).max())


def test_force_velocity_acceleration_match_zoh_model():
    ts = LinearTransferSystem(P, DT)
    sys = balanced_zoh(ct.ss(*ts.continuous_state_space()), DT)
    u = 1e-3 * np.sin(2 * np.pi * 3 * np.arange(2000) * DT)
    ref = ct.forced_response(sys, np.arange(u.size) * DT, u).outputs  # rows x, f, v, a
    got = []
    for ui in u:
        x, f = ts.step(ui)
        got.append((x, f, ts.velocity, ts.acceleration))
    got = np.array(got).T
    for row in range(4):
        scale = np.abs(ref[row]).max()
        np.testing.assert_allclose(got[row, :-1], ref[row, 1:], rtol=0, atol=1e-12 * scale)
    assert isinstance(got[0, 0], float)


def test_reset_returns_to_rest_and_repeats():
    ts = LinearTransferSystem(P, DT)
    first = [ts.step(1e-3) for _ in range(50)]
    ts.reset()
    assert np.all(ts.state == 0)
    assert [ts.step(1e-3) for _ in range(50)] == first


def test_step_response_settles_at_dc_gain():
    ts = LinearTransferSystem(P, DT)
    for _ in range(4096 * 3):
        x, f = ts.step(1e-3)
    # closed form: g K / (1 + K) with the static loop gain K = a1b0 / (b2 a3 ke)
    K = P.a1b0 / (P.b2 * P.a3 * P.ke)
    dc = P.gain * K / (1 + K)
    assert x == pytest.approx(1e-3 * dc, rel=1e-6)
    assert f == pytest.approx(P.ke * x, rel=1e-6)


def test_several_actuators_on_coupled_specimen_match_interconnect():
    params = [P, ServoHydraulicParams(**{**P.__dict__, "b1": 400.0, "a3": 2.0}),
              ServoHydraulicParams(**{**P.__dict__, "a1b0": 1.8e13})]
    m = np.diag([40.0, 30.0, 35.0])
    k = 1e6 * np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.2]])
    c = 1e-4 * k + 2.0 * m
    spec = Specimen(m, c, k)
    ts = LinearTransferSystem(params, DT, specimen=spec)
    assert ts.n_actuators == 3
    ref_sys = mimo_benchmark_ss(params, spec)
    A, B, C, D = ts.continuous_state_space()
    mine = ct.ss(A, B, C[:6], D[:6])
    for f in (0.3, 2.0, 9.0, 30.0):
        np.testing.assert_allclose(mine(2j * np.pi * f), ref_sys(2j * np.pi * f), rtol=1e-8, atol=1e-14)
    rng = np.random.default_rng(3)
    u = np.cumsum(rng.standard_normal((800, 3)), axis=0) * 1e-5
    ref = ct.forced_response(balanced_zoh(ref_sys, DT), np.arange(800) * DT, u.T).outputs
    out = [ts.step(ui) for ui in u]
    x = np.array([o[0] for o in out]).T
    f = np.array([o[1] for o in out]).T
    np.testing.assert_allclose(x[:, :-1], ref[:3, 1:], atol=1e-12 * np.abs(ref[:3]).max())
    np.testing.assert_allclose(f[:, :-1], ref[3:, 1:], atol=1e-12 * np.abs(ref[3:]).max())
    assert ts.acceleration.shape == (3,)


def test_one_by_one_specimen_equals_default():
    a = LinearTransferSystem(P, DT)
    b = LinearTransferSystem([P], DT, specimen=Specimen.sdof(P.me, P.ce, P.ke))
    np.testing.assert_allclose(a.Ad, b.Ad, rtol=1e-14, atol=0)


@pytest.mark.parametrize("kwargs, field", [
    ({"dt": 0.0}, "dt"),
    ({"dt": -1e-3}, "dt"),
    ({"specimen": Specimen.diagonal([1.0, 1.0], [0.0, 0.0], [1.0, 1.0])}, "specimen"),
    ({"params": []}, "params"),
])
def test_bad_input_names_the_field(kwargs, field):
    args = {"params": P, "dt": DT, **kwargs}
    with pytest.raises(ValueError, match=field):
        LinearTransferSystem(**args)


def test_bad_params_and_specimen_raise():
    with pytest.raises(ValueError, match="me"):
        ServoHydraulicParams(**{**P.__dict__, "me": 0.0})
    with pytest.raises(ValueError, match="a2"):
        ServoHydraulicParams(**{**P.__dict__, "a2": float("nan")})
    with pytest.raises(ValueError, match="M"):
        Specimen([[0.0]], [[0.0]], [[1.0]])
    with pytest.raises(ValueError, match="K"):
        Specimen(np.eye(2), np.eye(2), np.eye(3))


# --------------------------------------------------------------------------- physical model
def multisine_response(ts, freqs, amp, settle_s=0.25, window_s=1.0):
    """Sample-exact frequency response from one multisine run (least squares on sin/cos)."""
    n_settle, n_win = int(settle_s / DT), int(window_s / DT)
    k = np.arange(n_settle + n_win)
    t = k * DT
    u = sum(amp * np.sin(2 * np.pi * f * t) for f in freqs)
    x = np.array([ts.step(ui)[0] for ui in u])
    # x[k] is the response at the end of sample k, i.e. at time (k + 1) dt
    tw = t[n_settle:] + DT
    basis = np.column_stack([g(2 * np.pi * f * tw) for f in freqs for g in (np.sin, np.cos)])
    coef, *_ = np.linalg.lstsq(basis, x[n_settle:], rcond=None)
    # A sin(w t) -> A Im(H e^{jwt}) = A (Re H sin(w t) + Im H cos(w t))
    return {f: complex(coef[2 * i], coef[2 * i + 1]) / amp for i, f in enumerate(freqs)}


def test_linearisation_of_matched_actuator_is_the_benchmark():
    lin = PHYSICAL_ACTUATOR.linearised(P.me, P.ke, P.ce)
    for name in ("a1b0", "a2", "a3", "b1", "b2", "gain"):
        assert getattr(lin, name) == pytest.approx(getattr(P, name), rel=1e-12)
    # the free choices are the documented ones
    assert PHYSICAL_ACTUATOR.force_capacity == pytest.approx(21e6 * 4.5e-4)
    assert PHYSICAL_ACTUATOR.no_load_velocity == pytest.approx(0.4)


def test_small_signal_frequency_response_matches_benchmark():
    """10 um per component: the nonlinearity and the sub-rate effects are tiny.

    Tolerance 0.02 dB and 0.1 deg up to 20 Hz.  The orifice term sqrt(1 - P_L/P_s) changes the
    flow gain by about 1e-3 * (amplitude / 10 um) (P_L is at most 120 N / A_p = 0.27 MPa per
    0.1 mm); it shows as about 0.005 dB at 10 um, 0.05 dB at 0.1 mm and 0.5 dB at 1 mm (measured),
    i.e. it scales with amplitude as a nonlinearity must.  The sub-rate PID hold adds h/2 = 15 us
    of delay (0.1 deg at 20 Hz, partly absorbed since the benchmark's ZOH model holds the
    command too); the least-squares fit over an integer number of periods is exact for a linear
    system.
    """
    freqs = (1.0, 2.0, 5.0, 10.0, 20.0)
    amp = 1e-5
    H = ct.c2d(ct.ss(benchmark_tf()), DT, "zoh")
    got = multisine_response(PhysicalTransferSystem(dt=DT), freqs, amp)
    for f in freqs:
        ref = complex(H(np.exp(2j * np.pi * f * DT)))
        h = got[f]
        db = 20 * np.log10(abs(h) / abs(ref))
        deg = np.degrees(np.angle(h / ref))
        assert abs(db) < 0.02, (f, db)
        assert abs(deg) < 0.1, (f, deg)


def run_velocity(command, specimen, seconds):
    ts = PhysicalTransferSystem(dt=DT, specimen=specimen)
    vel = []
    for _ in range(int(seconds / DT)):
        ts.step(command)
        vel.append(ts.velocity)
    return ts, np.array(vel)


def test_velocity_saturates_at_flow_limit():
    """A soft specimen and a command far beyond reach: the valve opens fully.

    After the oil-column transient (67 Hz, lightly damped, as in the benchmark plant) the
    piston runs at the flow limit, reduced by the small load pressure:
    ``v = K_v x_v,max sqrt(P_s - P_L) / A_p`` with ``P_L = (ke x + ce v) / A_p``.
    """
    soft = Specimen.sdof(P.me, P.ce, 1e3)
    ts, vel = run_velocity(0.1, soft, 0.15)
    v_nl = PHYSICAL_ACTUATOR.no_load_velocity  # K_v x_v,max sqrt(P_s) / A_p
    plateau = vel[int(0.08 / DT):]
    assert plateau.mean() == pytest.approx(v_nl, rel=0.01)
    assert np.ptp(plateau) < 0.04 * v_nl
    ap, ps = PHYSICAL_ACTUATOR.chamber.piston_area, PHYSICAL_ACTUATOR.valve.supply_pressure
    p_load = (1e3 * ts.displacement + P.ce * ts.velocity) / ap
    assert plateau[-200:].mean() == pytest.approx(v_nl * math.sqrt(1 - p_load / ps), rel=5e-3)
    # saturated: twice the command gives the same motion
    _, vel2 = run_velocity(0.2, soft, 0.15)
    np.testing.assert_allclose(vel2, vel, rtol=1e-12)
    # the linear plant would far exceed the flow limit for the same command
    lin = LinearTransferSystem(ServoHydraulicParams(**{**P.__dict__, "ke": 1e3}), DT)
    lin_v = []
    for _ in range(200):
        lin.step(0.1)
        lin_v.append(lin.velocity)
    assert max(lin_v) > 3 * v_nl


def test_force_never_exceeds_supply_times_area():
    ts = PhysicalTransferSystem(dt=DT)
    cap = PHYSICAL_ACTUATOR.force_capacity
    forces = []
    t = np.arange(int(0.6 / DT)) * DT
    for ti in t:
        x, f = ts.step(0.03 * np.sign(np.sin(2 * np.pi * 2 * ti)))
        forces.append(f)
    forces = np.abs(forces)
    assert forces.max() <= cap * (1 + 1e-12)
    assert forces.max() >= 0.98 * cap  # the command asks for 36 kN: the force saturates
    assert ts.displacement < cap / P.ke * 1.05


def test_integral_action_removes_steady_state_error():
    act = PHYSICAL_ACTUATOR.with_controller(ki=20.0)
    ts = PhysicalTransferSystem(act, dt=DT)
    for _ in range(int(2.5 / DT)):
        x, _ = ts.step(1e-4)
    assert x == pytest.approx(P.gain * 1e-4, rel=2e-3)  # x -> g u with the integrator
    prop = PhysicalTransferSystem(dt=DT)
    for _ in range(int(1.0 / DT)):
        xp, _ = prop.step(1e-4)
    K = P.a1b0 / (P.b2 * P.a3 * P.ke)
    assert xp == pytest.approx(P.gain * 1e-4 * K / (1 + K), rel=2e-3)


def test_spool_never_exceeds_its_limit():
    ts = PhysicalTransferSystem(PHYSICAL_ACTUATOR.with_controller(current_limit=0.05), dt=DT)
    seen = 0.0
    for _ in range(400):
        ts.step(0.02)
        seen = max(seen, abs(ts.spool_position))
    assert seen == pytest.approx(PHYSICAL_ACTUATOR.valve.spool_limit)


def test_physical_substeps_converge_first_order_from_the_sub_rate_hold():
    """RK4 error is negligible; what changes with the sub-step is the servo-controller rate.

    The PID output is held over a sub-step (delay h/2), so responses differ by O(h): the
    8-vs-32 difference is three times the 16-vs-32 difference (h = dt/8, dt/16, dt/32).
    """
    u = 2e-3 * np.sin(2 * np.pi * 4 * np.arange(1200) * DT)
    runs = {}
    for m in (8, 16, 32):
        ts = PhysicalTransferSystem(dt=DT, substeps=m)
        runs[m] = np.array([ts.step(ui)[0] for ui in u])
    d8 = np.abs(runs[8] - runs[32]).max()
    d16 = np.abs(runs[16] - runs[32]).max()
    assert d8 / d16 == pytest.approx(3.0, rel=0.1)
    # a delay of (h8 - h32)/2 on a 4 Hz, 1.8 mm response bounds the difference
    assert d8 < 2 * np.pi * 4 * 1.8e-3 * (DT / 8 - DT / 32) / 2 * 1.2


def test_physical_vector_path_equals_scalar_path():
    one = PhysicalTransferSystem(dt=DT)
    acts = [PHYSICAL_ACTUATOR, PHYSICAL_ACTUATOR.with_controller(kp=1.0), PHYSICAL_ACTUATOR]
    three = PhysicalTransferSystem(acts, dt=DT)
    u = 5e-3 * np.sin(2 * np.pi * 3 * np.arange(600) * DT)
    for ui in u:
        x1, f1 = one.step(ui)
        x3, f3 = three.step(np.full(3, ui))
    assert x3[0] == pytest.approx(x1, rel=1e-12) and x3[2] == pytest.approx(x1, rel=1e-12)
    assert f3[0] == pytest.approx(f1, rel=1e-12)
    assert x3[1] != pytest.approx(x1, rel=1e-3)


def frame_specimen():
    m = np.diag([40.0, 30.0, 35.0])
    k = 1e6 * np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.2]])
    return Specimen(m, 1e-4 * k + 2.0 * m, k)


@pytest.mark.parametrize("amplitude", [1e-3, 3e-2])
def test_generated_float_step_equals_numpy_step(amplitude):
    """The two backends write the same equations two ways; 3e-2 m drives every saturation."""
    acts = [PHYSICAL_ACTUATOR, PHYSICAL_ACTUATOR.with_controller(ki=5.0, kd=1e-3),
            ServoHydraulicActuator.matched_to(P, supply_pressure=14e6, piston_area=6e-4)]
    runs = {}
    for backend in ("python", "numpy"):
        ts = PhysicalTransferSystem(acts, DT, specimen=frame_specimen(), backend=backend)
        t = np.arange(500) * DT
        u = amplitude * np.column_stack([np.sin(2 * np.pi * 5 * t), -np.sin(2 * np.pi * 3 * t), np.ones_like(t)])
        out = [ts.step(ui) for ui in u]
        runs[backend] = (np.array([o[0] for o in out]), np.array([o[1] for o in out]), ts.state)
    for a, b in zip(runs["python"], runs["numpy"]):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(b).max())
    if amplitude > 1e-2:
        caps = np.array([a.force_capacity for a in acts])
        assert np.any(np.abs(runs["python"][1]).max(axis=0) > 0.9 * caps)


def test_three_physical_actuators_on_frame_match_linear_small_signal():
    m = np.diag([40.0, 30.0, 35.0])
    k = 1e6 * np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.2]])
    spec = Specimen(m, 1e-4 * k + 2.0 * m, k)
    lin = LinearTransferSystem([P] * 3, DT, specimen=spec)
    phys = PhysicalTransferSystem([PHYSICAL_ACTUATOR] * 3, DT, specimen=spec)
    np.testing.assert_allclose(phys.linearised().Ad, lin.Ad, rtol=1e-9, atol=1e-12)
    t = np.arange(1200) * DT
    u = 1e-5 * np.column_stack([np.sin(2 * np.pi * 3 * t), np.sin(2 * np.pi * 7 * t), -np.sin(2 * np.pi * 2 * t)])
    xl = np.array([lin.step(ui)[0] for ui in u])
    xp = np.array([phys.step(ui)[0] for ui in u])
    assert np.abs(xp - xl).max() < 2e-3 * np.abs(xl).max()


def test_physical_bad_input():
    with pytest.raises(ValueError, match="substeps"):
        PhysicalTransferSystem(dt=DT, substeps=0)
    with pytest.raises(ValueError, match="backend"):
        PhysicalTransferSystem(dt=DT, backend="fortran")
    with pytest.raises(ValueError, match="supply_pressure"):
        ServoHydraulicActuator.matched_to(P, supply_pressure=-1.0)
    with pytest.raises(ValueError, match="specimen"):
        PhysicalTransferSystem([PHYSICAL_ACTUATOR] * 2, DT, specimen=P.specimen)
    with pytest.raises(ValueError, match="u must hold 2"):
        PhysicalTransferSystem([PHYSICAL_ACTUATOR] * 2, DT).step(np.zeros(3))
    with pytest.raises(ValueError, match="u must hold 2"):
        LinearTransferSystem([P] * 2, DT).step(np.zeros(3))
