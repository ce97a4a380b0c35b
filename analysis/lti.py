"""The benchmark RTHS loop as one linear time-invariant system, built with python-control.

With sensor noise and quantisation off, the virtual RTHS benchmark loop is LTI: the numerical
substructure discretised by RK4, the transfer system discretised exactly (zero-order hold), and a
linear controller.  This module builds that closed loop from its parts with
:func:`control.interconnect`, independently of the step-by-step code in :mod:`rths.sites` and
:mod:`rths.emulator`.  It serves three purposes: validating the lockstep loop to round-off,
giving a speed baseline (:func:`control.forced_response`), and stability analysis of the
control-structure interaction (closed-loop poles).
"""

from __future__ import annotations

import control
import numpy as np

from rths.structures.response import first_order_form


def rk4_discrete(A: np.ndarray, B_ramp: np.ndarray, B_held: np.ndarray, dt: float):
    """One classic RK4 step of ``x' = A x + B_ramp w(t) + B_held r`` as matrices.

    ``w`` is linear between ``w_k`` and ``w_k+1``; ``r`` is held.  Returns ``(Phi, G0, G1, Gh)``
    with ``x_k+1 = Phi x_k + G0 w_k + G1 w_k+1 + Gh r_k``.  Derived by applying the RK4 stages
    (Runge 1895, Kutta 1901) to the unit vectors, which is exact for a linear system.
    """
    n = len(A)
    m = B_ramp.shape[1]
    q = B_held.shape[1]

    def step(x, w0, w1, r):
        wm = 0.5 * (w0 + w1)
        k1 = A @ x + B_ramp @ w0 + B_held @ r
        k2 = A @ (x + 0.5 * dt * k1) + B_ramp @ wm + B_held @ r
        k3 = A @ (x + 0.5 * dt * k2) + B_ramp @ wm + B_held @ r
        k4 = A @ (x + dt * k3) + B_ramp @ w1 + B_held @ r
        return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    zx, zw, zr = np.zeros(n), np.zeros(m), np.zeros(q)
    Phi = np.column_stack([step(e, zw, zw, zr) for e in np.eye(n)])
    G0 = np.column_stack([step(zx, e, zw, zr) for e in np.eye(m)])
    G1 = np.column_stack([step(zx, zw, e, zr) for e in np.eye(m)])
    Gh = np.column_stack([step(zx, zw, zw, e) for e in np.eye(q)])
    return Phi, G0, G1, Gh


def benchmark_plant(params) -> control.StateSpace:
    """Continuous transfer system of the benchmark (Silva et al. 2020) from its blocks (input ``u``; outputs ``x``, ``f``).

    Servo-valve ``Q = a1b0/(s^2 + b1 s + b2) (g u - x)``; chamber ``f' = Q - a3 f - a2 x'``;
    specimen ``me x'' + ce x' + ke x = f``.
    """
    p = params
    valve = control.tf2ss(control.tf([p.a1b0], [1.0, p.b1, p.b2]), inputs="e", outputs="Q", name="valve")
    chamber = control.ss([[-p.a3]], [[1.0, -p.a2]], [[1.0]], [[0.0, 0.0]],
                         inputs=["Q", "v"], outputs="f", name="chamber")
    specimen = control.ss([[0.0, 1.0], [-p.ke / p.me, -p.ce / p.me]], [[0.0], [1.0 / p.me]],
                          np.eye(2), np.zeros((2, 1)), inputs="f", outputs=["x", "v"], name="specimen")
    error = control.summing_junction(inputs=["gu", "-x"], output="e", name="error")
    gain = control.ss([], [], [], [[p.gain]], inputs="u", outputs="gu", name="gain")
    return control.interconnect([gain, error, valve, chamber, specimen], inputs="u", outputs=["x", "f"])


def numerical_substructure(case, dt: float) -> control.StateSpace:
    """RK4-discretised numerical substructure of a benchmark case.

    Inputs ``ag0, ag1`` (ground acceleration at both ends of the step) and ``fm`` (measured force,
    held); outputs the three floor displacements ``x1, x2, x3``.
    """
    num = case.partition.numerical
    Bp = -(case.partition.reference.M @ case.iota)[:, None]
    A, B_ag = first_order_form(num.M, num.C, num.K, Bp)
    _, B_f = first_order_form(num.M, num.C, num.K, -case.partition.Gamma)
    Phi, G0, G1, Gh = rk4_discrete(A, B_ag, B_f, dt)
    n = num.ndof
    Cx = np.hstack([np.eye(n), np.zeros((n, n))])
    return control.ss(Phi, np.hstack([G0, G1, Gh]), Cx, np.zeros((n, 3)), dt,
                      inputs=["ag0", "ag1", "fm"], outputs=[f"x{i + 1}" for i in range(n)], name="structure")


def pi_lead(dt: float, lead: bool = True) -> list:
    """The benchmark controller ``u = Gc (Gt xd - xm)``, Tustin-discretised with python-control."""
    s = control.tf("s")
    Gc = control.sample_system(2 + 95 / s, dt, method="tustin")
    Gt = (control.sample_system(50.8316 * (s + 168.6) / (s + 8570.3973), dt, method="tustin") if lead
          else control.tf([1], [1], dt))
    gt = control.tf2ss(Gt, inputs="x1", outputs="ref", name="lead")
    err = control.summing_junction(inputs=["ref", "-xm"], output="err", dt=dt, name="sum")
    gc = control.tf2ss(Gc, inputs="err", outputs="u", name="pi")
    return [gt, err, gc]


def benchmark_loop(case, params, dt: float, controller: str = "pi-lead") -> control.StateSpace:
    """Closed RTHS loop of a benchmark case: inputs ``ag0, ag1``; outputs ``x1..x3, xm, fm, u``.

    ``controller`` is ``"pi-lead"``, ``"pi"`` (no lead) or ``"none"``.
    """
    plant = control.sample_system(benchmark_plant(params), dt, method="zoh")
    plant = control.ss(plant.A, plant.B, plant.C, plant.D, dt, inputs="u", outputs=["xm", "fm"], name="plant")
    structure = numerical_substructure(case, dt)
    if controller == "none":
        ctrl = [control.ss([], [], [], [[1.0]], dt, inputs="x1", outputs="u", name="none")]
    elif controller in ("pi-lead", "pi"):
        ctrl = pi_lead(dt, lead=controller == "pi-lead")
    else:
        raise ValueError(f"controller {controller!r} has no LTI model here; use pi-lead, pi or none")
    return control.interconnect([structure, plant, *ctrl], inputs=["ag0", "ag1"],
                                outputs=["x1", "x2", "x3", "xm", "fm", "u"], dt=dt)


def simulate_loop(loop: control.StateSpace, ag: np.ndarray) -> dict:
    """Run :func:`control.forced_response` on the closed loop for a sampled ground motion."""
    ag = np.asarray(ag, dtype=float)
    U = np.vstack([ag, np.concatenate([ag[1:], ag[-1:]])])
    T = np.arange(len(ag)) * loop.dt
    resp = control.forced_response(loop, T, U)
    y = np.atleast_2d(resp.outputs)
    return {name: y[i] for i, name in enumerate(["x1", "x2", "x3", "xm", "fm", "u"])}
