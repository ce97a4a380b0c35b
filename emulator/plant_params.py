"""Parameters of the virtual RTHS benchmark's linear servo-hydraulic plant.

Silva, Gomez, Maghareh, Dyke & Spencer, "Benchmark control problem for real-time hybrid
simulation", Mech. Syst. Signal Process. 135 (2020), and the code values of its released package
"RTHS code RT V23".  Both the linear plant (:mod:`rths.emulator.transfer_system`) and the physical
actuator matched to it (:mod:`rths.emulator.servo`) are built from these, so they live apart from
both.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .specimen import Specimen

__all__ = ["ServoHydraulicParams", "BENCHMARK_PARAMS"]


@dataclass(frozen=True)
class ServoHydraulicParams:
    """Parameters of the benchmark's linear servo-hydraulic plant (Silva et al. 2020, §2).

    Parameters
    ----------
    a1b0 : float
        Servo-controller times servo-valve gain (N/(m s^2) per metre of error).
    a2 : float
        Oil-column stiffness, the gain of the natural velocity feedback (N/m).
    a3 : float
        Actuator leakage pole (1/s).
    b1 : float
        Servo-valve damping term (1/s).
    b2 : float
        Servo-valve stiffness term (1/s^2).
    me : float
        Specimen mass (kg).
    ke : float
        Specimen stiffness (N/m).
    ce : float
        Specimen damping (N s/m).
    gain : float
        Overall gain of the released code (1.0261), applied to the command.
    """

    a1b0: float
    a2: float
    a3: float
    b1: float
    b2: float
    me: float
    ke: float
    ce: float
    gain: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value):
                raise ValueError(f"ServoHydraulicParams.{f.name} must be finite, got {value!r}")
        if self.me <= 0:
            raise ValueError(f"ServoHydraulicParams.me must be a positive mass in kg, got {self.me!r}")

    @property
    def specimen(self) -> Specimen:
        """The single spring-mass specimen ``(me, ce, ke)``."""
        return Specimen.sdof(self.me, self.ce, self.ke)


_ME, _KE = 29.13, 1.19e6
#: The code values of the released benchmark package "RTHS code RT V23" (Silva et al. 2020, §2).
BENCHMARK_PARAMS = ServoHydraulicParams(
    a1b0=2.1283e13,
    a2=4.2297e6,
    a3=3.3,
    b1=425.0,
    b2=9.9976e4,
    me=_ME,
    ke=_KE,
    ce=2 * 0.0097 * float(np.sqrt(_ME * _KE)),
    gain=1.0261,
)
