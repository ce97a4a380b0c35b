"""rths.structures: structural models, partitioning, benchmark cases, ground motions, integrators.

Models and data are pure numerics (no I/O beyond reading record files).

Its modules::

    ``models``, ``hysteresis``   linear and hysteretic MDOF models, damping
    ``partition``, ``benchmark``  numerical/experimental split; the vRTHS benchmark's cases, its reference
    ``ground_motion``            records (built-in El Centro, PEER AT2, CSV)
    ``response``                 exact linear responses (the references)
    ``integrators``              the time integrators (a package; re-exported lazily here)
    ``substructure``             the built-in numerical substructures of the hybrid loop
    ``batch``                    the linear substructure for a batch of runs
    ``opensees``                 an OpenSees model as the numerical substructure; ``opensees_integrators``
                                 its integrators by name, ``opensees_spec`` the test definition's table
    ``validation``               the matrix checks
"""

from __future__ import annotations

import importlib
from typing import Any

from .benchmark import BenchmarkCase, structure_from_spec, vrths_case
from .ground_motion import GroundMotion, elcentro, load_record, read_at2, read_csv
from .hysteresis import BoucWenStorey, HystereticShearBuilding, drift_matrix
from .models import LinearStructure, modal_damping, rayleigh_damping, shear_building
from .partition import Partition, actuator_map, earthquake_load, split

__all__ = [
    "LinearStructure", "rayleigh_damping", "modal_damping", "shear_building",
    "BoucWenStorey", "HystereticShearBuilding", "drift_matrix",
    "Partition", "split", "earthquake_load", "actuator_map",
    "BenchmarkCase", "vrths_case", "structure_from_spec",
    "GroundMotion", "elcentro", "read_at2", "read_csv", "load_record",
]


def __getattr__(name: str) -> Any:
    if name == "integrators":
        return importlib.import_module(".integrators", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
