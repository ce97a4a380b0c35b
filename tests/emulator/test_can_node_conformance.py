"""Conformance: the ``canopen`` package, loading the shipped EDS as a RemoteNode, talks to the
emulated node over virtual, udp (a separate ``rths emulator`` process) and vcan."""

import subprocess
import sys

import canopen
import control
import numpy as np
import pytest

from rths.bus.can import open_bus
from rths.bus.canopen_proto import DeviceState, status_state
from rths.emulator.host import EmulatorHost
from rths.emulator.transfer_system import BENCHMARK_PARAMS as P

CONFIG = {"samples_per_sync": 32, "nodes": [{"node_id": 9}]}


@pytest.fixture(params=["virtual", "udp", pytest.param("vcan", marks=pytest.mark.vcan)])
def emulator_url(request, bus_url):
    from rths.emulator.host import spawn_emulator, stop_process

    url = bus_url(request.param)
    if request.param == "virtual":
        bus = open_bus(url)
        host = EmulatorHost(bus, CONFIG).start_thread()
        yield url
        host.stop()
        bus.shutdown()
    else:
        proc, path = spawn_emulator(url, CONFIG)
        yield url
        assert stop_process(proc) == 0
        path.unlink()


def _heartbeat_reaches(node, state: str, timeout: float) -> bool:
    """Wait for a heartbeat that reports ``state``.

    A heartbeat the node sent before it processed the NMT command can still be in flight (seen
    under qemu over vcan), so the first heartbeat after the command may report the old state.
    """
    import time

    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        if node.nmt.wait_for_heartbeat(timeout=left) == state:
            return True
    return False


def test_canopen_remote_node_reads_drives_and_decodes(emulator_url, benchmark_plant_tf):
    network = canopen.Network(open_bus(emulator_url))
    network.NOTIFIER_CYCLE = 0.05
    network.connect()
    try:
        from rths.bus.canopen_proto import eds_path

        node = canopen.RemoteNode(9, str(eds_path()))
        network.add_node(node)
        node.nmt.wait_for_heartbeat(timeout=120)
        # SDO: device type 408 (profile number in the low word), control mode axis position
        assert node.sdo["Device type"].raw & 0xFFFF == 408
        assert node.sdo["Control mode"].raw == 9
        assert node.sdo["Manufacturer device name"].raw == node.object_dictionary["Manufacturer device name"].default
        # configuration by SDO, one value by a segmented download
        node.sdo["Sensor noise"]["Enabled"].raw = 0
        node.sdo.download(0x2030, 1, np.float32(0.006).tobytes(), force_segment=True)
        assert node.sdo["Limits"]["Stroke"].raw == pytest.approx(0.006)
        # NMT, heartbeat
        node.nmt.state = "OPERATIONAL"
        assert _heartbeat_reaches(node, "OPERATIONAL", timeout=10)
        node.sdo["Control word"].raw = 0x7
        assert status_state(node.sdo["Status word"].raw) == DeviceState.ACTIVE
        # PDOs from the EDS mapping: 1 mm set-point, then SYNCs; canopen decodes the TPDOs
        node.tpdo.read(from_od=True)
        node.rpdo.read(from_od=True)
        node.rpdo[1]["Position set-point"].raw = 1_000_000
        node.rpdo[1]["Set-point counter"].raw = 1
        node.rpdo[1].transmit()
        n = 40
        for _ in range(n):
            network.sync.transmit()
            node.tpdo[2].wait_for_reception(timeout=5)
        assert node.tpdo[1]["Cycle counter"].raw == n and node.tpdo[2]["Cycle counter"].raw == n
        assert status_state(node.tpdo[1]["Status word"].raw) == DeviceState.ACTIVE
        x = node.tpdo[1]["Position actual value"].raw * 1e-9
        expect = 1e-3 * control.step_response(benchmark_plant_tf, T=np.array([0.0, n * 32 / 4096]))[1][-1]
        assert x == pytest.approx(expect, abs=2.3e-7)   # one 18-bit LSB
        force = node.tpdo[2]["Force actual value"].raw * 1e-3
        assert force == pytest.approx(P.ke * x, rel=0.05)
        node.nmt.state = "PRE-OPERATIONAL"
        assert status_state(node.sdo["Status word"].raw) == DeviceState.HOLD   # soft abort
    finally:
        network.disconnect()


def test_eds_option_prints_the_shipped_file():
    out = subprocess.run([sys.executable, "-m", "rths", "emulator", "--eds"], capture_output=True,
                         text=True, check=True).stdout.strip()
    od = canopen.import_od(out, 1)
    assert od["Device type"].default & 0xFFFF == 408 and out.endswith("rths_actuator.eds")


def test_bad_config_is_one_line_and_exit_2(tmp_path, rths_user_error):
    bad = tmp_path / "host.toml"
    bad.write_text("samples_per_sync = 1\n[[nodes]]\nnode_id = 200\n")
    assert "node_id" in rths_user_error("emulator", "--bus", "virtual:x", "--config", str(bad))
