"""The master's side of an MR damper's current driver node: set-point RPDO, actual-current TPDO.

The experimental site of a semi-active test has two devices on its bus: the actuator's CiA 408
node (:class:`~rths.bus.canopen_master.CanMaster`) and the damper's current driver
(:mod:`rths.emulator.current_driver_node` emulates one; its wire is
:mod:`rths.bus.current_driver_proto`).  :class:`CurrentDriverClient` rides on the actuators' master: the
same bus, the same SYNC, the master's heartbeat and EMCY watch (:meth:`CanMaster.watch`), and
the master waits for the driver's TPDO1 in every cycle like for the actuators' TPDOs
(:attr:`CanMaster.cyclic_tpdos`).  Per step the site sends the current set-point
(:meth:`CurrentDriverClient.send`, RPDO1 of transmission type 1: applied at the next SYNC) and
reads back the actual current and the driver status of that cycle.

References
----------
CiA 301 v4.2.0, CANopen application layer and communication profile, CAN in Automation, 2011.
"""

from __future__ import annotations

import can
import canopen

from rths.bus.canopen_master import CanMaster
from rths.bus.canopen_proto import check_node_id
from rths.bus.current_driver_proto import (
    ACTUAL_COB_BASE,
    SETPOINT_COB_BASE,
    STATUS_ENABLED,
    STATUS_FAULT,
    DriverObj,
    current_driver_eds_path,
    decode_actual,
    encode_setpoint,
)
from rths.errors import ProtocolError

__all__ = ["CurrentDriverClient", "DRIVER_PRODUCT_CODE"]

#: Identity 0x1018.2 of the rths current driver (its EDS; the device has no CiA profile).
DRIVER_PRODUCT_CODE = 0x2100


class CurrentDriverClient:
    """One MR damper current driver, driven through the actuators' :class:`CanMaster`.

    Parameters
    ----------
    master : CanMaster
        The master of the actuator nodes on the same bus; the driver is watched by it.
    node_id : int
        The driver's node id.
    eds : path, optional
        The driver's EDS (default: the shipped one).
    sdo_timeout : float
        SDO response timeout (s).

    Attributes
    ----------
    actual : float
        The actual coil current (A) of the last cycle whose TPDO1 arrived.
    status : int
        The driver status (0x2112) of that cycle.
    cycle : int
        Its cycle counter (0 before the first).
    """

    def __init__(self, master: CanMaster, node_id: int, *, eds=None, sdo_timeout: float = 1.0) -> None:
        self.master = master
        self.node_id = nid = check_node_id(node_id)
        self.eds = str(eds or current_driver_eds_path())
        self.node = canopen.RemoteNode(nid, self.eds)
        self.node.sdo.RESPONSE_TIMEOUT = sdo_timeout
        master.watch(nid)
        master.network.add_node(self.node)
        master.cyclic_tpdos[ACTUAL_COB_BASE + nid] = self._on_actual
        self._msg = can.Message(arbitration_id=SETPOINT_COB_BASE + nid, data=bytes(4), is_extended_id=False)
        self.actual = 0.0
        self.status = 0
        self.cycle = 0
        self.setpoint = 0.0

    # ------------------------------------------------------------------ service
    def read(self, key: tuple[int, int]):
        """SDO read of one of the driver's objects."""
        self.master.set_phase("service")
        return self._var(key).raw

    def write(self, key: tuple[int, int], value) -> None:
        """SDO write of one of the driver's objects."""
        self.master.set_phase("service")
        self._var(key).raw = value

    def _var(self, key: tuple[int, int]):
        index, sub = key
        obj = self.node.sdo[index]
        return obj if isinstance(obj, canopen.sdo.Variable) else obj[sub]

    def check_device(self) -> None:
        """The node must be an rths current driver (identity product code 0x2100)."""
        code = self.read((0x1018, 2))
        if code != DRIVER_PRODUCT_CODE:
            raise ProtocolError(f"node {self.node_id}: product code 0x{code:08X} is not an rths current driver "
                                f"(0x{DRIVER_PRODUCT_CODE:08X})")

    def parameters(self) -> tuple[float, float, float]:
        """``(time constant s, rated current A, set-point range A)`` as the driver reports them (0x2120)."""
        return (float(self.read(DriverObj.TIME_CONSTANT)), float(self.read(DriverObj.RATED_CURRENT)),
                float(self.read(DriverObj.SETPOINT_RANGE)))

    def start(self) -> None:
        """NMT start: the driver applies the set-points it receives from the next SYNC on."""
        self.master.set_phase("service")
        self.node.nmt.send_command(0x01)
        self.actual, self.status, self.cycle, self.setpoint = 0.0, 0, 0, 0.0

    def halt(self) -> None:
        """NMT pre-operational (the driver's fail-safe: zero current), then reset a latched fault."""
        self.master.set_phase("service")
        self.node.nmt.send_command(0x80)
        if self.read(DriverObj.ERROR_REGISTER):   # a latched fault (EMCY sent): clear it
            self.write(DriverObj.FAULT_RESET, 1)

    # ------------------------------------------------------------------ cyclic
    def send(self, current: float) -> None:
        """RPDO1: the current set-point (A, sent in mA) of the coming cycle."""
        m = self.master
        if m.phase != "cyclic":
            m.set_phase("cyclic")
        k = m.k + 1
        self._msg.data = bytearray(encode_setpoint(current, k & 0xFFFF))
        self.setpoint = float(current)
        m.bus.send(self._msg)
        if m.frame_hook is not None:
            m.frame_hook("tx", self._msg.arbitration_id, self._msg.data, k)

    def _on_actual(self, data, want: int) -> bool:
        """The cycle's TPDO1 (True), or a stale one of an earlier cycle (False, ignored)."""
        try:
            actual, cycle, status = decode_actual(data)
        except Exception:  # noqa: BLE001 - struct.error: a mapping that is not the configured one
            raise ProtocolError(f"current driver node {self.node_id}: TPDO1 of {len(data)} bytes is not the "
                                "rths layout (current, cycle, status)") from None
        if cycle != want:
            return False
        self.actual, self.cycle, self.status = actual, cycle, status
        return True

    def problem(self) -> str | None:
        """Why the driver's last status stops the test (not enabled, or a fault), or None."""
        if self.status & STATUS_FAULT:
            return f"current driver node {self.node_id} reports a fault (status 0x{self.status:02X})"
        if not self.status & STATUS_ENABLED:
            return f"current driver node {self.node_id} is not enabled (status 0x{self.status:02X})"
        return None
