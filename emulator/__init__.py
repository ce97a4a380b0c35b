"""rths.emulator: physics of the emulated lab.

Servo-hydraulic transfer systems with control-structure interaction (the virtual RTHS
benchmark's linear plant and a nonlinear physical model), their components, the specimen,
sensors and converters, limits, parameter perturbation and the experimental setup that chains
them in the step interface.  No I/O: the CAN device node wraps these objects.
"""

from .limits import BENCHMARK_LIMITS, Limits
from .perturbation import PERTURBATION_SIGMA, perturbed, perturbed_set
from .sensors import DISPLACEMENT_M_PER_V, FORCE_N_PER_V, NOISE_RMS_F, NOISE_RMS_X, BandLimitedNoise, Converter
from .servo import ActuatorChamber, ServoController, ServoHydraulicActuator, ServoValve
from .setup import EmulatedSetup, benchmark_setup
from .specimen import Specimen
from .transfer_system import (
                      BENCHMARK_PARAMS,
                      PHYSICAL_ACTUATOR,
                      LinearTransferSystem,
                      PhysicalTransferSystem,
                      ServoHydraulicParams,
                      TransferSystem,
)

__all__ = [
    "ActuatorChamber", "BENCHMARK_LIMITS", "BENCHMARK_PARAMS", "BandLimitedNoise", "Converter",
    "DISPLACEMENT_M_PER_V", "EmulatedSetup", "FORCE_N_PER_V", "Limits", "LinearTransferSystem",
    "NOISE_RMS_F", "NOISE_RMS_X", "PERTURBATION_SIGMA", "PHYSICAL_ACTUATOR",
    "PhysicalTransferSystem", "ServoController", "ServoHydraulicActuator", "ServoHydraulicParams",
    "ServoValve", "Specimen", "TransferSystem", "benchmark_setup", "perturbed", "perturbed_set",
]
