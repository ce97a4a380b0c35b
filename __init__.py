"""rths: distributed real-time hybrid simulation (RTHS) of structures.

Subpackages, bottom layer first (a module imports only from its own package and those below it;
``tests/test_layers.py`` holds the order)
-----------
seams        The typed seams of the hybrid loop (numerical substructure, experimental site and
             setup, controller), importable from every package; ``errors`` the error kinds.
structures   Linear and hysteretic MDOF models, partitioning, integrators, ground motions.
emulator     Physics of the lab: servo-hydraulic transfer system with control-structure
             interaction, sensors and converters, limits; the CAN nodes and their host process.
bus          The wire: CAN (CANopen) and zenoh.
identification  The transfer system's model from measured data: frequency responses and fits.
controllers  Outer-loop actuator control and delay compensation.
analysis     Evaluation criteria, recordings read back, stability, plots.
config       Test definitions, read and validated in one place.
sites        The hybrid loop and the processes users launch (loop, lab, recording, distributed).
experiments  The benchmark and the seed's experiments (MR damper, multi-actuator, shake table).
cli          The ``rths`` command line.
"""

__version__ = "0.1.0"
