"""rths.controllers: outer-loop actuator control and delay compensation.

Importing this package registers every controller in :data:`rths.controllers.base.CONTROLLERS`.
Each controller module is imported here; add new ones to ``_MODULES``.
"""

from importlib import import_module

from rths.controllers.base import CONTROLLERS, Controller, available, make_controller, register

_MODULES = ["basic", "extrapolation", "feedforward", "inverse", "adaptive", "mcsmd", "efc", "model_based", "mimo"]

for _m in _MODULES:
    import_module(f"rths.controllers.{_m}")

__all__ = ["CONTROLLERS", "Controller", "available", "make_controller", "register"]
