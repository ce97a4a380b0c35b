"""The wire of an MR damper's current driver node (CiA 301, vendor objects): its objects and PDO codecs.

Shared by the master's side (:class:`rths.bus.current_driver.CurrentDriverClient`) and the node
the emulator runs (:class:`rths.emulator.current_driver_node.CurrentDriverNode`).  The object
dictionary is the shipped EDS ``bus/data/rths_current_driver.eds``: 0x2100 current set-point
and 0x2103 its counter in RPDO1; 0x2110 actual current, 0x2111 cycle counter, 0x2112 driver
status in TPDO1 (status bits: 0 enabled, 1 current at the driver's limit, 2 set-point clipped,
3 fault present); 0x2120 driver parameters; 0x2130 last fault and fault reset.

References
----------
CiA 301 v4.2.0, CANopen application layer and communication profile, CAN in Automation, 2011.
"""

from __future__ import annotations

import struct
from pathlib import Path

from rths.bus.canopen_proto import RPDO_BASE, TPDO_BASE

__all__ = ["DriverObj", "current_driver_eds_path", "encode_setpoint", "decode_actual", "CURRENT_UNIT",
           "SETPOINT_COB_BASE", "ACTUAL_COB_BASE", "STATUS_ENABLED", "STATUS_AT_LIMIT", "STATUS_CLIPPED",
           "STATUS_FAULT", "milliamps"]

#: Amperes per count of 0x2100 and 0x2110 (mA).
CURRENT_UNIT = 1e-3
STATUS_ENABLED, STATUS_AT_LIMIT, STATUS_CLIPPED, STATUS_FAULT = 0x1, 0x2, 0x4, 0x8
_INT16 = (-(2 ** 15), 2 ** 15 - 1)
_SETPOINT_PDO = struct.Struct("<hH")
#: COB-IDs of the default mapping, for a master: set-points to ``0x200 + node`` (RPDO1), actual
#: current from ``0x180 + node`` (TPDO1).
SETPOINT_COB_BASE, ACTUAL_COB_BASE = RPDO_BASE[0], TPDO_BASE[0]
_ACTUAL_PDO = struct.Struct("<hHH")


class DriverObj:
    """(index, sub) of the current driver's objects."""

    DEVICE_TYPE = (0x1000, 0)
    ERROR_REGISTER = (0x1001, 0)
    CYCLE_PERIOD = (0x1006, 0)
    HEARTBEAT_TIME = (0x1017, 0)
    RPDO1_COB_ID = (0x1400, 1)
    RPDO1_EVENT_TIMER = (0x1400, 5)
    CURRENT_SETPOINT = (0x2100, 0)
    SETPOINT_COUNTER = (0x2103, 0)
    CURRENT_ACTUAL = (0x2110, 0)
    CYCLE_COUNTER = (0x2111, 0)
    STATUS = (0x2112, 0)
    TIME_CONSTANT = (0x2120, 1)
    RATED_CURRENT = (0x2120, 2)
    SETPOINT_RANGE = (0x2120, 3)
    LAST_FAULT = (0x2130, 1)
    FAULT_RESET = (0x2130, 2)
    SAMPLE_RATE = (0x2150, 0)


def current_driver_eds_path() -> Path:
    """The EDS of the rths current driver, shipped in :mod:`rths.bus` (``data/``)."""
    from importlib.resources import files

    return Path(str(files("rths.bus") / "data" / "rths_current_driver.eds"))


def milliamps(current: float) -> int:
    """``current`` (A) as INTEGER16 mA, rounded and saturated; NaN reads 0."""
    if current != current:
        return 0
    return round(min(max(current / CURRENT_UNIT, float(_INT16[0])), float(_INT16[1])))


def encode_setpoint(current: float, counter: int) -> bytes:
    """RPDO1 payload of the default mapping: set-point (A, sent in mA) and set-point counter."""
    return _SETPOINT_PDO.pack(milliamps(current), counter & 0xFFFF)


def decode_actual(data: bytes) -> tuple[float, int, int]:
    """TPDO1 payload of the default mapping: ``(actual current A, cycle counter, status)``."""
    ma, cycle, status = _ACTUAL_PDO.unpack(bytes(data))
    return ma * CURRENT_UNIT, cycle, status
