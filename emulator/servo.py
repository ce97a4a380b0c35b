"""Components of a servo-hydraulic actuator: servo-controller, servo-valve, actuator chamber.

The equations are the classical ones of Merritt, *Hydraulic Control Systems* (Wiley 1967,
chapters 3 and 5), as used for RTHS transfer systems by Dyke et al. (J. Eng. Mech. 1995) and
Carrion & Spencer ("Model-based strategies for real-time hybrid testing", NSEL report 006, 2007):

* servo-controller: digital PID on the displacement error ``e = g u - x``, output the valve
  current ``i`` (A), limited to the valve's rated current;
* servo-valve spool: ``x_v'' + 2 zeta w x_v' + w^2 x_v = w^2 K_sv i``, position limited to
  ``+/- x_v,max``;
* orifice flow (critically centred symmetric 4-way valve, return at zero pressure):
  ``Q = K_v x_v sqrt(P_s - sign(x_v) P_L)`` (``K_v = C_d w_area sqrt(1/rho)``), written with a
  signed root so that the flow reverses when ``|P_L|`` exceeds ``P_s``;
* actuator chamber: ``P_L' = (4 beta_e / V_t)(Q - A_p x' - C_l P_L)``, force ``f_e = A_p P_L``.

Linearised about rest (``x_v = 0``, ``P_L = 0``) the chain reduces exactly to the benchmark
plant of Silva et al. (MSSP 2020)::

    b2 = w^2,   b1 = 2 zeta w,   a2 = 4 beta_e A_p^2 / V_t,   a3 = 4 beta_e C_l / V_t,
    a1b0 = (a2 / A_p) (K_v sqrt(P_s)) w^2 K_sv K_p

which :meth:`ServoHydraulicActuator.matched_to` inverts to choose physical parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from .plant_params import ServoHydraulicParams

__all__ = ["ServoController", "ServoValve", "ActuatorChamber", "ServoHydraulicActuator"]


def _check_fields(obj, positive: tuple[str, ...] = (), nonnegative: tuple[str, ...] = ()) -> None:
    name = type(obj).__name__
    for f in fields(obj):
        value = getattr(obj, f.name)
        if not math.isfinite(value):
            raise ValueError(f"{name}.{f.name} must be finite, got {value!r}")
    for field in positive:
        if not getattr(obj, field) > 0:
            raise ValueError(f"{name}.{field} must be positive, got {getattr(obj, field)!r}")
    for field in nonnegative:
        if getattr(obj, field) < 0:
            raise ValueError(f"{name}.{field} must be >= 0, got {getattr(obj, field)!r}")


@dataclass(frozen=True)
class ServoController:
    """Digital PID servo-controller on the displacement error, run at the internal sub-rate.

    ``i = kp e + ki sum(e h) + D``, ``D`` the derivative ``kd de/dt`` through a first-order
    filter of time constant ``derivative_filter`` (backward Euler); the output is limited to
    ``+/- current_limit`` and the integral stops while the output is limited (anti-windup).

    Parameters
    ----------
    kp : float
        Proportional gain (A/m).
    ki : float
        Integral gain (A/(m s)).
    kd : float
        Derivative gain (A s/m).
    derivative_filter : float
        Time constant of the derivative filter (s).
    command_gain : float
        Gain ``g`` on the command (the benchmark code's 1.0261).
    current_limit : float
        Output limit (A), the valve's rated current.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    derivative_filter: float = 1e-4
    command_gain: float = 1.0
    current_limit: float = 0.01

    def __post_init__(self) -> None:
        _check_fields(self, positive=("derivative_filter", "current_limit"))


@dataclass(frozen=True)
class ServoValve:
    """Servo-valve: second-order spool with position limit, orifice flow from the supply.

    Parameters
    ----------
    natural_frequency : float
        Spool natural frequency ``w`` (rad/s).
    damping : float
        Spool damping ratio ``zeta``.
    spool_gain : float
        Spool position per valve current ``K_sv`` (m/A).
    spool_limit : float
        Maximum spool displacement ``x_v,max`` (m).
    flow_coefficient : float
        Orifice coefficient ``K_v`` (m^2/(s sqrt(Pa))): ``Q = K_v x_v sqrt(dP)``.
    supply_pressure : float
        Supply pressure ``P_s`` (Pa); return pressure is zero.
    """

    natural_frequency: float
    damping: float
    spool_gain: float
    spool_limit: float
    flow_coefficient: float
    supply_pressure: float

    def __post_init__(self) -> None:
        _check_fields(
            self,
            positive=("natural_frequency", "spool_gain", "spool_limit", "flow_coefficient",
                      "supply_pressure"),
            nonnegative=("damping",),
        )

    def flow(self, xv: float, pl: float) -> float:
        """Load flow ``Q`` (m^3/s) for spool position ``xv`` (clipped) and load pressure ``pl``."""
        xv = min(max(xv, -self.spool_limit), self.spool_limit)
        dp = self.supply_pressure - pl if xv >= 0 else self.supply_pressure + pl
        root = math.sqrt(dp) if dp >= 0 else -math.sqrt(-dp)
        return self.flow_coefficient * xv * root

    @property
    def flow_gain(self) -> float:
        """No-load flow gain ``K_q = K_v sqrt(P_s)`` (m^2/s)."""
        return self.flow_coefficient * math.sqrt(self.supply_pressure)


@dataclass(frozen=True)
class ActuatorChamber:
    """Double-acting actuator chamber: piston area, compressible oil, cross-port leakage.

    ``P_L' = (4 beta_e / V_t)(Q - A_p x' - C_l P_L)``; the force on the specimen is
    ``f_e = A_p P_L``.  Cross-port relief valves set at the supply pressure keep
    ``|P_L| <= P_s`` (so ``|f_e| <= P_s A_p``).

    Parameters
    ----------
    piston_area : float
        Effective piston area ``A_p`` (m^2).
    bulk_modulus : float
        Effective bulk modulus of the oil ``beta_e`` (Pa).
    volume : float
        Total trapped volume of both chambers and hoses ``V_t`` (m^3).
    leakage : float
        Cross-port leakage coefficient ``C_l`` (m^3/(s Pa)).
    """

    piston_area: float
    bulk_modulus: float
    volume: float
    leakage: float

    def __post_init__(self) -> None:
        _check_fields(self, positive=("piston_area", "bulk_modulus", "volume"))

    @property
    def oil_stiffness(self) -> float:
        """Oil-column stiffness ``4 beta_e A_p^2 / V_t`` (N/m), the benchmark's ``a2``."""
        return 4 * self.bulk_modulus * self.piston_area ** 2 / self.volume

    @property
    def pressure_gain(self) -> float:
        """``4 beta_e / V_t`` (Pa/m^3)."""
        return 4 * self.bulk_modulus / self.volume


@dataclass(frozen=True)
class ServoHydraulicActuator:
    """One servo-hydraulic actuator: servo-controller, servo-valve and chamber.

    Build a set close to the benchmark with :meth:`matched_to`; see the module notes for the
    linearisation.
    """

    controller: ServoController
    valve: ServoValve
    chamber: ActuatorChamber

    @property
    def no_load_velocity(self) -> float:
        """Piston velocity with the spool fully open and no load: ``K_v x_v,max sqrt(P_s) / A_p``."""
        return self.valve.flow_gain * self.valve.spool_limit / self.chamber.piston_area

    @property
    def force_capacity(self) -> float:
        """Largest actuator force ``P_s A_p`` (N)."""
        return self.valve.supply_pressure * self.chamber.piston_area

    def linearised(self, me: float, ke: float, ce: float):
        """The benchmark parameters of this actuator linearised about rest, with specimen ``me, ke, ce``.

        Returns
        -------
        ServoHydraulicParams
        """
        c, v, ch = self.controller, self.valve, self.chamber
        w = v.natural_frequency
        a2 = ch.oil_stiffness
        return ServoHydraulicParams(
            a1b0=a2 / ch.piston_area * v.flow_gain * w * w * v.spool_gain * c.kp,
            a2=a2,
            a3=ch.pressure_gain * ch.leakage,
            b1=2 * v.damping * w,
            b2=w * w,
            me=me,
            ke=ke,
            ce=ce,
            gain=c.command_gain,
        )

    @classmethod
    def matched_to(
        cls,
        params,
        *,
        supply_pressure: float = 21e6,
        piston_area: float = 4.5e-4,
        bulk_modulus: float = 1.0e9,
        spool_limit: float = 1e-3,
        rated_current: float = 0.01,
        no_load_velocity: float = 0.4,
    ) -> ServoHydraulicActuator:
        """Physical parameters whose linearisation about rest is exactly ``params``.

        The free choices default to a small laboratory actuator of the benchmark's class:
        210 bar supply, 4.5 cm^2 piston (force capacity 9.45 kN, above the 8.9 kN limit),
        effective bulk modulus 1 GPa (oil with some entrained air and hose compliance), a valve
        with 1 mm spool stroke at 10 mA rated current and a no-load velocity of 0.4 m/s (above the
        0.3 m/s limit).  Trapped volume, leakage, flow coefficient and proportional gain follow
        from ``params`` (module notes); the servo-controller is proportional only, as in the
        benchmark.

        Parameters
        ----------
        params : ServoHydraulicParams
            The linear plant to match (e.g. ``BENCHMARK_PARAMS``).
        """
        for name, value in (("supply_pressure", supply_pressure), ("piston_area", piston_area),
                            ("bulk_modulus", bulk_modulus), ("spool_limit", spool_limit),
                            ("rated_current", rated_current), ("no_load_velocity", no_load_velocity)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value!r}")
        if not (params.a2 > 0 and params.b2 > 0 and params.a1b0 > 0):
            raise ValueError("params.a2, params.b2 and params.a1b0 must be positive to match a physical actuator")
        w = math.sqrt(params.b2)
        volume = 4 * bulk_modulus * piston_area ** 2 / params.a2
        kv = no_load_velocity * piston_area / (spool_limit * math.sqrt(supply_pressure))
        valve = ServoValve(
            natural_frequency=w,
            damping=params.b1 / (2 * w),
            spool_gain=spool_limit / rated_current,
            spool_limit=spool_limit,
            flow_coefficient=kv,
            supply_pressure=supply_pressure,
        )
        chamber = ActuatorChamber(
            piston_area=piston_area,
            bulk_modulus=bulk_modulus,
            volume=volume,
            leakage=params.a3 * volume / (4 * bulk_modulus),
        )
        kp = params.a1b0 * piston_area / (params.a2 * valve.flow_gain * w * w * valve.spool_gain)
        controller = ServoController(kp=kp, command_gain=params.gain, current_limit=rated_current)
        return cls(controller, valve, chamber)

    def with_controller(self, **changes) -> ServoHydraulicActuator:
        """A copy with servo-controller fields changed (e.g. ``ki=...``)."""
        return replace(self, controller=replace(self.controller, **changes))
