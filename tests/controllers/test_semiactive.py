"""Semi-active laws: the clipping law's definition, the LQG design against Riccati solutions and
python-control's closed loop, command shaping against the driver's closed form, the inverse
damper model against the damper's steady force."""

import math

import control as ct
import numpy as np
import pytest
from scipy import linalg

from rths.controllers.semiactive import (
    ClippedOptimal,
    CommandShaping,
    InverseDamperForce,
    PassiveOff,
    PassiveOn,
    clip_current,
    design_clipped_optimal,
    design_desired_force,
    structure_measurements,
)
from rths.emulator.damper_transfer_system import MRDamperTransferSystem
from rths.emulator.mr_damper import LARGE_SCALE_DAMPER, CurrentDriver, MRDamper
from rths.structures.models import shear_building

DT = 1 / 1024
BUILDING = shear_building([49150.0] * 3, [10.32e6, 13.68e6, 13.68e6], 0.02)
GAMMA = np.array([1.0, 0.0, 0.0])


@pytest.mark.parametrize("fc, f, expected", [
    (10.0, 5.0, 2.5),     # same sign, |f_c| > |f|: more force wanted -> i_max
    (5.0, 10.0, 0.0),     # same sign, |f| > |f_c|: less force -> 0
    (-10.0, -5.0, 2.5),
    (-5.0, -10.0, 0.0),
    (10.0, -5.0, 0.0),    # opposite signs -> 0
    (-10.0, 5.0, 0.0),
    (10.0, 0.0, 0.0),     # H(0) = 0
])
def test_clipping_law_is_its_definition(fc, f, expected):
    """i = i_max H((f_c - f) f) (Dyke et al. 1996, eq. 6)."""
    assert clip_current(fc, f, 2.5) == expected


def test_lqr_and_kalman_gains_solve_their_riccati_equations():
    """K = R^-1 B_f^T P (CARE) and L = P_e C_y^T R_N^-1 (filter ARE), solved by scipy, not python-control."""
    lqg = design_desired_force(BUILDING.M, BUILDING.C, BUILDING.K, GAMMA, DT, q_drift=2.0)
    A, Bf, Bg, Cy, _ = lqg.plant
    T = np.eye(3) - np.eye(3, k=-1)
    Cz = np.hstack([T, np.zeros((3, 3))]) / 0.01
    Q, R = 2.0 * Cz.T @ Cz, np.array([[1e-10]])
    P = linalg.solve_continuous_are(A, Bf, Q, R)
    np.testing.assert_allclose(lqg.K, np.linalg.solve(R, Bf.T @ P), rtol=1e-6)
    w1 = math.sqrt(np.min(np.linalg.eigvals(np.linalg.solve(BUILDING.M, BUILDING.K)).real))
    RN = np.diag([1.0, 1.0, 1.0, w1 ** -4]) / 25.0
    Pe = linalg.solve_continuous_are(A.T, Cy.T, Bg @ Bg.T, RN)
    np.testing.assert_allclose(lqg.L, Pe @ Cy.T @ np.linalg.inv(RN), rtol=1e-6)
    # the separation principle: both closed loops are stable
    assert np.all(np.linalg.eigvals(A - Bf @ lqg.K).real < 0)
    assert np.all(np.linalg.eigvals(A - lqg.L @ Cy).real < 0)


def _discrete_plant(dt):
    """The building with its measurements and full state as outputs, zero-order hold at ``dt``."""
    lqg = design_desired_force(BUILDING.M, BUILDING.C, BUILDING.K, GAMMA, dt)
    A, Bf, Bg, Cy, Dy = lqg.plant
    C = np.vstack([Cy, np.eye(6)])
    D = np.vstack([np.column_stack([Dy, np.zeros(4)]), np.zeros((6, 2))])
    plant = ct.c2d(ct.ss(A, np.hstack([Bf, Bg]), C, D), dt, method="zoh")
    return lqg, plant


def test_desired_force_loop_equals_python_control_closed_loop():
    """The controller stepped in a loop with an ideal damper (f = f_c) against control.interconnect."""
    lqg, plant = _discrete_plant(DT)
    P = ct.ss(plant.A, plant.B, plant.C, plant.D, DT, inputs=["f", "ag"],
              outputs=[f"y{i}" for i in range(4)] + [f"s{i}" for i in range(6)], name="plant")
    K = ct.ss(lqg.A, lqg.B, lqg.C, lqg.D, DT, inputs=[f"y{i}" for i in range(4)] + ["f"], outputs=["fc"],
              name="lqg")
    ident = ct.ss([], [], [], [[1.0]], DT, inputs="fc", outputs="f", name="damper")
    loop = ct.interconnect([P, K, ident], inplist=["ag"], outlist=["f"] + [f"s{i}" for i in range(6)])
    rng = np.random.default_rng(0)
    n = 600
    ag = rng.normal(0.0, 1.0, n)
    resp = ct.forced_response(loop, T=np.arange(n) * DT, U=ag)
    # the same loop, by hand: measurements from the plant state, f_c from the controller
    lqg.reset()
    s = np.zeros(6)
    f_hist = []
    Ad, Bd, Cd, Dd = plant.A, plant.B, plant.C, plant.D
    for k in range(n):
        f = float(lqg._c @ lqg.xi)  # strictly proper: f_c[k] needs no input of step k
        y = Cd[:4] @ s + Dd[:4, 0] * f
        assert lqg.step(y, f) == pytest.approx(f, rel=1e-12, abs=1e-9)
        f_hist.append(f)
        s = Ad @ s + Bd @ np.array([f, ag[k]])
    np.testing.assert_allclose(f_hist, resp.outputs[0], rtol=1e-9, atol=1e-6 * np.max(np.abs(f_hist)))


def test_lqg_loop_reduces_the_h2_norm_from_ground_motion_to_drifts():
    lqg, plant = _discrete_plant(DT)
    A, Bf, Bg, _, _ = lqg.plant
    T = np.hstack([np.eye(3) - np.eye(3, k=-1), np.zeros((3, 3))])
    open_loop = ct.c2d(ct.ss(A, Bg, T, np.zeros((3, 1))), DT, method="zoh")
    P = ct.ss(plant.A, plant.B, plant.C, plant.D, DT, inputs=["f", "ag"],
              outputs=[f"y{i}" for i in range(4)] + [f"s{i}" for i in range(6)])
    K = ct.ss(lqg.A, lqg.B, lqg.C, lqg.D, DT, inputs=[f"y{i}" for i in range(4)] + ["f"], outputs=["fc"])
    closed = ct.interconnect([P, K, ct.ss([], [], [], [[1.0]], DT, inputs="fc", outputs="f")],
                             inplist=["ag"], outlist=[f"s{i}" for i in range(6)])
    drifts = ct.ss(closed.A, closed.B, T @ closed.C, T @ closed.D, DT)
    assert ct.norm(drifts, 2) < 0.5 * ct.norm(open_loop, 2)


def test_clipped_optimal_clips_its_desired_force():
    law = design_clipped_optimal(BUILDING.M, BUILDING.C, BUILDING.K, GAMMA, DT, 2.5)
    ref = design_desired_force(BUILDING.M, BUILDING.C, BUILDING.K, GAMMA, DT)
    rng = np.random.default_rng(1)
    for _ in range(200):
        y, f = rng.normal(0, 1, 4), rng.normal(0, 5e4)
        i = law.step(y, f)
        assert law.desired_force == pytest.approx(ref.step(y, f))
        assert i == clip_current(law.desired_force, f, 2.5)
    cy, dy = structure_measurements(BUILDING.M, BUILDING.C, BUILDING.K, GAMMA)
    assert cy.shape == (4, 6) and dy[0] == pytest.approx(-1 / 49150.0)


def test_command_shaping_reaches_the_target_in_the_fewest_steps():
    """Over-driving at the range until the last step, which lands on the target; the driver's own
    closed form gives the step count, and the emulated driver follows the prediction exactly."""
    tau, rated, rng_a = 0.025, 2.5, 5.0
    driver = CurrentDriver(tau, rated, rng_a)
    target = [rated]

    class Target:
        def reset(self):
            pass

        def step(self):
            return target[0]

    shaper = CommandShaping(Target(), driver, DT)
    ts = MRDamperTransferSystem(dt=DT, driver=driver)
    rise = math.ceil(tau * math.log(rng_a / (rng_a - rated)) / DT)   # 5 (1 - e^-t/tau) = 2.5
    sps, currents = [], []
    for _ in range(40):
        sp = shaper.step()
        ts.set_current_command(sp)
        ts.step(0.0)
        sps.append(sp)
        currents.append(ts.current)
        assert shaper.predicted_current == pytest.approx(ts.current, abs=1e-12)
    assert sps[: rise - 1] == [rng_a] * (rise - 1)
    assert currents[rise - 1] == pytest.approx(rated) and currents[rise - 2] < rated
    assert sps[-1] == pytest.approx(rated)
    # back-driving to zero: reversed set-points, then exactly zero
    target[0] = 0.0
    fall = math.ceil(tau * math.log((rated + rng_a) / rng_a) / DT)
    sps = [shaper.step() for _ in range(30)]
    assert sps[: fall - 1] == [-rng_a] * (fall - 1)
    assert shaper.predicted_current == 0.0 and sps[-1] == 0.0
    assert max(abs(v) for v in sps) <= rng_a
    # without shaping the same rise takes 3 tau to 95 %
    assert rise * DT < 0.3 * 3 * tau


def test_inverse_damper_force_recovers_the_current_of_a_steady_force():
    inv = InverseDamperForce(LARGE_SCALE_DAMPER, 2.5, points=501)
    for current in (0.3, 1.0, 2.2):
        for v in (0.05, -0.3):
            f = LARGE_SCALE_DAMPER.steady_force(v, current)
            assert inv.step(f, v) == pytest.approx(current, abs=0.01)
    assert inv.step(1.0, 0.1) == 0.0  # below the passive-off force
    held = inv.step(5e4, 0.1)
    assert inv.step(-5e4, 0.1) == held  # reversing: hold
    assert inv.step(5e4, 1e-4) == held  # below the yield velocity: hold
    # the damper model itself at that current settles on the desired force
    d = MRDamper(LARGE_SCALE_DAMPER, CurrentDriver(0.025, 2.5, 5.0), DT, substeps=2)
    d.set_current_command(inv.step(1.2e5, 0.1))
    d.reset()
    d._v = 0.1
    for k in range(1, 1500):
        f = d.step(0.1 * k * DT, 0.1)
    assert f == pytest.approx(1.2e5, rel=0.01)


def test_passive_laws_and_bad_input():
    assert PassiveOff().step(None, 1e5) == 0.0
    assert PassiveOn(2.5).step(None, 0.0) == 2.5
    with pytest.raises(ValueError, match="current"):
        PassiveOn(-1.0)
    with pytest.raises(ValueError, match="gamma"):
        design_desired_force(BUILDING.M, BUILDING.C, BUILDING.K, [1.0, 0.0], DT)
    with pytest.raises(ValueError, match="q_drift"):
        design_desired_force(BUILDING.M, BUILDING.C, BUILDING.K, GAMMA, DT, q_drift=0.0)
    with pytest.raises(ValueError, match="regulated"):
        design_desired_force(BUILDING.M, BUILDING.C, BUILDING.K, GAMMA, DT, regulated="velocity")
    with pytest.raises(ValueError, match="DesiredForceLQG"):
        ClippedOptimal("lqg", 2.5)
    with pytest.raises(ValueError, match="range_fraction"):
        CommandShaping(PassiveOff(), CurrentDriver(), DT, range_fraction=2.0)
