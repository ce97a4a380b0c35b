"""The MR damper's current driver as a CANopen (CiA 301) node: the experimental site's second device.

Beside the actuator's CiA 408 node (:mod:`rths.emulator.can_node`) the damper has its own
device on the bus: a current driver whose set-point the semi-active controller of the numerical
site commands every step.  The node has the object dictionary of the shipped EDS
``bus/data/rths_current_driver.eds`` (no standard device profile fits a current driver, so
the set-point and the actual value are vendor objects), NMT slave, SDO server, heartbeat
producer and EMCY, built from the same pieces as the actuator node
(:class:`~rths.bus.canopen_proto.ObjectStore`, :class:`~rths.bus.canopen_proto.SdoServer`,
:class:`~rths.bus.canopen_proto.PdoCodec`).

Objects
-------
- 0x2100 *current set-point* (INTEGER16, mA, rw, in RPDO1 with the set-point counter 0x2103);
  RPDO1 has transmission type 1: a set-point received between two SYNCs is applied at the next
  SYNC, for the physics sample(s) that SYNC starts.
- 0x2110 *current actual value* (INTEGER16, mA), 0x2111 cycle counter, 0x2112 driver status in
  TPDO1, sent after the physics of every SYNC.  Status bits: 0 enabled (OPERATIONAL, no fault),
  1 current at the driver's limit, 2 set-point clipped to the range, 3 fault present.
- 0x2120 driver parameters (REAL32: time constant s, rated current A, set-point range A): read
  from the damper's :class:`~rths.emulator.mr_damper.CurrentDriver` at start (or set by the
  ``settings``), written back to it when changed by SDO in PRE-OPERATIONAL.
- 0x2130.1 last fault (EMCY code), 0x2130.2 fault reset (write 1).

Fail-safe: outside OPERATIONAL, or after a fault, the applied set-point is 0 mA: the damper falls
back to passive-off, the fail-safe of an MR damper (Spencer et al. 1997).  The RPDO1 event timer
0x1400.5 (ms) is the set-point watchdog: a gap longer than it is a fault, EMCY 0x8250, latched
until 0x2130.2 is written or the node is reset.

The node keeps no socket.  The host calls, per SYNC::

    driver.sync(now)            # before the physics: the set-point goes to the damper
    ... the setup advances its samples ...
    frames = driver.publish(now)   # after: TPDO1 with the damper's actual current

and :meth:`CurrentDriverNode.handle`, :meth:`~CurrentDriverNode.tick`,
:meth:`~CurrentDriverNode.boot`, :meth:`~CurrentDriverNode.shutdown` as for
:class:`~rths.emulator.can_node.CanNode`.

References
----------
CiA 301 v4.2.0, CANopen application layer and communication profile, CAN in Automation, 2011.
"""

from __future__ import annotations

import math
import struct
from typing import Protocol

from rths.bus.canopen_proto import (
    ABORT,
    EMCY_BASE,
    HEARTBEAT_BASE,
    SDO_RX_BASE,
    SDO_TX_BASE,
    Emcy,
    NmtCommand,
    NmtState,
    ObjectStore,
    PdoCodec,
    SdoAbort,
    SdoServer,
)
from rths.bus.current_driver_proto import (
    CURRENT_UNIT,
    STATUS_AT_LIMIT,
    STATUS_CLIPPED,
    STATUS_ENABLED,
    STATUS_FAULT,
    DriverObj,
    current_driver_eds_path,
    milliamps,
)

from .can_node import Frame, PdoDevice

__all__ = ["CurrentDriverNode", "DamperCurrent"]

class DamperCurrent(Protocol):
    """What the node drives: the damper's driver set-point and its actual current."""

    current: float

    def set_current_command(self, i_sp: float) -> None:
        ...


class CurrentDriverNode(PdoDevice):
    """The emulated current driver of an MR damper: one CANopen node (module notes).

    Parameters
    ----------
    node_id : int
        CANopen node id, 1-127.
    dt : float
        The physics sample period (s).
    damper : object with ``set_current_command(i)`` and ``current``
        The physics the driver feeds, e.g. an
        :class:`~rths.emulator.damper_transfer_system.MRDamperTransferSystem` or an
        :class:`~rths.emulator.mr_damper.MRDamper`.
    settings : dict, optional
        Initial object values ``{(index, sub): value}`` over the EDS defaults.
    eds : path, optional
        The EDS; defaults to the shipped one.

    Attributes
    ----------
    nmt : NmtState
    fault : int
        The latched fault's EMCY code, 0 when none.
    setpoint : float
        The set-point (A) applied at the last SYNC (0 in the fail-safe).
    """

    n_tpdo = 1   # the actual current (its object dictionary has one TPDO)

    def __init__(self, node_id: int, dt: float, damper: DamperCurrent, settings: dict | None = None,
                 eds=None) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive sample period in seconds, got {dt!r}")
        if not callable(getattr(damper, "set_current_command", None)) or not hasattr(damper, "current"):
            raise ValueError("damper must have set_current_command(i) and a current attribute "
                             "(an MRDamperTransferSystem or an MRDamper)")
        self._eds = eds or current_driver_eds_path()
        self._settings = dict(settings or {})
        self.node_id = node_id
        self.dt = float(dt)
        self.damper = damper
        self._load()
        self.nmt = NmtState.BOOTUP
        self.cycle = 0
        self.fault = 0
        self.fault_detail = ""
        self.faults: list[Emcy] = []
        self.setpoint = 0.0
        self._clipped = False
        self._last_rpdo: float | None = None
        self._next_heartbeat = 0.0
        self._rpdo: dict[int, PdoCodec] = {}
        self._tpdo: list[tuple[int, PdoCodec]] = []
        self._outbox: list[Frame] = []

    # ------------------------------------------------------------------ life cycle
    def boot(self, now: float) -> list[Frame]:
        """Power on: PRE-OPERATIONAL, set-point 0; returns the boot-up message."""
        self.nmt = NmtState.PRE_OPERATIONAL
        self.cycle = 0
        self._apply(0.0)
        self._next_heartbeat = now + self._heartbeat_period()
        return [(HEARTBEAT_BASE + self.node_id, bytes((NmtState.BOOTUP,)))]

    def shutdown(self) -> list[Frame]:
        """Final frames on a clean shutdown: set-point 0, EMCY 0xFF10, heartbeat STOPPED."""
        self._apply(0.0)
        self.nmt = NmtState.STOPPED
        return [self._emcy_frame(0xFF10), (HEARTBEAT_BASE + self.node_id, bytes((NmtState.STOPPED,)))]

    def attach(self, damper: DamperCurrent) -> None:
        """Drive ``damper`` from now on (a host that rebuilt its physics), with the driver
        parameters this node holds (0x2120) and the set-point it applies."""
        self.damper = damper
        self._sync_driver_parameters()
        damper.set_current_command(self.setpoint)

    # ------------------------------------------------------------------ frame intake
    def handle(self, cob_id: int, data: bytes, now: float) -> list[Frame]:
        """Consume one frame addressed to this node (NMT, SDO, RPDO); return frames to send.

        A SYNC is not consumed here: the host calls :meth:`sync` and :meth:`publish` around its
        physics.
        """
        nid = self.node_id
        if cob_id == 0:
            if len(data) >= 2 and data[1] in (0, nid):
                self._nmt(data[0], now)
        elif cob_id == SDO_RX_BASE + nid:
            response = self.sdo.handle(bytes(data))
            if response is not None:
                self._outbox.append((SDO_TX_BASE + nid, response))
        elif cob_id in self._rpdo and self.nmt == NmtState.OPERATIONAL:
            codec = self._rpdo[cob_id]
            try:
                values = codec.unpack(bytes(data))
            except struct.error:
                return self._drain()
            for key, value in zip(codec.keys, values):
                self.store[key] = value
            self._last_rpdo = now
        return self._drain()

    def _nmt(self, command: int, now: float) -> None:
        if command == NmtCommand.START:
            try:
                self._compile_pdos()
            except SdoAbort as exc:  # a bad mapping: stay pre-operational, tell the master
                self._raise_fault(0x6100, str(exc))
                return
            self.nmt = NmtState.OPERATIONAL
            self.cycle = 0
            self._last_rpdo = None
        elif command in (NmtCommand.STOP, NmtCommand.PRE_OPERATIONAL):
            self.nmt = NmtState.STOPPED if command == NmtCommand.STOP else NmtState.PRE_OPERATIONAL
            self._apply(0.0)
        elif command in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            if command == NmtCommand.RESET_NODE:
                self._load()
                self.fault = 0
            self._outbox.extend(self.boot(now))

    # ------------------------------------------------------------------ cyclic path
    def sync(self, now: float) -> None:
        """On SYNC, before the physics: the watchdog, then the set-point to the damper."""
        self._watchdog(now)
        values = self.store.values
        if self.nmt == NmtState.OPERATIONAL and not self.fault:
            self._apply(values[DriverObj.CURRENT_SETPOINT] * CURRENT_UNIT)
        else:
            self._apply(0.0)

    def publish(self, now: float) -> list[Frame]:  # noqa: ARG002 - the interface's signature
        """After the physics of one SYNC: the actual current into 0x2110, then TPDO1."""
        values = self.store.values
        actual = float(self.damper.current)
        values[DriverObj.CURRENT_ACTUAL] = milliamps(actual)
        rated = values[DriverObj.RATED_CURRENT]
        status = (STATUS_ENABLED if self.nmt == NmtState.OPERATIONAL and not self.fault else 0)
        status |= STATUS_AT_LIMIT if abs(actual) >= rated * (1 - 1e-9) else 0
        status |= STATUS_CLIPPED if self._clipped else 0
        status |= STATUS_FAULT if self.fault else 0
        values[DriverObj.STATUS] = status
        if self.nmt != NmtState.OPERATIONAL:
            return self._drain()
        self.cycle = (self.cycle + 1) & 0xFFFF
        values[DriverObj.CYCLE_COUNTER] = self.cycle
        frames = self._outbox
        for cob_id, codec in self._tpdo:
            frames.append((cob_id, codec.pack(*[values[k] for k in codec.keys])))
        return self._drain()

    # ------------------------------------------------------------------ internals
    def _apply(self, current: float) -> None:
        """Give ``current`` (A) to the damper's driver, clipped to the set-point range."""
        limit = self.store.values[DriverObj.SETPOINT_RANGE]
        clipped = min(max(current, -limit), limit)
        self._clipped = clipped != current
        self.setpoint = clipped
        self.damper.set_current_command(clipped)

    def _armed(self) -> bool:
        return self.nmt == NmtState.OPERATIONAL and not self.fault and self._last_rpdo is not None

    def _watchdog(self, now: float) -> None:
        timer = self.store.values[DriverObj.RPDO1_EVENT_TIMER]
        if timer and self._armed() and now - self._last_rpdo > timer * 1e-3:
            self._raise_fault(0x8250, f"no RPDO1 for {timer} ms")

    def _raise_fault(self, code: int, detail: str = "") -> None:
        """Latch a fault: set-point 0 (passive-off), error register, EMCY."""
        self.fault = code
        self.fault_detail = detail
        self.store[DriverObj.LAST_FAULT] = code
        self.store[DriverObj.ERROR_REGISTER] = 0x11 if code >> 12 == 8 else 0x01
        self._apply(0.0)
        self._outbox.append(self._emcy_frame(code))

    def _reset_fault(self, value: int) -> None:
        if value and self.fault:
            self.fault = 0
            self.store[DriverObj.ERROR_REGISTER] = 0
            self._last_rpdo = None  # the watchdog re-arms on the next set-point
            self._outbox.append(self._emcy_frame(0x0000))

    def _emcy_frame(self, code: int) -> Frame:
        """EMCY with vendor bytes: set-point (mA, i16), cycle counter (u16), 1 zero byte."""
        emcy = Emcy(code, self.store.values[DriverObj.ERROR_REGISTER],
                    struct.pack("<hHx", milliamps(self.setpoint), self.cycle))
        self.faults.append(emcy)
        return (EMCY_BASE + self.node_id, emcy.encode())

    def _load(self) -> None:
        """A fresh object dictionary: EDS defaults, then the settings, then the SDO hooks."""
        self.store = ObjectStore(self._eds, self.node_id)
        self.sdo = SdoServer(self.store)
        self.store[DriverObj.SAMPLE_RATE] = round(1.0 / self.dt)
        driver = getattr(self.damper, "driver", None)
        if driver is not None:  # the device reports the hardware it drives
            self.store[DriverObj.TIME_CONSTANT] = driver.time_constant
            self.store[DriverObj.RATED_CURRENT] = driver.rated_current
            self.store[DriverObj.SETPOINT_RANGE] = driver.setpoint_range
        for key, value in self._settings.items():
            self.store.variable(*key)
            self.store[key] = value
        self._sync_driver_parameters()
        store = self.store
        store.on_write(*DriverObj.FAULT_RESET, self._reset_fault)
        for key in (DriverObj.TIME_CONSTANT, DriverObj.RATED_CURRENT, DriverObj.SETPOINT_RANGE):
            store.on_write(*key, self._parameter_write(key))
        for base in (0x1400, 0x1401, 0x1600, 0x1601, 0x1800, 0x1A00):
            for sub in range(0, 9):
                if (base, sub) in store.values:
                    store.on_write(base, sub, self._pdo_write(base, sub))

    def _sync_driver_parameters(self) -> None:
        """Give the damper's :class:`CurrentDriver` the values of 0x2120, where it has one."""
        from dataclasses import replace

        values = self.store.values
        driver = getattr(self.damper, "driver", None)
        if driver is None:
            return
        self.damper.driver = replace(driver, time_constant=float(values[DriverObj.TIME_CONSTANT]),
                                     rated_current=float(values[DriverObj.RATED_CURRENT]),
                                     setpoint_range=float(values[DriverObj.SETPOINT_RANGE]))

    def _parameter_write(self, key):
        def hook(value) -> None:
            if self.nmt == NmtState.OPERATIONAL:
                raise SdoAbort(ABORT["state"], "change the driver parameters in PRE-OPERATIONAL")
            if not (math.isfinite(value) and value > 0):
                raise SdoAbort(ABORT["range"], f"0x{key[0]:04X}.{key[1]} must be positive")
            values = dict(self.store.values)
            values[key] = value
            if values[DriverObj.SETPOINT_RANGE] < values[DriverObj.RATED_CURRENT]:
                raise SdoAbort(ABORT["range"], "the set-point range must cover the rated current")
            self.store[key] = value
            self._sync_driver_parameters()
        return hook

