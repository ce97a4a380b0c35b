"""The magnetorheological (MR) damper: modified Bouc-Wen model with current-dependent parameters.

The phenomenological model of Spencer, Dyke, Sain & Carlson (1997) writes the damper force as::

    F  = c1 y' + k1 (x - x0)
    z' = -gamma |x' - y'| z |z|^(n-1) - beta (x' - y') |z|^n + A (x' - y')
    y' = (alpha z + c0 x' + k0 (x - y)) / (c0 + c1)

with ``x`` the piston displacement, ``y`` the internal displacement of the model's dashpot
``c1`` and ``z`` the evolutionary (Bouc-Wen) variable; ``z`` has the unit of a displacement.
``alpha``, ``c0``, ``c1`` (and here ``beta``, ``gamma``) depend on the coil current ``i``.

The coil is fed by a *current driver*: its current follows the commanded set-point with
first-order dynamics of time constant ``tau`` (Yang, Spencer, Jung & Carlson 2004 model the
driver of a 20-t damper so), and the driver limits the current to its rating.  Set-points beyond
the rating (over-driving) or of the opposite sign (back-driving) change only how fast the current
gets where it is going: the command shaping of Jiang & Christenson (2012) that
:mod:`rths.controllers.semiactive` implements.  The MR effect depends on the field magnitude, so
the parameters are functions of ``|i|``.

Two parameter sets are shipped, converted to SI:

* :data:`LAB_DAMPER`: a small laboratory damper (about 1 kN at 1 A), the current-dependent fit
  ``alpha(i) = -38.152 i^2 + 41.508 i + 15.221`` N/mm and so on, valid over 0-1 A.
* :data:`LARGE_SCALE_DAMPER`: a 200-kN-class damper, ``X(i) = X_b + (X_a - X_b) exp(-X_c |i|)``
  with ``alpha`` 0.11 -> 0.55 kN/mm, ``c0`` 0.080 -> 0.32 kN s/mm, ``c1`` 3.0 -> 15.0 kN s/mm,
  ``beta = gamma`` 0.05 -> 0.002 mm^-2, ``A = 300``, ``n = 2``.  The source of this fit does not
  give ``X_c``; 1.5 1/A is chosen here, so that ``alpha``, ``c0`` and ``c1`` are 98 % of their
  saturated values at the 2.5 A rating (large MR dampers saturate magnetically at 1.5-2.5 A, Yang
  et al. 2002).  Its magnitudes were checked: the yield force ``alpha z_u`` is 6.0 kN at 0 A and
  118 kN at 2.5 A, and with the post-yield damping ``c0`` the steady force at 0.1 m/s is 14 kN
  (0 A) and 146 kN (2.5 A), 207 kN at 0.3 m/s: a 200 kN damper.

References
----------
.. [1] B. F. Spencer Jr., S. J. Dyke, M. K. Sain and J. D. Carlson, "Phenomenological model for
   magnetorheological dampers", J. Eng. Mech. 123(3), 230-238, 1997 (eqs. 8-11).
.. [2] G. Yang, B. F. Spencer Jr., J. D. Carlson and M. K. Sain, "Large-scale MR fluid dampers:
   modeling and dynamic performance considerations", Eng. Struct. 24(3), 309-323, 2002.
.. [3] G. Yang, B. F. Spencer Jr., H.-J. Jung and J. D. Carlson, "Dynamic modeling of large-scale
   magnetorheological damper systems for civil engineering applications", J. Eng. Mech. 130(9),
   1107-1114, 2004.
.. [4] Z. Jiang and R. E. Christenson, "A fully dynamic magneto-rheological fluid damper model",
   Smart Mater. Struct. 21(6), 065002, 2012 (over-driving and back-driving of the current).
.. [5] F. Ikhouane and J. Rodellar, *Systems with Hysteresis*, Wiley, 2007 (bound of ``z``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = [
    "Polynomial", "Saturating", "CurrentDependence", "MRDamperParams", "CurrentDriver",
    "MRDamper", "LAB_DAMPER", "LARGE_SCALE_DAMPER", "LARGE_SCALE_DRIVER",
]


def _finite(owner: str, name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class Polynomial:
    """``X(i) = sum_k c_k |i|^k``: coefficients highest power first (as :func:`numpy.polyval`)."""

    coefficients: tuple[float, ...]

    def __post_init__(self) -> None:
        coeffs = tuple(_finite("Polynomial", "coefficients", c) for c in np.atleast_1d(self.coefficients))
        if not coeffs:
            raise ValueError("Polynomial.coefficients must hold at least one coefficient")
        object.__setattr__(self, "coefficients", coeffs)

    def __call__(self, i):
        return np.polyval(self.coefficients, np.abs(i)) if np.ndim(i) else _horner(self.coefficients, abs(i))

    def scaled(self, factor: float) -> Polynomial:
        """The same dependence in other units (every coefficient times ``factor``)."""
        return Polynomial(tuple(c * factor for c in self.coefficients))


def _horner(coeffs: tuple[float, ...], x: float) -> float:
    out = 0.0
    for c in coeffs:
        out = out * x + c
    return out


@dataclass(frozen=True)
class Saturating:
    """``X(i) = saturated + (zero - saturated) exp(-rate |i|)``: ``zero`` at 0 A, ``saturated`` beyond."""

    zero: float
    saturated: float
    rate: float

    def __post_init__(self) -> None:
        for name in ("zero", "saturated", "rate"):
            object.__setattr__(self, name, _finite("Saturating", name, getattr(self, name)))
        if self.rate < 0:
            raise ValueError(f"Saturating.rate must be >= 0 (1/A), got {self.rate!r}")

    def __call__(self, i):
        if np.ndim(i):
            return self.saturated + (self.zero - self.saturated) * np.exp(-self.rate * np.abs(i))
        return self.saturated + (self.zero - self.saturated) * math.exp(-self.rate * abs(i))

    def scaled(self, factor: float) -> Saturating:
        """The same dependence in other units (values times ``factor``)."""
        return Saturating(self.zero * factor, self.saturated * factor, self.rate)


CurrentDependence = Polynomial | Saturating


def _dependence(owner: str, name: str, value) -> CurrentDependence:
    if isinstance(value, (Polynomial, Saturating)):
        return value
    if isinstance(value, (int, float)) and math.isfinite(value):
        return Polynomial((float(value),))
    raise ValueError(f"{owner}.{name} must be a number or a Polynomial/Saturating current "
                     f"dependence, got {value!r}")


@dataclass(frozen=True)
class MRDamperParams:
    """Parameters of the modified Bouc-Wen model (Spencer et al. 1997), SI units.

    Parameters
    ----------
    alpha : CurrentDependence
        Bouc-Wen stiffness ``alpha(i)`` (N/m): the force per unit of ``z``.
    c0 : CurrentDependence
        Viscous damping at large velocities ``c0(i)`` (N s/m).
    c1 : CurrentDependence
        Dashpot producing the roll-off at low velocities ``c1(i)`` (N s/m).
    beta, gamma : CurrentDependence
        Bouc-Wen shape parameters (1/m^2 for ``n = 2``; 1/m^(n) in general).
    A : float
        Bouc-Wen parameter (dimensionless).
    n : float
        Bouc-Wen exponent (>= 1).
    k0 : float
        Stiffness at large velocities (N/m).
    k1 : float
        Accumulator stiffness (N/m).
    x0 : float
        Initial displacement of the accumulator spring ``k1`` (m).
    fit_current : float
        Largest ``|i|`` (A) of the fit: the parameters are evaluated at ``min(|i|, fit_current)``
        (a polynomial fit is not valid beyond its data).
    name : str
        What the set describes.
    """

    alpha: CurrentDependence
    c0: CurrentDependence
    c1: CurrentDependence
    beta: CurrentDependence
    gamma: CurrentDependence
    A: float = 300.0
    n: float = 2.0
    k0: float = 0.0
    k1: float = 0.0
    x0: float = 0.0
    fit_current: float = math.inf
    name: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        for key in ("alpha", "c0", "c1", "beta", "gamma"):
            object.__setattr__(self, key, _dependence("MRDamperParams", key, getattr(self, key)))
        for key in ("A", "n", "k0", "k1", "x0"):
            object.__setattr__(self, key, _finite("MRDamperParams", key, getattr(self, key)))
        if not self.n >= 1:
            raise ValueError(f"MRDamperParams.n must be >= 1, got {self.n!r}")
        if not self.A > 0:
            raise ValueError(f"MRDamperParams.A must be positive, got {self.A!r}")
        if not self.fit_current > 0:
            raise ValueError(f"MRDamperParams.fit_current must be positive (A), got {self.fit_current!r}")
        for i in (0.0, min(self.fit_current, 1e3)):
            a, c0, c1, b, g = self.at(i)
            if not (c0 + c1 > 0 and c1 >= 0 and b + g > 0):
                raise ValueError(f"MRDamperParams: at {i} A need c0 + c1 > 0, c1 >= 0 and "
                                 f"beta + gamma > 0 (got c0={c0}, c1={c1}, beta={b}, gamma={g})")

    def at(self, i):
        """``(alpha, c0, c1, beta, gamma)`` at the coil current ``i`` (A; float or array)."""
        cur = np.minimum(np.abs(i), self.fit_current) if np.ndim(i) else min(abs(i), self.fit_current)
        return self.alpha(cur), self.c0(cur), self.c1(cur), self.beta(cur), self.gamma(cur)

    def z_ultimate(self, i=0.0):
        """The bound ``(A / (beta + gamma))^(1/n)`` of ``|z|`` at current ``i`` (m)."""
        _, _, _, b, g = self.at(i)
        return (self.A / (b + g)) ** (1.0 / self.n)

    def yield_force(self, i=0.0):
        """``alpha z_u`` (N): the Bouc-Wen part of the force once ``z`` is saturated."""
        return self.at(i)[0] * self.z_ultimate(i)

    def steady_force(self, v, i=0.0):
        """Force at constant velocity ``v`` once the transients have died out (``k0 = 0``).

        With ``k0 = 0`` the steady solutions of the model are closed form: below the velocity
        ``v_y = alpha z_u / c1`` the internal dashpot moves with the piston (``y' = x'``,
        ``z = c1 v / alpha``) and ``F = c1 v``; above it ``z = z_u sign(v)`` and
        ``F = c1 (alpha z_u sign(v) + c0 v) / (c0 + c1)``.  The accumulator term
        ``k1 (x - x0)`` is not included.
        """
        if self.k0 != 0.0:
            raise ValueError("steady_force is closed form only for k0 = 0")
        a, c0, c1, _, _ = self.at(i)
        v = np.asarray(v, dtype=float)
        zu = self.z_ultimate(i)
        vy = a * zu / c1
        out = np.where(np.abs(v) <= vy, c1 * v, c1 * (a * zu * np.sign(v) + c0 * v) / (c0 + c1))
        return float(out) if out.ndim == 0 else out

    def in_units(self, force: float, length: float) -> MRDamperParams:
        """Convert a set given in other units to SI: ``force`` and ``length`` are their sizes in N and m.

        E.g. ``in_units(1.0, 1e-3)`` for N and mm, ``in_units(1e3, 1e-3)`` for kN and mm.
        """
        stiff, damp, shape = force / length, force / length, length ** -self.n
        return replace(self, alpha=self.alpha.scaled(stiff), c0=self.c0.scaled(damp),
                       c1=self.c1.scaled(damp), beta=self.beta.scaled(shape),
                       gamma=self.gamma.scaled(shape), k0=self.k0 * stiff, k1=self.k1 * stiff,
                       x0=self.x0 * length)

    def fastest_rate(self, v: float, i: float = 0.0) -> float:
        """An upper estimate of the model's fastest rate (1/s) at velocity ``v`` and current ``i``.

        ``|dz'/dz| <= n (beta + |gamma|) |x' - y'| z_u^(n-1) + A alpha / (c0 + c1)``, with
        ``|x' - y'| <= |v|`` and ``|z| <= z_u``; explicit integrators need ``h`` times it below
        about 2.8 (RK4).
        """
        a, c0, c1, b, g = self.at(i)
        zu = self.z_ultimate(i)
        return self.n * (abs(b) + abs(g)) * abs(v) * zu ** (self.n - 1) + self.A * abs(a) / (c0 + c1)

    def derivatives(self, z: float, y: float, x: float, v: float, i: float):
        """``(z', y', F)`` of the model at state ``z, y``, motion ``x, v`` and current ``i`` (floats)."""
        a, c0, c1, b, g = self.at(i)
        return _bouc_wen(z, y, x, v, a, c0, c1, b, g, self.A, self.n, self.k0, self.k1, self.x0)


def _bouc_wen(z, y, x, v, alpha, c0, c1, beta, gamma, A, n, k0, k1, x0):
    """The model's right-hand side and force (Spencer et al. 1997, eqs. 8-10)."""
    yd = (alpha * z + c0 * v + k0 * (x - y)) / (c0 + c1)
    r = v - yd
    az = abs(z)
    if n == 2.0:
        zd = -gamma * abs(r) * z * az - beta * r * z * z + A * r
    else:
        zd = -gamma * abs(r) * z * az ** (n - 1.0) - beta * r * az ** n + A * r
    return zd, yd, c1 * yd + k1 * (x - x0)


#: The small laboratory fit (N, mm, s, A; 0-1 A), converted to SI.
LAB_DAMPER = MRDamperParams(
    alpha=Polynomial((-38.152, 41.508, 15.221)),
    c0=Polynomial((7.6260, 0.92491)),
    c1=Polynomial((78.337, 9.8671)),
    beta=Saturating(1.8941, 0.0, 3.6561),
    gamma=Saturating(1.8941, 0.0, 3.6561),
    A=300.0, n=2.0, k0=1.501e-4, k1=1.2388, x0=2.309e-3, fit_current=1.0,
    name="laboratory MR damper (about 1 kN), current-dependent fit over 0-1 A",
).in_units(1.0, 1e-3)

_XC = 1.5  # 1/A: chosen (module notes); the fit's source does not give it
#: The 200-kN-class fit (kN, mm, s, A), converted to SI; ``X_c`` chosen (module notes).
LARGE_SCALE_DAMPER = MRDamperParams(
    alpha=Saturating(0.11, 0.55, _XC),
    c0=Saturating(0.080, 0.32, _XC),
    c1=Saturating(3.0, 15.0, _XC),
    beta=Saturating(0.05, 0.0020, _XC),
    gamma=Saturating(0.05, 0.0020, _XC),
    A=300.0, n=2.0,
    name="large-scale (200 kN class) MR damper, saturating current dependence",
).in_units(1e3, 1e-3)


@dataclass(frozen=True)
class CurrentDriver:
    """A current driver: first-order current response, current limit, set-point range.

    ``i' = (i_sp - i) / time_constant`` with ``|i| <= rated_current`` (the driver's current
    limit) and the set-point clipped to ``+/- setpoint_range``.  Because the limit acts on the
    current, a set-point beyond the rating only makes the current rise faster (over-driving), and
    a reversed one makes it fall faster (back-driving).

    Parameters
    ----------
    time_constant : float
        ``tau`` (s), tens of ms for the driver of a large damper (Yang et al. 2004).
    rated_current : float
        Current limit (A).
    setpoint_range : float
        Largest ``|i_sp|`` accepted (A); at least ``rated_current``.
    """

    time_constant: float = 0.025
    rated_current: float = 2.5
    setpoint_range: float = 5.0

    def __post_init__(self) -> None:
        for name in ("time_constant", "rated_current", "setpoint_range"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"CurrentDriver.{name} must be positive, got {value!r}")
        if self.setpoint_range < self.rated_current:
            raise ValueError("CurrentDriver.setpoint_range must be >= rated_current "
                             f"({self.setpoint_range} < {self.rated_current})")

    def clip_setpoint(self, i_sp: float) -> float:
        """The set-point the driver applies (clipped to its range; NaN reads 0)."""
        if i_sp != i_sp:
            return 0.0
        r = self.setpoint_range
        return r if i_sp > r else -r if i_sp < -r else float(i_sp)

    def current(self, i0: float, i_sp: float, t: float) -> float:
        """Current ``t`` seconds after ``i0`` with the set-point ``i_sp`` held (exact)."""
        i = i_sp + (i0 - i_sp) * math.exp(-t / self.time_constant)
        if abs(i - i_sp) < 1e-12:  # settled (else rounding keeps it one ulp away for ever)
            i = i_sp
        lim = self.rated_current
        return lim if i > lim else -lim if i < -lim else i


#: The driver of the large-scale damper: 25 ms, 2.5 A, set-points up to twice the rating.
LARGE_SCALE_DRIVER = CurrentDriver(time_constant=0.025, rated_current=2.5, setpoint_range=5.0)


class MRDamper:
    """An MR damper with its current driver, driven by a prescribed piston motion.

    The step interface at the emulator rate: :meth:`reset`, :meth:`set_current_command`, then
    ``F = step(x, v)`` once per sample with the piston displacement and velocity at the end of the
    sample.  Between samples the motion is the cubic Hermite interpolant of the end values (exact
    for a cubic motion); the states ``z, y`` are integrated with classical RK4 at ``substeps``
    sub-steps, more when the motion is fast (the sub-step is kept below half the inverse of the
    model's fastest rate, :meth:`MRDamperParams.fastest_rate`), and the coil current follows the
    driver's exact first-order solution.

    Parameters
    ----------
    params : MRDamperParams
    driver : CurrentDriver
    dt : float
        Sample period (s).
    substeps : int
        RK4 sub-steps per sample.

    Attributes
    ----------
    z, y : float
        The model's states (m).
    current : float
        Coil current (A).
    force : float
        Damper force at the end of the last sample (N).
    """

    def __init__(self, params: MRDamperParams = LARGE_SCALE_DAMPER,
                 driver: CurrentDriver = LARGE_SCALE_DRIVER, dt: float = 1 / 4096,
                 substeps: int = 8) -> None:
        if not isinstance(params, MRDamperParams):
            raise ValueError(f"params must be an MRDamperParams, got {type(params).__name__}")
        if not isinstance(driver, CurrentDriver):
            raise ValueError(f"driver must be a CurrentDriver, got {type(driver).__name__}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive sample period in seconds, got {dt!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.params, self.driver, self.dt, self.substeps = params, driver, float(dt), substeps
        self.current_command = 0.0
        self.reset()

    def reset(self, z: float = 0.0, y: float = 0.0, current: float | None = None) -> None:
        """At rest at ``x = 0`` with the given states.

        The current set-point is kept; the coil current is ``current``, by default the set-point's
        steady value (the driver has held it), as
        :meth:`~rths.emulator.damper_transfer_system.MRDamperTransferSystem.reset` does.
        """
        lim = self.driver.rated_current
        steady = min(max(self.current_command, -lim), lim)
        self.z, self.y = float(z), float(y)
        self.current = steady if current is None else float(current)
        self._x = self._v = 0.0
        self.force = self.params.derivatives(self.z, self.y, 0.0, 0.0, self.current)[2]

    def set_current_command(self, i_sp: float) -> None:
        """The driver's set-point (A) from now on (clipped to its range)."""
        self.current_command = self.driver.clip_setpoint(float(i_sp))

    def step(self, x: float, v: float) -> float:
        """Advance one sample to the piston displacement ``x`` and velocity ``v``; return ``F``."""
        p, drv, dt = self.params, self.driver, self.dt
        x0, v0, x1, v1 = self._x, self._v, float(x), float(v)
        # |x'| of the cubic interpolant is below |v0| + |v1| + 1.5 |x1 - x0| / dt; the smallest
        # current has the fastest Bouc-Wen rate (the largest beta z_u)
        rate = p.fastest_rate(abs(v0) + abs(v1) + 1.5 * abs(x1 - x0) / dt, 0.0)
        m = max(self.substeps, math.ceil(2.0 * rate * dt))
        h = dt / m
        z, y, i0, sp = self.z, self.y, self.current, self.current_command
        A, n, k0, k1, xr = p.A, p.n, p.k0, p.k1, p.x0
        steady = i0 == sp or (abs(i0) >= drv.rated_current and (sp - i0) * i0 >= 0.0)
        ca = cm = cb = p.at(i0)
        xa, va = x0, v0
        for j in range(m):
            t = j * h
            xm, vm = _hermite(x0, v0, x1, v1, dt, t + 0.5 * h)
            xb, vb = _hermite(x0, v0, x1, v1, dt, t + h)
            if not steady:
                ca = cb if j else p.at(i0)
                cm, cb = p.at(drv.current(i0, sp, t + 0.5 * h)), p.at(drv.current(i0, sp, t + h))
            k1z, k1y, _ = _bouc_wen(z, y, xa, va, *ca, A, n, k0, k1, xr)
            k2z, k2y, _ = _bouc_wen(z + 0.5 * h * k1z, y + 0.5 * h * k1y, xm, vm, *cm, A, n, k0, k1, xr)
            k3z, k3y, _ = _bouc_wen(z + 0.5 * h * k2z, y + 0.5 * h * k2y, xm, vm, *cm, A, n, k0, k1, xr)
            k4z, k4y, _ = _bouc_wen(z + h * k3z, y + h * k3y, xb, vb, *cb, A, n, k0, k1, xr)
            z += h / 6.0 * (k1z + 2.0 * (k2z + k3z) + k4z)
            y += h / 6.0 * (k1y + 2.0 * (k2y + k3y) + k4y)
            xa, va = xb, vb
        self.z, self.y = z, y
        self.current = drv.current(i0, sp, dt)
        self._x, self._v = x1, v1
        self.force = _bouc_wen(z, y, x1, v1, *p.at(self.current), A, n, k0, k1, xr)[2]
        return self.force


def _hermite(x0: float, v0: float, x1: float, v1: float, T: float, t: float) -> tuple[float, float]:
    """Cubic Hermite interpolant of ``(x0, v0)`` at 0 and ``(x1, v1)`` at ``T``: ``(x(t), x'(t))``."""
    s = t / T
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    return (h00 * x0 + h10 * T * v0 + h01 * x1 + h11 * T * v1,
            (d00 * x0 + d01 * x1) / T + d10 * v0 + d11 * v1)
