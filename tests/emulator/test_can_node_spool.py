"""CiA 408 spool objects 0x6300 (set-point) and 0x6301 (actual value) on the emulated node:
scaling, the shared valve command with 0x2001, SDO range checks, the canopen package by name,
RPDO/TPDO remapping by SDO, all over real python-can frames."""

import struct
import uuid

import canopen
import numpy as np
import pytest

from rths.bus.can import open_bus
from rths.bus.canopen_proto import ControlMode, Obj, eds_path
from rths.emulator import PHYSICAL_ACTUATOR, LinearTransferSystem
from rths.emulator.can_node import CanNode
from rths.emulator.host import EmulatorHost
from rths.emulator.transfer_system import BENCHMARK_PARAMS as P

DT = 1 / 4096
#: CiA 408: 16384 counts = 100 %; 100 % valve command = the benchmark D/A full scale, 3.8 V x 7.89 mm/V
FULL_SCALE = 3.8 * 7.89e-3
COUNTS = 20                                   # 0x6300 set-point used below: 36.6 um of valve input
NM = round(COUNTS * FULL_SCALE / 16384 * 1e9)  # the same command in 0x2001 units (nm): 36599
SPOOL = {"noise": False, "quantize": False, "nodes": [{"node_id": 1, "control_mode": "closed_loop_spool"}]}


def _sdo(node, key, payload: bytes, upload=False):
    """One expedited SDO request to a bare CanNode; returns the response frame's data."""
    if upload:
        req = bytes([0x40]) + struct.pack("<HB", *key) + b"\x00" * 4
    else:
        req = bytes([0x23 | (4 - len(payload)) << 2]) + struct.pack("<HB", *key) + payload.ljust(4, b"\x00")
    return node.handle(0x600 + node.node_id, req, 0.0)[0][1]


def _abort_code(reply: bytes) -> int:
    assert reply[0] == 0x80, reply
    return struct.unpack_from("<I", reply, 4)[0]


def test_the_two_valve_command_objects_follow_each_other():
    node = CanNode(1, DT, P.gain)
    node.boot(0.0)
    assert _sdo(node, Obj.SPOOL_SETPOINT, struct.pack("<h", COUNTS))[0] == 0x60
    assert node.store[Obj.VALVE_COMMAND] == NM == 36599
    assert _sdo(node, Obj.VALVE_COMMAND, struct.pack("<i", -2 * NM))[0] == 0x60
    assert node.store[Obj.SPOOL_SETPOINT] == -2 * COUNTS           # the last one written wins
    # the INT16 ends: +/-200 % of the D/A full scale; a larger 0x2001 saturates the mirror
    _sdo(node, Obj.SPOOL_SETPOINT, struct.pack("<h", -32768))
    assert node.store[Obj.VALVE_COMMAND] * 1e-9 == pytest.approx(-2 * FULL_SCALE, abs=1e-9)
    _sdo(node, Obj.VALVE_COMMAND, struct.pack("<i", 100_000_000))   # 100 mm: 333 %
    assert node.store[Obj.SPOOL_SETPOINT] == 32767
    # an SDO upload of each returns its own units
    assert struct.unpack_from("<h", _sdo(node, Obj.SPOOL_SETPOINT, b"", upload=True), 4)[0] == 32767
    assert struct.unpack_from("<i", _sdo(node, Obj.VALVE_COMMAND, b"", upload=True), 4)[0] == 100_000_000


def test_a_value_beyond_16_bits_is_an_sdo_abort():
    node = CanNode(1, DT, P.gain)
    node.boot(0.0)
    _sdo(node, Obj.SPOOL_SETPOINT, struct.pack("<h", COUNTS))
    # 40000 does not fit INTEGER16: sent as 32 bits it is a length mismatch (CiA 301 0x06070010)
    assert _abort_code(_sdo(node, Obj.SPOOL_SETPOINT, struct.pack("<i", 40000))) == 0x06070010
    assert node.store[Obj.SPOOL_SETPOINT] == COUNTS and node.store[Obj.VALVE_COMMAND] == NM
    # the actual value is read-only (0x06010002)
    assert _abort_code(_sdo(node, Obj.SPOOL_ACTUAL, struct.pack("<h", 1))) == 0x06010002


def test_actual_value_on_the_benchmark_plant_is_the_applied_valve_input():
    node = CanNode(1, DT, P.gain)
    node.boot(0.0)
    _sdo(node, Obj.CONTROL_MODE, struct.pack("<b", ControlMode.CLOSED_LOOP_SPOOL))
    _sdo(node, Obj.SPOOL_SETPOINT, struct.pack("<h", -COUNTS))
    node.command(1e-3)                                   # DISABLED: valve centred, 0
    node.publish(1e-3, 0.0, 0.0, (1e-3, 0.0, 0.0), 0.0)
    assert node.store[Obj.SPOOL_ACTUAL] == 0
    node.handle(0x000, b"\x01\x01", 0.0)
    _sdo(node, Obj.CONTROL_WORD, struct.pack("<H", 0x7))
    node.command(1e-3)
    node.publish(1e-3, 0.0, 0.0, (1e-3, 0.0, 0.0), 0.0)
    assert node.store[Obj.SPOOL_ACTUAL] == -COUNTS
    _sdo(node, Obj.VALVE_COMMAND, struct.pack("<i", -100_000_000))   # -333 %: saturates
    node.command(1e-3)
    node.publish(1e-3, 0.0, 0.0, (1e-3, 0.0, 0.0), 0.0)
    assert node.store[Obj.SPOOL_ACTUAL] == -32768


def _reference_spool_run(n: int, v: float) -> np.ndarray:
    """Spool mode by hand: the benchmark plant with u = (v + x) / g each sample (module notes)."""
    ts = LinearTransferSystem(P, DT)
    out = []
    for _ in range(n):
        x, _ = ts.step((v + ts.displacement) / P.gain)
        out.append(x)
    return np.array(out)


def test_sdo_write_of_0x6300_moves_the_actuator_as_0x2001_does():
    from rths.sites.lab.can_setup import open_can_setup

    n = 300
    with open_can_setup(f"virtual:{uuid.uuid4().hex}", config=SPOOL) as setup:
        m = setup.master
        m.sdo_write(1, Obj.VALVE_COMMAND, NM)                   # what the rths master sends
        assert m.sdo_read(1, Obj.SPOOL_SETPOINT) == COUNTS
        by_2001 = np.array([setup.step(0.0)[0] for _ in range(n)])   # RPDO1 only: 0x2001 stays
        assert m.sdo_read(1, Obj.SPOOL_ACTUAL) == COUNTS      # benchmark plant: the valve input
        setup.reset()
        m.sdo_write(1, Obj.VALVE_COMMAND, 0)
        assert m.sdo_read(1, Obj.SPOOL_SETPOINT) == 0
        m.sdo_write(1, Obj.SPOOL_SETPOINT, COUNTS)              # what a generic CiA 408 master sends
        assert m.sdo_read(1, Obj.VALVE_COMMAND) == NM
        by_6300 = np.array([setup.step(0.0)[0] for _ in range(n)])
    np.testing.assert_array_equal(by_6300, by_2001)
    # the known scaling: 20 counts = 20 / 16384 x 29.982 mm of valve input, open loop
    expect = _reference_spool_run(n, COUNTS / 16384 * FULL_SCALE)
    np.testing.assert_allclose(by_6300, expect, rtol=2e-5, atol=1e-9)   # 0x2001 rounds to 1 nm
    # it moved (400 A/D LSBs); slowly, open loop: static 99 um per count, leakage pole a3 = 3.3/s
    assert by_6300[-1] > 9e-5


def _network(url):
    network = canopen.Network(open_bus(url))
    network.NOTIFIER_CYCLE = 0.02
    network.connect()
    node = canopen.RemoteNode(9, str(eds_path()))
    network.add_node(node)
    node.nmt.wait_for_heartbeat(timeout=10)
    return network, node


@pytest.fixture(params=["benchmark", "physical"])
def spool_host(request):
    url = f"virtual:spool-{uuid.uuid4().hex[:8]}"
    bus = open_bus(url)
    config = {"plant": request.param, "noise": False, "samples_per_sync": 16,
              "nodes": [{"node_id": 9, "control_mode": "closed_loop_spool"}]}
    host = EmulatorHost(bus, config).start_thread()
    yield url, request.param
    host.stop()
    bus.shutdown()


def _expected_actual(plant: str) -> int:
    """0x6301 for COUNTS of valve input at rest (module notes of rths.emulator.can_node)."""
    if plant == "benchmark":
        return COUNTS                                          # the applied valve input
    a = PHYSICAL_ACTUATOR                                      # spool at K_sv kp v (no current limit)
    v = NM * 1e-9
    return round(a.valve.spool_gain * a.controller.kp * v / a.valve.spool_limit * 16384)   # 75


def test_canopen_remote_node_writes_0x6300_and_reads_0x6301_by_name(spool_host):
    url, plant = spool_host
    network, node = _network(url)
    try:
        assert node.sdo["Control mode"].raw == ControlMode.CLOSED_LOOP_SPOOL
        node.sdo["Spool position set-point"]["Set-point"].raw = COUNTS
        assert node.sdo["Valve command"].raw == NM
        node.nmt.state = "OPERATIONAL"
        node.sdo["Control word"].raw = 0x7
        node.tpdo.read(from_od=True)
        for _ in range(40):                                    # 640 samples, 0.16 s
            network.sync.transmit()
            node.tpdo[1].wait_for_reception(timeout=5)
        actual = node.sdo["Spool position actual value"]["Actual value"].raw
        assert actual == pytest.approx(_expected_actual(plant), abs=1)
        with pytest.raises(ValueError):                        # the client will not encode it either
            node.sdo["Spool position set-point"]["Set-point"].raw = 40000
    finally:
        network.disconnect()


def test_0x6300_in_rpdo2_and_0x6301_in_tpdo3_by_sdo_remapping():
    """Remap RPDO2 to (0x6300.1, 0x2003) and TPDO3 to (0x6301.1, 0x2013) with the canopen package's
    PDO API (SDO writes in PRE-OPERATIONAL), then drive the node by RPDO2 and read TPDO3."""
    url = f"virtual:spool-{uuid.uuid4().hex[:8]}"
    bus = open_bus(url)
    host = EmulatorHost(bus, {**SPOOL, "samples_per_sync": 4,
                              "nodes": [{"node_id": 9, "control_mode": "closed_loop_spool"}]}).start_thread()
    network, node = _network(url)
    try:
        node.rpdo.read(from_od=True)
        node.tpdo.read(from_od=True)
        rpdo, tpdo = node.rpdo[2], node.tpdo[3]
        rpdo.clear()
        rpdo.add_variable("Spool position set-point", "Set-point")
        rpdo.add_variable("Set-point counter")
        rpdo.trans_type, rpdo.enabled = 1, True
        tpdo.clear()
        tpdo.add_variable("Spool position actual value", "Actual value")
        tpdo.add_variable("Cycle counter")
        tpdo.trans_type, tpdo.enabled, tpdo.cob_id = 1, True, 0x380 + 9
        rpdo.save()
        tpdo.save()
        assert node.sdo[0x1601][1].raw == 0x63000110 and node.sdo[0x1A02][1].raw == 0x63010110
        node.nmt.state = "OPERATIONAL"
        node.sdo["Control word"].raw = 0x7
        rpdo["Spool position set-point.Set-point"].raw = COUNTS
        rpdo["Set-point counter"].raw = 1
        rpdo.transmit()
        n = 75                                                 # 300 samples
        for _ in range(n):
            network.sync.transmit()
            tpdo.wait_for_reception(timeout=5)
        assert tpdo["Cycle counter"].raw == n
        assert tpdo["Spool position actual value.Actual value"].raw == COUNTS              # 16-bit entries both ways
        assert node.sdo["Valve command"].raw == NM             # the RPDO updated 0x2001 too
        x = node.sdo["Position actual value"].raw * 1e-9
        expect = _reference_spool_run(4 * n, COUNTS / 16384 * FULL_SCALE)[-1]
        assert x == pytest.approx(expect, rel=2e-5, abs=1e-9)
    finally:
        network.disconnect()
        host.stop()
        bus.shutdown()
