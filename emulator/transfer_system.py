"""Servo-hydraulic transfer systems with control-structure interaction (CSI).

A transfer system is everything between the command sent to the servo-controller and the
specimen's response: the inner-loop servo-controller (displacement feedback), the servo-valve,
the actuator chamber with its natural velocity feedback (Dyke, Spencer, Quast & Sain, "Role of
control-structure interaction in protective system design", J. Eng. Mech. 1995) and the
specimen, coupled through the actuator force (what the load cell measures).

Two configurations share the :class:`TransferSystem` step interface:

* :class:`LinearTransferSystem`: the plant of the virtual RTHS benchmark (Silva, Gomez,
  Maghareh, Dyke & Spencer, "Benchmark control problem for real-time hybrid simulation", MSSP
  2020; §2), an LTI system discretised exactly.
* :class:`PhysicalTransferSystem`: a nonlinear servo-hydraulic model (digital PID, spool
  dynamics and saturation, orifice flow from a finite supply pressure, oil compressibility,
  leakage) built from the components of :mod:`rths.emulator.servo`.

Benchmark equations, per actuator ``j`` (``u`` is the command in metres)::

    Q'' + b1 Q' + b2 Q = a1b0 (g u - x)        servo-controller + servo-valve
    f_e' = Q - a3 f_e - a2 x'                  actuator chamber with CSI
    M x'' + C x' + K x = f_e                   specimen

The released benchmark code multiplies the closed-loop output by ``gain = 1.0261``.  Here the
gain ``g`` scales the command instead; from rest the loop is linear, so the displacement response
is identical to the released code's output gain (and so is the force, which the code derives from
the same scaled loop).
"""

from __future__ import annotations

import math
import re
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from scipy.linalg import expm, matrix_balance

from .plant_params import BENCHMARK_PARAMS, ServoHydraulicParams
from .servo import ServoHydraulicActuator
from .specimen import Specimen

__all__ = [
    "ServoHydraulicParams",
    "BENCHMARK_PARAMS",
    "TransferSystem",
    "LinearTransferSystem",
    "PhysicalTransferSystem",
    "PHYSICAL_ACTUATOR",
    "as_param_list",
]


def as_param_list(params, kind) -> list:
    """Return ``params`` (one ``kind`` or a sequence of them) as a non-empty list."""
    items = [params] if isinstance(params, kind) else list(params)
    if not items or not all(isinstance(p, kind) for p in items):
        raise ValueError(
            f"params must be a {kind.__name__} or a non-empty sequence of them, got {params!r}"
        )
    return items


def _specimen_for(params_list, specimen: Specimen | None) -> Specimen:
    n = len(params_list)
    if specimen is None:
        return Specimen.diagonal(
            [p.me for p in params_list], [p.ce for p in params_list], [p.ke for p in params_list]
        )
    if not isinstance(specimen, Specimen):
        raise ValueError(f"specimen must be an rths.emulator.Specimen, got {type(specimen).__name__}")
    if specimen.n != n:
        raise ValueError(
            f"specimen has {specimen.n} DOFs but {n} actuator parameter sets were given: "
            "give one parameter set per actuator DOF"
        )
    return specimen


def _check_dt(dt: float) -> float:
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive sample period in seconds, got {dt!r}")
    return float(dt)


class TransferSystem(ABC):
    """A transfer system with the rths step interface.

    ``step(u)`` holds the command ``u`` (metres; float for one actuator, 1-D array for several)
    for one sample period ``dt`` and returns the true actuator displacement and force at the end
    of the sample.  Concrete classes keep no I/O: the CAN device node wraps them.

    Attributes
    ----------
    dt : float
        Sample period (s).
    n_actuators : int
        Number of actuators.
    """

    dt: float
    n_actuators: int

    @abstractmethod
    def reset(self) -> None:
        """Return to rest (all states zero)."""

    def auxiliary(self, aux) -> None:
        """Auxiliary commands for the coming samples (a semi-active device's current, ...).

        A transfer system with such a device overrides this; the others refuse it.
        """
        raise ValueError(f"{type(self).__name__} takes no auxiliary commands (aux = {list(aux)}): the test "
                         "sends a command to a device this setup does not have")

    @abstractmethod
    def step(self, u):
        """Advance one sample with command ``u`` held; return ``(x, f)``."""

    @property
    @abstractmethod
    def displacement(self):
        """True actuator displacement (m)."""

    @property
    @abstractmethod
    def force(self):
        """Actuator force (N), what the load cell measures."""

    @property
    @abstractmethod
    def velocity(self):
        """Actuator velocity (m/s)."""

    @property
    @abstractmethod
    def acceleration(self):
        """Actuator acceleration (m/s^2)."""

    @property
    @abstractmethod
    def state(self) -> np.ndarray:
        """A copy of the full state vector."""


class LinearTransferSystem(TransferSystem):
    """The benchmark's LTI servo-hydraulic plant, discretised exactly.

    The continuous state (for ``n`` actuators, each block of length ``n``) is
    ``[Q, Q', f_e, x, v]``.  The discretisation holds the command for one sample (zero-order
    hold) and is exact: ``[[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] dt)`` (Franklin, Powell &
    Workman, *Digital Control of Dynamic Systems*, 3rd ed., section 4.3), so one step is one small
    matrix-vector product (hand-unrolled for one actuator).  The augmented matrix is balanced
    before ``expm`` (its states span many orders of magnitude).

    Parameters
    ----------
    params : ServoHydraulicParams or sequence of them
        One parameter set per actuator (servo-valve and chamber may differ).  With one actuator and
        no ``specimen`` the specimen is ``(me, ce, ke)`` of ``params``.
    dt : float
        Sample period (s), 1/4096 for the benchmark.
    specimen : Specimen, optional
        The specimen at the actuator DOFs (``n x n``).  Defaults to uncoupled spring-masses from
        each parameter set's ``me, ce, ke``.

    Examples
    --------
    >>> ts = LinearTransferSystem(BENCHMARK_PARAMS, 1 / 4096)
    >>> x, f = ts.step(1e-3)
    """

    def __init__(
        self,
        params: ServoHydraulicParams | Sequence[ServoHydraulicParams] = BENCHMARK_PARAMS,
        dt: float = 1 / 4096,
        specimen: Specimen | None = None,
    ) -> None:
        self.params = as_param_list(params, ServoHydraulicParams)
        self.dt = _check_dt(dt)
        self.specimen = _specimen_for(self.params, specimen)
        self.n_actuators = n = len(self.params)
        A, B, _, _ = self.continuous_state_space()
        m = A.shape[0]
        aug = np.zeros((m + n, m + n))
        aug[:m, :m] = A * self.dt
        aug[:m, m:] = B * self.dt
        # The states span 20 orders of magnitude (Q ~ 1e13 x): balance by a diagonal similarity
        # (Parlett & Reinsch 1969) before expm, which takes the discretisation from ~1e-9 to
        # ~1e-15 relative accuracy.
        balanced, (scale, _) = matrix_balance(aug, permute=False, separate=True)
        phi = expm(balanced) * scale[:, None] / scale[None, :]
        #: discrete state matrix and input matrix (zero-order hold, exact)
        self.Ad = phi[:m, :m].copy()
        self.Bd = phi[:m, m:].copy()
        self._M = np.hstack([self.Ad, self.Bd])
        self._flat = tuple(self._M.ravel().tolist())
        self.reset()

    def continuous_state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Continuous-time ``(A, B, C, D)`` of the plant.

        States ``[Q, Q', f_e, x, v]`` and outputs ``[x, f_e, v, a]`` (each a block of
        ``n_actuators``); the input is the command ``u`` (m).  Build the same plant in
        python-control with ``control.ss(*ts.continuous_state_space())``.
        """
        n, p, sp = self.n_actuators, self.params, self.specimen
        d = lambda name: np.diag([getattr(q, name) for q in p])  # noqa: E731
        I, Z = np.eye(n), np.zeros((n, n))
        Minv = sp.M_inv
        A = np.block([
            [Z, I, Z, Z, Z],
            [-d("b2"), -d("b1"), Z, -d("a1b0"), Z],
            [I, Z, -d("a3"), Z, -d("a2")],
            [Z, Z, Z, Z, I],
            [Z, Z, Minv, -Minv @ sp.K, -Minv @ sp.C],
        ])
        B = np.vstack([Z, d("a1b0") @ d("gain"), Z, Z, Z])
        C = np.vstack([
            np.hstack([Z, Z, Z, I, Z]),
            np.hstack([Z, Z, I, Z, Z]),
            np.hstack([Z, Z, Z, Z, I]),
            A[4 * n:5 * n],
        ])
        D = np.zeros((4 * n, n))
        return A, B, C, D

    def reset(self) -> None:
        """Return to rest."""
        self._s = (0.0,) * 5
        self._z = np.zeros(5 * self.n_actuators + self.n_actuators)

    def step(self, u):
        """Hold ``u`` (m) for one sample; return true ``(x, f)`` at its end."""
        if self.n_actuators == 1:
            return self._step1(u)
        m = 5 * self.n_actuators
        if np.shape(u) not in ((), (self.n_actuators,)):
            raise ValueError(f"u must hold {self.n_actuators} commands (one per actuator), got shape {np.shape(u)}")
        z = self._z
        z[m:] = u
        z[:m] = self._M @ z
        n = self.n_actuators
        return z[3 * n:4 * n].copy(), z[2 * n:3 * n].copy()

    def _step1(self, u: float) -> tuple[float, float]:
        z0, z1, z2, z3, z4 = self._s
        (a00, a01, a02, a03, a04, b0, a10, a11, a12, a13, a14, b1, a20, a21, a22, a23, a24, b2,
         a30, a31, a32, a33, a34, b3, a40, a41, a42, a43, a44, b4) = self._flat
        x = a30 * z0 + a31 * z1 + a32 * z2 + a33 * z3 + a34 * z4 + b3 * u
        f = a20 * z0 + a21 * z1 + a22 * z2 + a23 * z3 + a24 * z4 + b2 * u
        self._s = (
            a00 * z0 + a01 * z1 + a02 * z2 + a03 * z3 + a04 * z4 + b0 * u,
            a10 * z0 + a11 * z1 + a12 * z2 + a13 * z3 + a14 * z4 + b1 * u,
            f,
            x,
            a40 * z0 + a41 * z1 + a42 * z2 + a43 * z3 + a44 * z4 + b4 * u,
        )
        return x, f

    @property
    def state(self) -> np.ndarray:
        """The state ``[Q, Q', f_e, x, v]`` (blocks of ``n_actuators``)."""
        if self.n_actuators == 1:
            return np.array(self._s)
        return self._z[: 5 * self.n_actuators].copy()

    def _block(self, k: int) -> np.ndarray:
        n = self.n_actuators
        return self.state[k * n:(k + 1) * n]

    @property
    def displacement(self):
        return self._s[3] if self.n_actuators == 1 else self._block(3)

    @property
    def force(self):
        return self._s[2] if self.n_actuators == 1 else self._block(2)

    @property
    def velocity(self):
        return self._s[4] if self.n_actuators == 1 else self._block(4)

    @property
    def acceleration(self):
        sp = self.specimen
        if self.n_actuators == 1:
            _, _, f, x, v = self._s
            return (f - sp.C[0, 0] * v - sp.K[0, 0] * x) / sp.M[0, 0]
        f, x, v = self._block(2), self._block(3), self._block(4)
        return sp.M_inv @ (f - sp.C @ v - sp.K @ x)


#: A physical actuator whose small-signal response is the benchmark plant (see
#: :meth:`ServoHydraulicActuator.matched_to` for the free choices).
PHYSICAL_ACTUATOR = ServoHydraulicActuator.matched_to(BENCHMARK_PARAMS)


class PhysicalTransferSystem(TransferSystem):
    """A nonlinear servo-hydraulic transfer system with CSI, integrated with fixed RK4 sub-steps.

    Per actuator: digital PID servo-controller evaluated once per sub-step (its output held over
    the sub-step), second-order spool with position limit, orifice flow
    ``Q = K_v x_v sqrt(P_s - sign(x_v) P_L)``, compressible chamber with leakage
    ``P_L' = (4 beta_e / V_t)(Q - A_p x' - C_l P_L)`` and cross-port relief at ``P_s``
    (Merritt, *Hydraulic Control Systems*, 1967; see :mod:`rths.emulator.servo`), all coupled
    through the specimen ``M x'' + C x' + K x = A_p P_L``.  The states are integrated with the
    classical fourth-order Runge-Kutta method at ``substeps`` sub-steps per sample; spool and
    pressure limits are applied after each sub-step.

    With the default :data:`PHYSICAL_ACTUATOR` (built by ``matched_to(BENCHMARK_PARAMS)``) the
    linearisation about rest is exactly the benchmark plant, so small commands reproduce
    :class:`LinearTransferSystem`; large ones show flow (velocity) saturation at
    ``K_v x_v,max sqrt(P_s) / A_p`` and a force bounded by ``P_s A_p``.

    Parameters
    ----------
    actuators : ServoHydraulicActuator or sequence of them
        One per actuator DOF.
    dt : float
        Sample period (s).
    specimen : Specimen, optional
        Specimen at the actuator DOFs; defaults to the benchmark spring-mass at every DOF
        (uncoupled).
    substeps : int
        RK4 sub-steps per sample (8 to 16 is ample: the fastest linearised mode, the oil column
        at 67 Hz, is resolved with ``omega h`` about 0.01 at 4096 Hz and 8 sub-steps).
    backend : {"auto", "python", "numpy"}
        ``"python"`` runs a float-only step generated for this system's size (unrolled over the
        actuators, zero coupling terms dropped; the fast one), ``"numpy"`` a vectorised step
        (the same equations written with arrays); ``"auto"`` picks ``"python"`` up to 8
        actuators.
    """

    _BACKENDS = ("auto", "python", "numpy")

    def __init__(
        self,
        actuators: ServoHydraulicActuator | Sequence[ServoHydraulicActuator] = PHYSICAL_ACTUATOR,
        dt: float = 1 / 4096,
        specimen: Specimen | None = None,
        substeps: int = 8,
        backend: str = "auto",
    ) -> None:
        self.actuators = as_param_list(actuators, ServoHydraulicActuator)
        self.dt = _check_dt(dt)
        n = self.n_actuators = len(self.actuators)
        if specimen is None:
            p = BENCHMARK_PARAMS
            specimen = Specimen.diagonal([p.me] * n, [p.ce] * n, [p.ke] * n)
        self.specimen = _specimen_for(self.actuators, specimen)
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps must be a positive integer (8 to 16), got {substeps!r}")
        if backend not in self._BACKENDS:
            raise ValueError(f"backend must be one of {self._BACKENDS}, got {backend!r}")
        self.substeps = substeps
        self.h = self.dt / substeps
        self.backend = ("python" if n <= 8 else "numpy") if backend == "auto" else backend
        col = lambda fn: np.array([fn(a) for a in self.actuators], dtype=float)  # noqa: E731
        self._k = {
            "w2": col(lambda a: a.valve.natural_frequency ** 2),
            "two_zw": col(lambda a: 2 * a.valve.damping * a.valve.natural_frequency),
            "ksv": col(lambda a: a.valve.spool_gain),
            "xvmax": col(lambda a: a.valve.spool_limit),
            "kv": col(lambda a: a.valve.flow_coefficient),
            "ps": col(lambda a: a.valve.supply_pressure),
            "ap": col(lambda a: a.chamber.piston_area),
            "cp": col(lambda a: a.chamber.pressure_gain),
            "cl": col(lambda a: a.chamber.leakage),
            "kp": col(lambda a: a.controller.kp),
            "ki": col(lambda a: a.controller.ki),
            "kd": col(lambda a: a.controller.kd),
            "tf": col(lambda a: a.controller.derivative_filter),
            "g": col(lambda a: a.controller.command_gain),
            "imax": col(lambda a: a.controller.current_limit),
        }
        sp = self.specimen
        #: specimen coupling: a = MA pl - MC v - MK x
        self._MA = sp.M_inv * self._k["ap"][None, :]
        self._MC = sp.M_inv @ sp.C
        self._MK = sp.M_inv @ sp.K
        if self.backend == "python":
            self._fast = _compile_physical_step(self)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Return to rest (spool centred, zero pressure, specimen at rest, PID cleared)."""
        n = self.n_actuators
        self._sv = [0.0] * (5 * n)  # blocks xv, xv', P_L, x, v
        self._pv = [0.0] * (3 * n)  # blocks integral, previous error, filtered derivative

    @property
    def state(self) -> np.ndarray:
        """``[x_v, x_v', P_L, x, v]`` (blocks of ``n_actuators``)."""
        return np.array(self._sv)

    def _row(self, k: int):
        n = self.n_actuators
        return self._sv[k] if n == 1 else np.array(self._sv[k * n:(k + 1) * n])

    @property
    def displacement(self):
        return self._row(3)

    @property
    def force(self):
        return self._row(2) * (self._k["ap"][0] if self.n_actuators == 1 else self._k["ap"])

    @property
    def velocity(self):
        return self._row(4)

    @property
    def load_pressure(self):
        """Load pressure ``P_L`` (Pa)."""
        return self._row(2)

    @property
    def spool_position(self):
        """Spool position ``x_v`` (m)."""
        return self._row(0)

    @property
    def acceleration(self):
        s = np.array(self._sv).reshape(5, self.n_actuators)
        a = self._MA @ s[2] - self._MC @ s[4] - self._MK @ s[3]
        return float(a[0]) if self.n_actuators == 1 else a

    def linearised(self) -> LinearTransferSystem:
        """The benchmark-form LTI plant of this system linearised about rest (same ``dt``, specimen).

        Differs from this system only by the nonlinearities and by the sub-rate hold of the
        servo-controller output (a delay of half a sub-step).
        """
        sp = self.specimen
        params = [a.linearised(float(sp.M[j, j]), float(sp.K[j, j]), float(sp.C[j, j]))
                  for j, a in enumerate(self.actuators)]
        return LinearTransferSystem(params, self.dt, specimen=sp)

    # ------------------------------------------------------------------- step
    def step(self, u):
        """Hold ``u`` (m) for one sample; return true ``(x, f)`` at its end."""
        n = self.n_actuators
        if n == 1:
            if self.backend == "python":
                return self._fast(self, float(u))
            x, f = self._step_numpy(np.array([float(u)]))
            return float(x[0]), float(f[0])
        if np.shape(u) not in ((), (n,)):
            raise ValueError(f"u must hold {n} commands (one per actuator), got shape {np.shape(u)}")
        if self.backend == "python":
            us = [float(u)] * n if np.ndim(u) == 0 else [float(v) for v in u]
            x, f = self._fast(self, *us)
            return np.array(x), np.array(f)
        return self._step_numpy(np.broadcast_to(np.asarray(u, dtype=float), (n,)))

    def _rates(self, s: np.ndarray, i: np.ndarray) -> np.ndarray:
        k = self._k
        xv, vv, pl, x, v = s
        xc = np.clip(xv, -k["xvmax"], k["xvmax"])
        dp = k["ps"] - np.where(xc >= 0, pl, -pl)
        q = k["kv"] * xc * np.sign(dp) * np.sqrt(np.abs(dp))
        return np.stack([
            vv,
            k["w2"] * (k["ksv"] * i - xv) - k["two_zw"] * vv,
            k["cp"] * (q - k["ap"] * v - k["cl"] * pl),
            v,
            self._MA @ pl - self._MC @ v - self._MK @ x,
        ])

    def _step_numpy(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, h, n = self._k, self.h, self.n_actuators
        s = np.array(self._sv).reshape(5, n)
        integ, eprev, deriv = np.array(self._pv).reshape(3, n)
        r = k["g"] * u
        for _ in range(self.substeps):
            e = r - s[3]
            deriv = (k["tf"] * deriv + k["kd"] * (e - eprev)) / (k["tf"] + h)
            eprev = e
            trial = integ + k["ki"] * h * e
            raw = k["kp"] * e + trial + deriv
            i = np.clip(raw, -k["imax"], k["imax"])
            integ = np.where(raw == i, trial, integ)
            k1 = self._rates(s, i)
            k2 = self._rates(s + 0.5 * h * k1, i)
            k3 = self._rates(s + 0.5 * h * k2, i)
            k4 = self._rates(s + h * k3, i)
            s = s + (h / 6.0) * (k1 + 2 * (k2 + k3) + k4)
            over = np.abs(s[0]) > k["xvmax"]
            s[0] = np.clip(s[0], -k["xvmax"], k["xvmax"])
            s[1] = np.where(over, 0.0, s[1])
            s[2] = np.clip(s[2], -k["ps"], k["ps"])
        self._sv = s.ravel().tolist()
        self._pv = np.concatenate([integ, eprev, deriv]).tolist()
        return s[3].copy(), k["ap"] * s[2]


def _compile_physical_step(ts: PhysicalTransferSystem):
    """Generate a float-only step for ``ts`` (unrolled over actuators, zero couplings dropped).

    Returns ``fast(self, u0, ..., u{n-1}) -> (x, f)`` (floats for one actuator, lists for
    several) that reads and writes ``self._sv`` and ``self._pv``; the same equations as
    :meth:`PhysicalTransferSystem._step_numpy`, which the tests compare it with.
    """
    n, k = ts.n_actuators, ts._k
    env = {"sqrt": math.sqrt, "range": range}
    for name, values in k.items():
        for j, value in enumerate(values):
            env[f"{name}_{j}"] = float(value)
    for j in range(n):
        env[f"kih_{j}"] = float(k["ki"][j]) * ts.h
    terms = {}
    for tag, mat, var, sign in (("MA", ts._MA, "pl", "+"), ("MC", ts._MC, "v", "-"), ("MK", ts._MK, "x", "-")):
        for j in range(n):
            for m in range(n):
                if mat[j, m] != 0.0:
                    env[f"{tag}_{j}_{m}"] = float(mat[j, m])
                    terms.setdefault(j, []).append(f" {sign} {tag}_{j}_{m} * S{var}{m}")
    blocks = ("xv", "vv", "pl", "x", "v")
    state_names = [f"{b}{j}" for b in blocks for j in range(n)]
    pid_names = [f"{b}{j}" for b in ("I", "E", "D") for j in range(n)]
    us = ", ".join(f"u{j}" for j in range(n))
    L = [f"def fast(self, {us}):"]
    L.append(f"    {', '.join(state_names)}, = self._sv")
    L.append(f"    {', '.join(pid_names)}, = self._pv")
    L.append("    h = " + repr(ts.h) + "; h2 = 0.5 * h; h6 = h / 6.0")
    for j in range(n):
        L.append(f"    r{j} = g_{j} * u{j}")
    L.append(f"    for _ in range({ts.substeps}):")
    body = []
    for j in range(n):
        body += [
            f"e{j} = r{j} - x{j}",
            f"D{j} = (tf_{j} * D{j} + kd_{j} * (e{j} - E{j})) / (tf_{j} + h)",
            f"E{j} = e{j}",
            f"t{j} = I{j} + kih_{j} * e{j}",
            f"i{j} = kp_{j} * e{j} + t{j} + D{j}",
            f"if i{j} > imax_{j}: i{j} = imax_{j}",
            f"elif i{j} < -imax_{j}: i{j} = -imax_{j}",
            f"else: I{j} = t{j}",
        ]
    for stage, (prev, c) in enumerate(((None, None), ("k1", "h2"), ("k2", "h2"), ("k3", "h")), start=1):
        for b in blocks:
            for j in range(n):
                if prev is None:
                    body.append(f"S{b}{j} = {b}{j}")
                else:
                    body.append(f"S{b}{j} = {b}{j} + {c} * {prev}{b}{j}")
        for j in range(n):
            kk = f"k{stage}"
            coupling = "".join(terms.get(j, []))
            body += [
                f"c = Sxv{j}",
                f"if c > xvmax_{j}: c = xvmax_{j}",
                f"elif c < -xvmax_{j}: c = -xvmax_{j}",
                f"dp = ps_{j} - Spl{j} if c >= 0.0 else ps_{j} + Spl{j}",
                f"q = kv_{j} * c * (sqrt(dp) if dp >= 0.0 else -sqrt(-dp))",
                f"{kk}xv{j} = Svv{j}",
                f"{kk}vv{j} = w2_{j} * (ksv_{j} * i{j} - Sxv{j}) - two_zw_{j} * Svv{j}",
                f"{kk}pl{j} = cp_{j} * (q - ap_{j} * Sv{j} - cl_{j} * Spl{j})",
                f"{kk}x{j} = Sv{j}",
                f"{kk}v{j} = 0.0{coupling}" if not coupling.startswith(" + ") else f"{kk}v{j} = {coupling[3:]}",
            ]
    for b in blocks:
        for j in range(n):
            body.append(f"{b}{j} += h6 * (k1{b}{j} + 2.0 * (k2{b}{j} + k3{b}{j}) + k4{b}{j})")
    for j in range(n):
        body += [
            f"if xv{j} > xvmax_{j}: xv{j} = xvmax_{j}; vv{j} = 0.0",
            f"elif xv{j} < -xvmax_{j}: xv{j} = -xvmax_{j}; vv{j} = 0.0",
            f"if pl{j} > ps_{j}: pl{j} = ps_{j}",
            f"elif pl{j} < -ps_{j}: pl{j} = -ps_{j}",
        ]
    L += ["        " + line for line in body]
    L.append(f"    self._sv = [{', '.join(state_names)}]")
    L.append(f"    self._pv = [{', '.join(pid_names)}]")
    if n == 1:
        L.append("    return x0, ap_0 * pl0")
    else:
        L.append(f"    return [{', '.join(f'x{j}' for j in range(n))}], "
                 f"[{', '.join(f'ap_{j} * pl{j}' for j in range(n))}]")
    source = "\n".join(L) + "\n"
    # constants become literals (LOAD_CONST is faster than a global lookup); repr is exact
    consts = {name: value for name, value in env.items() if isinstance(value, float)}
    source = re.sub(r"\b[A-Za-z]\w*_\d+(?:_\d+)?\b",
                    lambda m: f"({consts[m.group(0)]!r})" if m.group(0) in consts else m.group(0), source)
    exec(compile(source, f"<rths physical step n={n}>", "exec"), env)  # noqa: S102
    fast = env["fast"]
    fast.source = source
    return fast
