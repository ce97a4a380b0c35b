"""Semi-active control of an MR damper: the laws that compute the damper's current command.

A semi-active device cannot be commanded a force: only its current, which changes how much force
the motion of the structure produces.  The laws here run in the numerical site of a hybrid test,
once per step, and return the current set-point sent to the damper's driver with the trial
(``ExperimentalSite.set_trial(..., aux=[i])``):

* :class:`PassiveOff`, :class:`PassiveOn`: constant currents (0 and the rating), the passive
  baselines of Dyke, Spencer, Sain & Carlson (1996).
* :class:`ClippedOptimal`: Dyke et al. (1996).  An H2/LQG controller designed for the linear
  structure with the damper force as its control input (:func:`design_desired_force`) gives a
  desired force ``f_c`` from the measured responses and the measured damper force; the current
  is switched by the clipping law ``i = i_max H((f_c - f) f)``: the maximum when the damper's
  force ``f`` should grow in magnitude toward ``f_c``, zero otherwise.
* :class:`CommandShaping`: over-driving and back-driving (Jiang & Christenson 2012; used in the
  RTHS of Friedman et al. 2014).  The driver's current lags its set-point with a time constant
  of tens of ms; a set-point beyond the target (up to the driver's range) makes the current rise
  faster, a reversed one makes it fall faster.  The law keeps a model of the driver
  (:class:`~rths.emulator.mr_damper.CurrentDriver`) and sends each step the set-point that brings
  the predicted current to the target in the fewest steps: over-driving or back-driving while far,
  the target itself once there.  It wraps any law (its output is the target).
* :class:`InverseDamperForce`: force control of the damper (the force-tracking exercise): the
  current whose steady force at the present velocity equals the desired force, from the damper
  model's closed-form steady force-velocity relation.

All are step-interface objects (``reset()``, then ``step(...)`` once per sample), designed by
functions that return ready objects; pure numerics, no I/O.

Sign convention: ``f`` is the damper force as the load cell reads it, the force the damper
resists the first-storey drift with; it acts on the structure as ``-Gamma f`` (the restoring
force ``r`` of :class:`~rths.structures.substructure.IntegratedSubstructure`).

References
----------
.. [1] S. J. Dyke, B. F. Spencer Jr., M. K. Sain and J. D. Carlson, "Modeling and control of
   magnetorheological dampers for seismic response reduction", Smart Mater. Struct. 5(5),
   565-575, 1996 (clipped-optimal control, eq. 6; H2/LQG design, section 4).
.. [2] Z. Jiang and R. E. Christenson, "A fully dynamic magneto-rheological fluid damper model",
   Smart Mater. Struct. 21(6), 065002, 2012 (over-driving and back-driving).
.. [3] A. Friedman, S. J. Dyke, B. Phillips et al., "Large-scale real-time hybrid simulation for
   evaluation of advanced damping system performance", J. Struct. Eng. 141(6), 04014150, 2015.
.. [4] B. F. Spencer Jr., S. J. Dyke, M. K. Sain and J. D. Carlson, "Phenomenological model for
   magnetorheological dampers", J. Eng. Mech. 123(3), 230-238, 1997.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from scipy import signal

from rths.emulator.mr_damper import CurrentDriver, MRDamperParams

__all__ = [
    "SemiActiveLaw", "PassiveOff", "PassiveOn", "DesiredForceLQG", "design_desired_force",
    "structure_measurements", "ClippedOptimal", "design_clipped_optimal", "clip_current",
    "CommandShaping", "InverseDamperForce", "SEMIACTIVE_LAWS",
]


class SemiActiveLaw(ABC):
    """A semi-active law: ``i = step(y, f)`` once per step.

    ``y`` is the vector of structural measurements the law was designed for (see
    :func:`structure_measurements`), ``f`` the measured damper force (N); the return value is the
    current set-point (A).
    """

    #: name used in test definitions and result tables
    name: str = ""
    #: the damper force the law asked for at the last step (N); NaN for a law that asks for none
    desired_force: float = math.nan

    def reset(self) -> None:  # noqa: B027 - an optional hook
        """Back to the initial state."""

    @abstractmethod
    def step(self, y, f: float) -> float:
        """The current set-point (A) for this step."""


class PassiveOff(SemiActiveLaw):
    """Zero current: the damper's passive-off behaviour."""

    name = "passive_off"

    def step(self, y, f: float) -> float:
        return 0.0


class PassiveOn(SemiActiveLaw):
    """A constant current (the rating by default): the damper's passive-on behaviour."""

    name = "passive_on"

    def __init__(self, current: float) -> None:
        if not (math.isfinite(current) and current >= 0):
            raise ValueError(f"current must be a non-negative current in A, got {current!r}")
        self.current = float(current)

    def step(self, y, f: float) -> float:
        return self.current


def clip_current(f_c: float, f: float, i_max: float) -> float:
    """The clipping law ``i = i_max H((f_c - f) f)`` of Dyke et al. (1996, eq. 6).

    ``H`` is the Heaviside step with ``H(0) = 0``: no current when the damper carries no force.
    """
    return i_max if (f_c - f) * f > 0.0 else 0.0


# ---------------------------------------------------------------------------------------------
# the H2/LQG desired-force controller
# ---------------------------------------------------------------------------------------------
@dataclass
class DesiredForceLQG:
    """A designed LQG desired-force controller: ``f_c = step(y, f)`` (Dyke et al. 1996, §4).

    The discrete controller ``xi[k+1] = A xi[k] + B [y; f]``, ``f_c[k] = C xi[k] + D [y; f]``:
    a Kalman estimate of the structure's state from the measurements ``y`` and the known input
    ``f`` (the measured damper force), fed back with the LQR gain, discretised with a zero-order
    hold of its inputs.

    Attributes
    ----------
    A, B, C, D : ndarray
        The discrete controller.
    K : ndarray
        LQR gain on the structure's state ``[x; v]`` (continuous design).
    L : ndarray
        Kalman gain (continuous design).
    plant : tuple
        ``(A, B_f, B_g, C_y, D_y)`` of the structure model: state ``[x; v]``, inputs damper force
        and ground acceleration, outputs the measurements.
    dt : float
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    K: np.ndarray
    L: np.ndarray
    plant: tuple
    dt: float

    def __post_init__(self) -> None:
        self._c = self.C[0].copy()
        self._d = self.D[0].copy()
        self.reset()

    def reset(self) -> None:
        self.xi = np.zeros(self.A.shape[0])

    def step(self, y, f: float) -> float:
        """One step: measurements ``y`` and measured force ``f`` -> desired force ``f_c``."""
        u = np.append(np.asarray(y, dtype=float), f)
        fc = float(self._c @ self.xi + self._d @ u)
        self.xi = self.A @ self.xi + self.B @ u
        return fc

    def as_statespace(self):
        """The controller as a discrete ``control.StateSpace`` (inputs ``[y; f]``, output ``f_c``)."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, self.dt)


def structure_measurements(M, C, K, gamma) -> tuple[np.ndarray, np.ndarray]:
    """``(C_y, D_y)`` of the measurements ``y = [absolute floor accelerations; damper displacement]``.

    For ``M x'' + C x' + K x + gamma f = -M iota a_g`` in relative coordinates the absolute
    accelerations are ``x'' + iota a_g = -M^-1 (K x + C x' + gamma f)`` (no ground-acceleration
    term), the damper displacement is ``gamma^T x``: Dyke et al. (1996) measure these.

    Returns
    -------
    C_y : (n + 1, 2 n) array
        On the state ``[x; v]``.
    D_y : (n + 1,) array
        On the damper force ``f``.
    """
    M, C, K = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (M, C, K))
    g = np.asarray(gamma, dtype=float).reshape(-1)
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    cy = np.vstack([np.hstack([-Minv @ K, -Minv @ C]), np.concatenate([g, np.zeros(n)])])
    dy = np.concatenate([-Minv @ g, [0.0]])
    return cy, dy


def design_desired_force(M, C, K, gamma, dt: float, *, q_drift: float = 1.0, drift_scale: float = 0.01,
                         force_scale: float = 1.0e5, noise_ratio: float = 25.0,
                         regulated: str = "drift") -> DesiredForceLQG:
    """Design the H2/LQG desired-force controller of clipped-optimal control (Dyke et al. 1996).

    Structure ``M x'' + C x' + K x + gamma f = -M iota a_g`` with the damper force ``f`` as the
    control input.  LQR (``control.lqr``) on

        J = integral of  q_drift sum_j (d_j / drift_scale)^2 + (f / force_scale)^2,

    ``d_j`` the storey drifts; Kalman filter (``control.lqe``) with the ground acceleration as the
    process noise and the measurements of :func:`structure_measurements`, their noise intensity
    the ground motion's over ``noise_ratio`` (Dyke et al. use 25), in units of the floor
    accelerations for the accelerometers and of ``1/w_1^2`` of them for the displacement sensor
    (``w_1`` the first natural frequency), so that every sensor is about equally informative.
    The continuous estimator-regulator is discretised at ``dt`` with a zero-order hold of its
    inputs (``scipy.signal.cont2discrete``).

    Parameters
    ----------
    M, C, K : (n, n) arrays
        The structure without the damper.
    gamma : (n,) array
        Where the damper acts (1 at the first floor for a damper in the first storey).
    dt : float
        Step of the loop (s).
    q_drift, drift_scale, force_scale : float
        LQR weights: drifts in units of ``drift_scale`` (m), force in units of ``force_scale`` (N).
    noise_ratio : float
        Disturbance over measurement-noise intensity.
    """
    import control

    M, C, K = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (M, C, K))
    g = np.asarray(gamma, dtype=float).reshape(-1)
    n = M.shape[0]
    if g.shape != (n,):
        raise ValueError(f"gamma must have one entry per DOF ({n}), got shape {g.shape}")
    for name, value in (("dt", dt), ("q_drift", q_drift), ("drift_scale", drift_scale),
                        ("force_scale", force_scale), ("noise_ratio", noise_ratio)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive, got {value!r}")
    Minv = np.linalg.inv(M)
    Z, I = np.zeros((n, n)), np.eye(n)
    A = np.block([[Z, I], [-Minv @ K, -Minv @ C]])
    Bf = np.concatenate([np.zeros(n), -Minv @ g]).reshape(-1, 1)
    Bg = np.concatenate([np.zeros(n), -np.ones(n)]).reshape(-1, 1)
    cy, dy = structure_measurements(M, C, K, g)
    if regulated not in ("drift", "displacement"):
        raise ValueError(f"regulated must be 'drift' or 'displacement', got {regulated!r}")
    # storey drifts d = T x, T the first-difference matrix (storey j joins floors j-1 and j)
    T = np.eye(n) - np.eye(n, k=-1) if regulated == "drift" else np.eye(n)
    Cz = np.hstack([T, Z]) / drift_scale
    Q = q_drift * Cz.T @ Cz
    R = np.array([[1.0 / force_scale**2]])
    Kg, _, _ = control.lqr(A, Bf, Q, R)
    Kg = np.asarray(Kg)
    w1 = float(np.sqrt(np.min(np.linalg.eigvals(Minv @ K).real)))
    scales = np.concatenate([np.ones(n), [1.0 / w1**2]])
    RN = np.diag(scales**2) / noise_ratio
    Lg, _, _ = control.lqe(A, Bg, cy, np.array([[1.0]]), RN)
    Lg = np.asarray(Lg)
    # estimator s^' = (A - L C_y) s^ + [L, B_f - L D_y] [y; f];  f_c = -K s^
    Ae = A - Lg @ cy
    Be = np.hstack([Lg, Bf - Lg @ dy.reshape(-1, 1)])
    Ce = -Kg
    De = np.zeros((1, n + 2))
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((Ae, Be, Ce, De), dt, method="zoh")
    return DesiredForceLQG(Ad, Bd, Cd, Dd, Kg, Lg, (A, Bf, Bg, cy, dy), float(dt))


class ClippedOptimal(SemiActiveLaw):
    """Clipped-optimal control (Dyke et al. 1996): LQG desired force, clipped current.

    Parameters
    ----------
    desired : DesiredForceLQG
        From :func:`design_desired_force`.
    i_max : float
        The current commanded when the force must grow (A): the damper's rating.

    Attributes
    ----------
    desired_force : float
        ``f_c`` of the last step (N), for the record.
    """

    name = "clipped_optimal"

    def __init__(self, desired: DesiredForceLQG, i_max: float) -> None:
        if not isinstance(desired, DesiredForceLQG):
            raise ValueError("desired must be a DesiredForceLQG (from design_desired_force)")
        if not (math.isfinite(i_max) and i_max > 0):
            raise ValueError(f"i_max must be a positive current in A, got {i_max!r}")
        self.desired, self.i_max = desired, float(i_max)
        self.reset()

    def reset(self) -> None:
        self.desired.reset()
        self.desired_force = 0.0

    def step(self, y, f: float) -> float:
        self.desired_force = fc = self.desired.step(y, f)
        return clip_current(fc, f, self.i_max)


def design_clipped_optimal(M, C, K, gamma, dt: float, i_max: float, **lqg) -> ClippedOptimal:
    """A ready :class:`ClippedOptimal` law; ``lqg`` are the options of :func:`design_desired_force`."""
    return ClippedOptimal(design_desired_force(M, C, K, gamma, dt, **lqg), i_max)


# ---------------------------------------------------------------------------------------------
# command shaping
# ---------------------------------------------------------------------------------------------
class CommandShaping:
    """Over-driving and back-driving of the damper's current (Jiang & Christenson 2012).

    Wraps a law whose output is the *target* current and sends instead, each step, the set-point
    that brings the driver's predicted current to the target fastest: with the first-order driver
    ``i[k+1] = s + (i[k] - s) e``, ``e = exp(-dt / tau)``, the set-point reaching the target in one
    step is ``s = (target - i[k] e) / (1 - e)``; it is clipped to the driver's set-point range, so
    a large change over-drives (or back-drives) at the range for as many steps as it takes and the
    last step lands on the target.  The predicted current is advanced with the driver model (with
    its current limit); the target is clipped to the rating.

    Parameters
    ----------
    law : object with ``reset()`` and ``step(...) -> target current``
        The law being shaped (e.g. :class:`ClippedOptimal`).
    driver : CurrentDriver
        Model of the damper's driver (its time constant, rating and set-point range).
    dt : float
        Step (s).
    range_fraction : float
        Fraction of the driver's set-point range the shaping may use (1: all of it).

    Attributes
    ----------
    predicted_current : float
        The driver model's current after the last step (A).
    target : float
        The wrapped law's last output (A).
    """

    def __init__(self, law, driver: CurrentDriver, dt: float, range_fraction: float = 1.0) -> None:
        if not isinstance(driver, CurrentDriver):
            raise ValueError(f"driver must be a CurrentDriver, got {type(driver).__name__}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive step in seconds, got {dt!r}")
        if not 0 < range_fraction <= 1:
            raise ValueError(f"range_fraction must be in (0, 1], got {range_fraction!r}")
        self.law, self.driver, self.dt = law, driver, float(dt)
        self.name = f"{getattr(law, 'name', 'law')}_shaped"   # a law from outside rths may have no name
        self._e = math.exp(-self.dt / driver.time_constant)
        self._range = range_fraction * driver.setpoint_range
        self.reset()

    def reset(self) -> None:
        self.law.reset()
        self.predicted_current = 0.0
        self.target = 0.0

    def shape(self, target: float) -> float:
        """The set-point (A) for ``target`` from the predicted current; advances the prediction."""
        drv, e, rng = self.driver, self._e, self._range
        rated = drv.rated_current
        target = min(max(target, -rated), rated)
        i = self.predicted_current
        sp = (target - i * e) / (1.0 - e)
        sp = min(max(sp, -rng), rng)
        self.predicted_current = drv.current(i, sp, self.dt)
        return sp

    def step(self, *args, **kwargs) -> float:
        self.target = self.law.step(*args, **kwargs)
        return self.shape(self.target)

    def __getattr__(self, name):  # the wrapped law's records (e.g. desired_force)
        if name in ("law", "driver"):
            raise AttributeError(name)
        return getattr(self.law, name)


# ---------------------------------------------------------------------------------------------
# damper force control (the force-tracking exercise)
# ---------------------------------------------------------------------------------------------
class InverseDamperForce:
    """The current whose steady damper force at the present velocity is the desired force.

    The damper model's steady force at constant velocity ``v`` is closed form
    (:meth:`MRDamperParams.steady_force`, Spencer et al. 1997) and grows with the current, so it is
    inverted by interpolation over a grid of currents: ``i = F_ss^-1(|f_d|; v)``, zero below the
    passive-off force, the rating beyond the passive-on force.  Near a velocity reversal the
    steady relation says nothing (the force still carries the sign of the past motion, the
    hysteresis the Bouc-Wen variable ``z`` holds, and below the yield velocity
    ``alpha z_u / c1`` the steady force ``c1 v`` hardly depends on ``z``), so where the desired
    force and the velocity have opposite signs or ``|v|`` is below the rated current's yield
    velocity the last current is held.  ``step(f_d, v) -> i``.

    Parameters
    ----------
    params : MRDamperParams
        The damper model (``k0 = 0``).
    i_max : float
        Largest current (A).
    points : int
        Grid size over ``[0, i_max]``.
    """

    name = "inverse_model"

    def __init__(self, params: MRDamperParams, i_max: float, points: int = 101) -> None:
        if not isinstance(params, MRDamperParams):
            raise ValueError(f"params must be an MRDamperParams, got {type(params).__name__}")
        if not (math.isfinite(i_max) and i_max > 0):
            raise ValueError(f"i_max must be a positive current in A, got {i_max!r}")
        self.params, self.i_max = params, float(i_max)
        self._i = np.linspace(0.0, self.i_max, int(points))
        alpha, c0, c1, _, _ = params.at(self._i)
        self._fy = alpha * params.z_ultimate(self._i)   # yield force alpha z_u
        self._c0, self._c1 = c0, c1
        #: below this speed (m/s) the current is held: the yield velocity at ``i_max``
        self.hold_velocity = float(self._fy[-1] / c1[-1])
        self.reset()

    def reset(self) -> None:
        self.current = 0.0

    def step(self, f_desired: float, velocity: float) -> float:
        if f_desired * velocity <= 0.0 or abs(velocity) < self.hold_velocity:  # reversing: hold
            return self.current
        v = abs(velocity)
        c0, c1 = self._c0, self._c1
        # steady force over the grid (monotonic in the current)
        f = np.where(v * c1 <= self._fy, c1 * v, c1 * (self._fy + c0 * v) / (c0 + c1))
        self.current = float(np.interp(abs(f_desired), f, self._i))
        return self.current


#: The laws a test definition's ``[semiactive] law`` may name.
SEMIACTIVE_LAWS = ("passive-off", "passive-on", "clipped-optimal", "clipped-optimal-shaped")
