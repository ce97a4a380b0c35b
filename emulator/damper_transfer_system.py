"""A transfer system whose specimen is an MR damper: a large actuator pushing a 200 kN damper.

The actuator is the physical servo-hydraulic chain of
:class:`~rths.emulator.transfer_system.PhysicalTransferSystem` (digital PID servo-controller,
second-order spool with position limit, orifice flow from a finite supply pressure, compressible
chamber with leakage; Merritt 1967), its piston carrying the moving mass ``m_p`` (piston, rod,
load cell, clevis and the damper's rod).  Instead of a linear specimen it pushes the damper of
:mod:`rths.emulator.mr_damper`:

    m_p x'' = A_p P_L - F_d(x, x', z, y, i),

and the load cell, between the rod and the damper, reads the damper force ``F_d``.  The
control-structure interaction (Dyke, Spencer, Quast & Sain 1995) is the natural velocity feedback
through the oil column, here against a specimen whose stiffness and damping change with the coil
current: at small amplitudes the damper is in its pre-yield regime, a spring of about
``alpha A`` (33 kN/mm at 0 A, 160 kN/mm at 2.5 A for :data:`LARGE_SCALE_DAMPER`) in series with
the oil column (144 kN/mm), so the actuator's bandwidth falls as the current rises.

The actuator (:data:`LARGE_SCALE_ACTUATOR`) is sized for the damper: 210 bar supply and a
120 cm^2 piston (252 kN), 1 m/s no-load velocity (the damper's 200 kN at 0.3 m/s takes 16 MPa of
the supply), 300 mm stroke with 4 l of trapped oil at an effective bulk modulus of 1 GPa (oil
column 144 kN/mm), 80 kg moving mass.  Its servo-valve and servo-loop gain are those of the
actuator model ``1.6e7 / ((s + 151.7)(s^2 + 250.4 s + 1.061e5))`` given for this damper: that
model is this actuator's command-to-displacement response against a rigid, massless specimen
(an integrating actuator under proportional control: ``s^2 + b1 s + b2 =
s^2 + 402.1 s + 1.441e5`` from its expanded denominator, loop gain ``a1b0 / a2 = 1.6095e7``),
except that its DC gain 0.994 is 1 here (proportional control of an integrating actuator has
unit DC gain).

The damper's current command enters through :meth:`MRDamperTransferSystem.set_current_command`
(the experimental site's second device, behind its own CAN node:
:mod:`rths.emulator.current_driver_node`).  All states, including the damper's ``z``, ``y``,
are integrated together with classical RK4 at ``substeps`` sub-steps per sample; the coil
current follows the driver's exact first-order solution.

:func:`damper_setup` is the emulated large-scale setup around it (D/A, sensors, A/D, limits), the
lab of the MR damper experiments (:mod:`rths.experiments.mr_damper`) in process and behind the
CAN wire (:mod:`rths.emulator.host`, ``plant = "mr_damper"``).
"""

from __future__ import annotations

import math

import numpy as np

from .limits import Limits
from .mr_damper import LARGE_SCALE_DAMPER, LARGE_SCALE_DRIVER, CurrentDriver, MRDamperParams
from .sensors import BandLimitedNoise, Converter
from .servo import ServoHydraulicActuator
from .setup import EmulatedSetup
from .transfer_system import ServoHydraulicParams, TransferSystem, _check_dt

__all__ = ["MRDamperTransferSystem", "damper_setup", "DAMPER_LIMITS", "NOISE_RMS_X", "NOISE_RMS_F",
           "LARGE_SCALE_ACTUATOR", "LARGE_SCALE_ACTUATOR_PARAMS", "large_scale_actuator", "LARGE_SCALE_MOVING_MASS",
           "LARGE_SCALE_ACTUATOR_TF"]

#: Moving mass of piston, rod, load cell, clevis and damper rod (kg).
LARGE_SCALE_MOVING_MASS = 80.0
_A2 = 4 * 1.0e9 * 1.2e-2 ** 2 / 4.0e-3          # oil column 4 beta A_p^2 / V_t = 1.44e8 N/m
#: The model given with the large damper: ``(num, den)`` of x/u, highest power first.
LARGE_SCALE_ACTUATOR_TF = ([1.6e7], list(np.polymul([1.0, 151.7], [1.0, 250.4, 1.061e5])))
_DEN = LARGE_SCALE_ACTUATOR_TF[1]
#: Benchmark-form parameters of the large actuator (module notes): servo-valve from the expanded
#: denominator, loop gain from its constant term, 1 1/s leakage, the moving mass as "specimen".
LARGE_SCALE_ACTUATOR_PARAMS = ServoHydraulicParams(
    a1b0=_DEN[3] * _A2, a2=_A2, a3=1.0, b1=_DEN[1], b2=_DEN[2],
    me=LARGE_SCALE_MOVING_MASS, ke=0.0, ce=0.0, gain=1.0)


def large_scale_actuator(oil_column_factor: float = 1.0) -> ServoHydraulicActuator:
    """The damper's actuator (module notes), its oil column ``oil_column_factor`` times stiffer.

    A stiffer oil column is the same actuator with ``1 / oil_column_factor`` of the trapped oil
    (a shorter stroke, or the servo-valve mounted on the cylinder): the oil column
    ``4 beta A_p^2 / V_t`` grows by the factor while the servo-valve, the supply, the piston and
    the servo-loop gain ``a1b0 / a2`` stay, so the response against a rigid, massless specimen is
    unchanged and only the piston's give under the specimen's force, ``F / k_oil``, shrinks.  It
    is the counterfactual of the command-shaping study (the damper's fast force changes against
    the oil column's compliance).
    """
    if not (math.isfinite(oil_column_factor) and oil_column_factor > 0):
        raise ValueError(f"oil_column_factor must be a positive factor, got {oil_column_factor!r}")
    p = LARGE_SCALE_ACTUATOR_PARAMS
    params = ServoHydraulicParams(a1b0=p.a1b0 * oil_column_factor, a2=p.a2 * oil_column_factor, a3=p.a3,
                                  b1=p.b1, b2=p.b2, me=p.me, ke=p.ke, ce=p.ce, gain=p.gain)
    return ServoHydraulicActuator.matched_to(params, supply_pressure=21e6, piston_area=1.2e-2, bulk_modulus=1.0e9,
                                             spool_limit=1e-3, rated_current=0.01, no_load_velocity=1.0)


#: The physical actuator whose linearisation is :data:`LARGE_SCALE_ACTUATOR_PARAMS`.
LARGE_SCALE_ACTUATOR = large_scale_actuator()


class MRDamperTransferSystem(TransferSystem):
    """One servo-hydraulic actuator pushing an MR damper (module notes), in the step interface.

    ``x, f = step(u)`` holds the displacement command ``u`` (m) for one sample; ``f`` is the
    load-cell force, the damper's.  :meth:`set_current_command` sets the damper driver's
    set-point (A), held from the next sample on.

    Parameters
    ----------
    actuator : ServoHydraulicActuator
        Servo-controller, servo-valve and chamber.
    damper : MRDamperParams or None
        The specimen; None runs the actuator against its moving mass alone (no specimen).
    driver : CurrentDriver
        The damper's current driver.
    dt : float
        Sample period (s).
    moving_mass : float
        Mass on the piston (kg).
    substeps : int
        RK4 sub-steps per sample; the servo-controller runs at the sub-rate (8192 Hz with the
        default 8 at 1024 Hz), and the fastest rate, the damper's viscous ``c0 / m_p`` at 2.5 A
        (3900 1/s), is resolved with ``h`` times it at 0.48 (RK4 is stable up to 2.8).

    Attributes
    ----------
    current : float
        Coil current (A) at the end of the last sample.
    current_command : float
        The driver's set-point (A).
    """

    n_actuators = 1

    def __init__(self, actuator: ServoHydraulicActuator = LARGE_SCALE_ACTUATOR,
                 damper: MRDamperParams | None = LARGE_SCALE_DAMPER,
                 driver: CurrentDriver = LARGE_SCALE_DRIVER, dt: float = 1 / 1024,
                 moving_mass: float = LARGE_SCALE_MOVING_MASS, substeps: int = 8) -> None:
        if not isinstance(actuator, ServoHydraulicActuator):
            raise ValueError(f"actuator must be a ServoHydraulicActuator, got {type(actuator).__name__}")
        if damper is not None and not isinstance(damper, MRDamperParams):
            raise ValueError(f"damper must be an MRDamperParams or None, got {type(damper).__name__}")
        if not isinstance(driver, CurrentDriver):
            raise ValueError(f"driver must be a CurrentDriver, got {type(driver).__name__}")
        if not (math.isfinite(moving_mass) and moving_mass > 0):
            raise ValueError(f"moving_mass must be a positive mass in kg, got {moving_mass!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.actuator, self.damper, self.driver = actuator, damper, driver
        self.current_command = 0.0
        self.dt = _check_dt(dt)
        self.moving_mass = float(moving_mass)
        self.substeps = substeps
        self.h = self.dt / substeps
        c, v, ch = actuator.controller, actuator.valve, actuator.chamber
        w = v.natural_frequency
        #: constants in the order :func:`_rates` and :meth:`step` unpack them
        self._c = tuple(float(value) for value in (
            w * w, 2 * v.damping * w, v.spool_gain, v.spool_limit, v.flow_coefficient,
            v.supply_pressure, ch.piston_area, ch.pressure_gain, ch.leakage, c.kp, c.ki, c.kd,
            c.derivative_filter, c.command_gain, c.current_limit, self.moving_mass))
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Rest: spool centred, no pressure, piston at 0, damper relaxed.

        The current set-point is kept and the coil current is its steady value (the driver has
        held it): a passive-on test starts with the current on, one at a constant current starts
        at that current.  Command 0 first for a test that starts with no current.
        """
        self._s = (0.0,) * 7           # xv, xv', P_L, x, v, z, y
        self._pid = (0.0, 0.0, 0.0)    # integral, previous error, filtered derivative
        lim = self.driver.rated_current
        self.current = min(max(self.current_command, -lim), lim)
        self._f = 0.0

    def auxiliary(self, aux) -> None:
        """The damper's current set-point (A) from the trial's auxiliary commands (``aux[0]``)."""
        self.set_current_command(float(np.asarray(aux, dtype=float).reshape(-1)[0]))

    def set_current_command(self, i_sp: float) -> None:
        """The damper driver's current set-point (A), from the next sample on (clipped to its range)."""
        self.current_command = self.driver.clip_setpoint(float(i_sp))

    @property
    def state(self) -> np.ndarray:
        """``[x_v, x_v', P_L, x, v, z, y, i]``."""
        return np.array(self._s + (self.current,))

    @property
    def spool_position(self) -> float:
        """The servo-valve's spool position (m): CiA 408's 0x6301 on a CAN node."""
        return self._s[0]

    @property
    def displacement(self) -> float:
        return self._s[3]

    @property
    def velocity(self) -> float:
        return self._s[4]

    @property
    def force(self) -> float:
        """The load-cell force: the damper's (N)."""
        return self._f

    @property
    def actuator_force(self) -> float:
        """``A_p P_L`` (N): the load-cell force plus the inertia of the moving mass."""
        return self.actuator.chamber.piston_area * self._s[2]

    @property
    def acceleration(self) -> float:
        return (self.actuator_force - self._f) / self.moving_mass

    @property
    def damper_states(self) -> tuple[float, float]:
        """The damper model's ``(z, y)`` (m)."""
        return self._s[5], self._s[6]

    # ------------------------------------------------------------------- step
    def _damper_at(self, i: float) -> tuple:
        """The damper's coefficients at coil current ``i``, in the order :func:`_rates` takes them."""
        p = self.damper
        if p is None:
            return (0.0,) * 9 + (1.0, 2.0)
        alpha, c0, c1, beta, gamma = p.at(i)
        return (alpha, c0, c1, beta, gamma, p.A, p.k0, p.k1, p.x0, c0 + c1, p.n)

    def step(self, u):
        """Hold ``u`` (m) for one sample; return the true ``(x, f)`` at its end (``f`` the damper's)."""
        (w2, two_zw, ksv, xvmax, kv, ps, ap, cp, cl, kp, ki, kd, tf, g, imax, m) = self._c
        h, drv, rates = self.h, self.driver, _rates
        h2, h6 = 0.5 * h, h / 6.0
        xv, vv, pl, x, v, z, y = self._s
        integ, eprev, deriv = self._pid
        i0, sp = self.current, self.current_command
        # the current is constant when it sits at its set-point or at the driver's limit
        steady = i0 == sp or (abs(i0) >= drv.rated_current and (sp - i0) * i0 >= 0.0)
        da = dm = db = self._damper_at(i0)
        r = g * float(u)
        for j in range(self.substeps):
            # the servo-controller runs at the sub-rate, its output held over the sub-step
            e = r - x
            deriv = (tf * deriv + kd * (e - eprev)) / (tf + h)
            eprev = e
            trial = integ + ki * h * e
            iv = kp * e + trial + deriv
            if iv > imax:
                iv = imax
            elif iv < -imax:
                iv = -imax
            else:
                integ = trial
            if not steady:
                t = j * h
                da = self._damper_at(drv.current(i0, sp, t)) if j == 0 else db
                dm = self._damper_at(drv.current(i0, sp, t + h2))
                db = self._damper_at(drv.current(i0, sp, t + h))
            a1, a2, a3, a4, a5, a6, a7, _ = rates(xv, vv, pl, x, v, z, y, iv, da, self._c)
            b1, b2, b3, b4, b5, b6, b7, _ = rates(xv + h2 * a1, vv + h2 * a2, pl + h2 * a3, x + h2 * a4,
                                                  v + h2 * a5, z + h2 * a6, y + h2 * a7, iv, dm, self._c)
            c1, c2, c3, c4, c5, c6, c7, _ = rates(xv + h2 * b1, vv + h2 * b2, pl + h2 * b3, x + h2 * b4,
                                                  v + h2 * b5, z + h2 * b6, y + h2 * b7, iv, dm, self._c)
            d1, d2, d3, d4, d5, d6, d7, _ = rates(xv + h * c1, vv + h * c2, pl + h * c3, x + h * c4,
                                                  v + h * c5, z + h * c6, y + h * c7, iv, db, self._c)
            xv += h6 * (a1 + 2.0 * (b1 + c1) + d1)
            vv += h6 * (a2 + 2.0 * (b2 + c2) + d2)
            pl += h6 * (a3 + 2.0 * (b3 + c3) + d3)
            x += h6 * (a4 + 2.0 * (b4 + c4) + d4)
            v += h6 * (a5 + 2.0 * (b5 + c5) + d5)
            z += h6 * (a6 + 2.0 * (b6 + c6) + d6)
            y += h6 * (a7 + 2.0 * (b7 + c7) + d7)
            # spool stops and cross-port relief, as in PhysicalTransferSystem
            if xv > xvmax:
                xv, vv = xvmax, 0.0
            elif xv < -xvmax:
                xv, vv = -xvmax, 0.0
            if pl > ps:
                pl = ps
            elif pl < -ps:
                pl = -ps
        self._s = (xv, vv, pl, x, v, z, y)
        self._pid = (integ, eprev, deriv)
        self.current = drv.current(i0, sp, self.dt)
        self._f = rates(xv, vv, pl, x, v, z, y, 0.0, db if not steady else da, self._c)[7]
        return x, self._f


def _rates(xv, vv, pl, x, v, z, y, iv, damper, c):
    """Right-hand side of actuator + damper; the eighth value is the damper force.

    Actuator (Merritt 1967, as :class:`PhysicalTransferSystem`): spool ``x_v'' = w^2 (K_sv i -
    x_v) - 2 zeta w x_v'``, orifice flow ``Q = K_v x_v sqrt(P_s -/+ P_L)``, chamber
    ``P_L' = (4 beta_e / V_t)(Q - A_p x' - C_l P_L)``, piston ``m x'' = A_p P_L - F_d``.  Damper:
    the modified Bouc-Wen model (Spencer et al. 1997).
    """
    w2, two_zw, ksv, xvmax, kv, ps, ap, cp, cl, _, _, _, _, _, _, m = c
    alpha, c0, c1, beta, gamma, A, k0, k1, x0, c01, n = damper
    xc = xvmax if xv > xvmax else -xvmax if xv < -xvmax else xv
    dp = ps - pl if xc >= 0.0 else ps + pl
    q = kv * xc * (math.sqrt(dp) if dp >= 0.0 else -math.sqrt(-dp))
    yd = (alpha * z + c0 * v + k0 * (x - y)) / c01
    r = v - yd
    az = abs(z)
    if n == 2.0:
        zd = -gamma * abs(r) * z * az - beta * r * z * z + A * r
    else:
        zd = -gamma * abs(r) * z * az ** (n - 1.0) - beta * r * az ** n + A * r
    fd = c1 * yd + k1 * (x - x0)
    return (vv, w2 * (ksv * iv - xv) - two_zw * vv, cp * (q - ap * v - cl * pl), v,
            (ap * pl - fd) / m, zd, yd, fd)


#: Limits of the large actuator: 300 mm stroke, 0.8 m/s, 250 kN (its capacity is 252 kN).
DAMPER_LIMITS = Limits(stroke=0.15, velocity=0.8, force=2.5e5)

#: Sensor noise of the large-scale setup (RMS at the loop rate): 0.05 mm, 150 N.
NOISE_RMS_X, NOISE_RMS_F = 5e-5, 150.0

def damper_setup(dt: float = 1.0 / 1024, seed=0, *, noise: bool = True, quantize: bool = True,
                 damper: MRDamperParams = LARGE_SCALE_DAMPER, driver: CurrentDriver = LARGE_SCALE_DRIVER,
                 substeps: int = 8, limits: Limits = DAMPER_LIMITS,
                 oil_column_factor: float = 1.0) -> EmulatedSetup:
    """The emulated large-scale setup: D/A, actuator + MR damper, sensor noise, A/D, limits.

    18-bit converters over +/-10 V: command and displacement 20 mm/V (+/-200 mm, LSB 1.5 um),
    force 30 kN/V (+/-300 kN, LSB 2.3 N); noise RMS 0.05 mm and 150 N; the limits of
    :data:`DAMPER_LIMITS`.  ``substeps`` sets the servo-controller's rate (8 x 1024 Hz);
    ``oil_column_factor`` stiffens the actuator's oil column
    (:func:`~rths.emulator.damper_transfer_system.large_scale_actuator`, the counterfactual of
    :func:`rths.experiments.mr_damper.studies.oil_column_study`).
    """
    actuator = LARGE_SCALE_ACTUATOR if oil_column_factor == 1.0 else large_scale_actuator(oil_column_factor)
    ts = MRDamperTransferSystem(actuator, damper, driver, dt, substeps=substeps)
    sx, sf = np.random.SeedSequence(seed).spawn(2)
    return EmulatedSetup(
        ts, dac=Converter(18, 10.0, 0.02), adc_x=Converter(18, 10.0, 0.02),
        adc_f=Converter(18, 10.0, 3.0e4), noise_x=BandLimitedNoise(NOISE_RMS_X, sx),
        noise_f=BandLimitedNoise(NOISE_RMS_F, sf), limits=limits, quantize=quantize, noise=noise)
