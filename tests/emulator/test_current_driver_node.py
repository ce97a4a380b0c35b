"""The MR damper's current driver node: frame by frame, and with the canopen package over python-can."""

import math
import struct
import threading
import time

import canopen
import pytest

from rths.bus.can import open_bus
from rths.bus.canopen_proto import SYNC_ID, Emcy, NmtState
from rths.bus.current_driver_proto import (
    STATUS_AT_LIMIT,
    STATUS_CLIPPED,
    STATUS_ENABLED,
    STATUS_FAULT,
    DriverObj,
    current_driver_eds_path,
    decode_actual,
    encode_setpoint,
)
from rths.emulator.current_driver_node import CurrentDriverNode
from rths.emulator.damper_transfer_system import MRDamperTransferSystem
from rths.emulator.mr_damper import CurrentDriver

DT = 1 / 1024
NID = 5


def _sdo_write(node, key, value, fmt):
    payload = struct.pack("<" + fmt, value)
    n = 4 - len(payload)
    req = bytes([0x23 | n << 2]) + key[0].to_bytes(2, "little") + bytes([key[1]]) + payload.ljust(4, b"\x00")
    return node.handle(0x600 + node.node_id, req, 0.0)[0][1]


def _emcys(frames):
    return [Emcy.decode(d) for cob, d in frames if cob == 0x80 + NID]


@pytest.fixture
def damper():
    return MRDamperTransferSystem(dt=DT, driver=CurrentDriver(0.025, 2.5, 5.0))


@pytest.fixture
def node(damper):
    n = CurrentDriverNode(NID, DT, damper)
    assert n.boot(0.0) == [(0x700 + NID, b"\x00")]
    assert n.nmt == NmtState.PRE_OPERATIONAL
    return n


def _cycle(node, damper, now, samples=1):
    """What the host does on one SYNC: set-point in, physics, TPDO out."""
    node.sync(now)
    for _ in range(samples):
        damper.step(0.0)
    return node.publish(now)


def test_setpoint_is_applied_on_sync_and_the_actual_current_comes_back(node, damper):
    node.handle(0x000, bytes((0x01, NID)), 0.0)                      # NMT start
    assert node.nmt == NmtState.OPERATIONAL
    assert node.handle(0x200 + NID, encode_setpoint(1.234, 7), 0.0) == []
    assert damper.current_command == 0.0                               # not before the SYNC
    frames = _cycle(node, damper, 0.001)
    assert damper.current_command == pytest.approx(1.234)
    ((cob, data),) = frames
    actual, cycle, status = decode_actual(data)
    assert cob == 0x180 + NID and cycle == 1 and status == STATUS_ENABLED
    assert actual == pytest.approx(round(damper.current * 1e3) * 1e-3)
    assert actual == pytest.approx(1.234 * (1 - math.exp(-DT / 0.025)), abs=1e-3)  # one sample of the rise
    for k in range(200):
        frames = _cycle(node, damper, 0.002 + k * DT)
    assert decode_actual(frames[0][1])[0] == pytest.approx(1.234, abs=1e-3)
    assert node.store[DriverObj.SETPOINT_COUNTER] == 7


def test_fail_safe_is_passive_off_outside_operational(node, damper):
    _sdo_write(node, DriverObj.CURRENT_SETPOINT, 2000, "h")           # 2 A by SDO, pre-operational
    assert _cycle(node, damper, 0.0) == []                             # no TPDO before OPERATIONAL
    assert node.setpoint == 0.0 and damper.current_command == 0.0
    node.handle(0x000, bytes((0x01, 0)), 0.0)                         # start all nodes
    _cycle(node, damper, 0.001)
    assert damper.current_command == pytest.approx(2.0)
    node.handle(0x000, bytes((0x80, NID)), 0.002)                     # pre-operational again
    assert damper.current_command == 0.0


def test_setpoint_watchdog_faults_to_zero_current_until_reset(node, damper):
    _sdo_write(node, (0x1400, 5), 10, "H")                             # 10 ms event timer
    node.handle(0x000, bytes((0x01, NID)), 0.0)
    node.handle(0x200 + NID, encode_setpoint(2.5, 1), 1.000)
    _cycle(node, damper, 1.001)
    assert not _emcys(node.tick(1.009))
    (emcy,) = _emcys(node.tick(1.0115))
    assert emcy.code == 0x8250 and emcy.register & 0x10
    assert node.fault == 0x8250 and damper.current_command == 0.0
    _, _, status = decode_actual(_cycle(node, damper, 1.012)[0][1])
    assert status & STATUS_FAULT and not status & STATUS_ENABLED
    node.handle(0x200 + NID, encode_setpoint(2.5, 2), 1.013)          # ignored while faulted
    _cycle(node, damper, 1.014)
    assert damper.current_command == 0.0
    _sdo_write(node, DriverObj.FAULT_RESET, 1, "B")
    assert node.fault == 0
    node.handle(0x200 + NID, encode_setpoint(2.5, 3), 1.015)
    _cycle(node, damper, 1.016)
    assert damper.current_command == pytest.approx(2.5)


def test_setpoint_beyond_the_range_is_clipped_and_reported(node, damper):
    node.handle(0x000, bytes((0x01, NID)), 0.0)
    node.handle(0x200 + NID, encode_setpoint(9.0, 1), 0.0)
    for k in range(300):
        frames = _cycle(node, damper, k * DT)
    actual, _, status = decode_actual(frames[0][1])
    assert damper.current_command == 5.0                               # the driver's range
    assert actual == pytest.approx(2.5)                                # held at the rating
    assert status & STATUS_CLIPPED and status & STATUS_AT_LIMIT


def test_driver_parameters_by_sdo_reach_the_physics_in_pre_operational_only(node, damper):
    assert node.store[DriverObj.TIME_CONSTANT] == pytest.approx(0.025)   # read from the damper's driver
    assert _sdo_write(node, DriverObj.TIME_CONSTANT, 0.04, "f")[0] == 0x60
    assert damper.driver.time_constant == pytest.approx(0.04)
    bad = _sdo_write(node, DriverObj.SETPOINT_RANGE, 1.0, "f")         # below the 2.5 A rating
    assert bad[0] == 0x80 and struct.unpack_from("<I", bad, 4)[0] == 0x06090030
    node.handle(0x000, bytes((0x01, NID)), 0.0)
    locked = _sdo_write(node, DriverObj.TIME_CONSTANT, 0.05, "f")
    assert locked[0] == 0x80 and struct.unpack_from("<I", locked, 4)[0] == 0x08000022
    assert damper.driver.time_constant == pytest.approx(0.04)


def test_heartbeat_and_shutdown(node):
    _sdo_write(node, DriverObj.HEARTBEAT_TIME, 50, "H")
    beats = [t for t in [i * 1e-3 for i in range(500)] if node.tick(t)]
    assert len(beats) == pytest.approx(10, abs=1)
    frames = node.shutdown()
    assert _emcys(frames)[0].code == 0xFF10
    assert (0x700 + NID, bytes((NmtState.STOPPED,))) in frames
    with pytest.raises(ValueError, match="set_current_command"):
        CurrentDriverNode(NID, DT, object())


class _Host:
    """A minimal emulator host for one driver node on a python-can bus (the real host is the lead's)."""

    def __init__(self, bus, node, damper):
        self.bus, self.node, self.damper = bus, node, damper
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)

    def send(self, frames):
        import can

        for cob, data in frames:
            self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))

    def run(self):
        self.send(self.node.boot(time.monotonic()))
        while not self.stop.is_set():
            msg = self.bus.recv(0.01)
            now = time.monotonic()
            if msg is not None:
                if msg.arbitration_id == SYNC_ID:
                    self.node.sync(now)
                    self.damper.step(0.0)
                    self.send(self.node.publish(now))
                else:
                    self.send(self.node.handle(msg.arbitration_id, bytes(msg.data), now))
            self.send(self.node.tick(now))


def test_canopen_remote_node_configures_commands_and_reads_the_driver(bus_url, damper):
    url = bus_url("virtual")
    host = _Host(open_bus(url), CurrentDriverNode(NID, DT, damper), damper)
    host.thread.start()
    network = canopen.Network(open_bus(url))
    network.connect()
    try:
        remote = canopen.RemoteNode(NID, str(current_driver_eds_path()))
        network.add_node(remote)
        remote.nmt.wait_for_heartbeat(timeout=10)
        assert remote.sdo["Manufacturer device name"].raw == "rths MR damper current driver emulator"
        assert remote.sdo["Driver parameters"]["Rated current"].raw == pytest.approx(2.5)
        remote.sdo["Driver parameters"]["Time constant"].raw = 0.02
        assert damper.driver.time_constant == pytest.approx(0.02)
        remote.tpdo.read(from_od=True)
        remote.rpdo.read(from_od=True)
        remote.nmt.state = "OPERATIONAL"
        deadline = time.monotonic() + 10
        while host.node.nmt != NmtState.OPERATIONAL and time.monotonic() < deadline:
            time.sleep(0.01)
        remote.rpdo[1]["Current set-point"].raw = 1500
        remote.rpdo[1]["Set-point counter"].raw = 1
        remote.rpdo[1].transmit()
        time.sleep(0.05)
        for _ in range(150):
            network.sync.transmit()
            time.sleep(0.002)
        remote.tpdo[1].wait_for_reception(timeout=5)
        assert remote.tpdo[1]["Current actual value"].raw == pytest.approx(1500, abs=2)
        assert remote.tpdo[1]["Driver status"].raw & STATUS_ENABLED
        assert damper.current == pytest.approx(1.5, abs=2e-3)
    finally:
        network.disconnect()
        host.stop.set()
        host.thread.join(5)
        host.bus.shutdown()
