"""The emulated CiA 408 node: state machine, watchdogs, limits, and its physics over the wire."""

import struct
import uuid

import control
import numpy as np
import pytest

from rths.bus.canopen_proto import (
    CW_D,
    CW_H,
    CW_M,
    CW_R,
    ControlMode,
    DeviceState,
    Emcy,
    NmtState,
    Obj,
    status_state,
)
from rths.emulator.can_node import CanNode
from rths.emulator.transfer_system import BENCHMARK_PARAMS as P

DT = 1 / 4096


def _sdo_write(node, key, value, fmt):
    payload = struct.pack("<" + fmt, value)
    n = 4 - len(payload)
    req = bytes([0x23 | n << 2]) + key[0].to_bytes(2, "little") + bytes([key[1]]) + payload.ljust(4, b"\x00")
    return node.handle(0x600 + node.node_id, req, 0.0)[0][1]


def _emcys(frames, node_id=1):
    return [Emcy.decode(d) for cob, d in frames if cob == 0x80 + node_id]


@pytest.fixture
def node():
    n = CanNode(1, DT, P.gain)
    boot = n.boot(0.0)
    assert boot == [(0x701, b"\x00")] and n.state == DeviceState.DISABLED
    assert n.nmt == NmtState.PRE_OPERATIONAL
    return n


def _activate(node, now=0.0):
    node.handle(0x000, b"\x01\x01", now)            # NMT start node 1
    reply = _sdo_write(node, Obj.CONTROL_WORD, CW_D | CW_H | CW_M, "H")
    assert reply[0] == 0x60
    assert node.state == DeviceState.ACTIVE


def test_state_machine_through_the_control_word(node):
    _sdo_write(node, Obj.CONTROL_WORD, CW_D | CW_H, "H")
    assert node.state == DeviceState.HOLD and node.store[Obj.STATUS_WORD] & 0xF == CW_D | CW_H
    _sdo_write(node, Obj.CONTROL_WORD, CW_D | CW_H | CW_M, "H")
    assert status_state(node.store[Obj.STATUS_WORD]) == DeviceState.ACTIVE
    _sdo_write(node, Obj.CONTROL_WORD, 0, "H")
    assert node.state == DeviceState.DISABLED and node.store[Obj.STATUS_WORD] & 0xF == 0


def test_control_mode_cannot_change_while_active(node):
    _activate(node)
    reply = _sdo_write(node, Obj.CONTROL_MODE, ControlMode.CLOSED_LOOP_SPOOL, "b")
    assert reply[0] == 0x80 and struct.unpack_from("<I", reply, 4)[0] == 0x08000022
    _sdo_write(node, Obj.CONTROL_WORD, CW_D | CW_H, "H")
    assert _sdo_write(node, Obj.CONTROL_MODE, ControlMode.CLOSED_LOOP_SPOOL, "b")[0] == 0x60
    bad = _sdo_write(node, Obj.CONTROL_MODE, 5, "b")
    assert struct.unpack_from("<I", bad, 4)[0] == 0x06090030


def test_commands_per_mode(node):
    g = P.gain
    assert node.command(1e-3) == pytest.approx(1e-3 / g)          # DISABLED: valve centred
    _activate(node)
    node.handle(0x201, struct.pack("<iH", 2_000_000, 1), 0.0)       # 2 mm set-point
    assert node.command(0.5e-3) == 2e-3                            # axis position, kp = 1: exact
    _sdo_write(node, Obj.CONTROL_WORD, CW_D | CW_H, "H")
    _sdo_write(node, Obj.CONTROL_MODE, ControlMode.CLOSED_LOOP_SPOOL, "b")
    _sdo_write(node, Obj.CONTROL_WORD, CW_D | CW_H | CW_M, "H")
    node.handle(0x301, struct.pack("<iH", 100_000, 2), 0.0)         # valve input 0.1 mm of error
    # the plant's valve input a1b0 (g u - x) must equal a1b0 * 1e-4
    u = node.command(0.5e-3)
    assert g * u - 0.5e-3 == pytest.approx(1e-4, rel=1e-12)


def test_stroke_limit_gives_fault_hold_and_emcy(node):
    _activate(node)
    frames = node.publish(6.9e-3, 0.0, 0.0, (6.9e-3, 0.0, 0.0), 0.001)
    assert not _emcys(frames)
    frames = node.publish(7.1e-3, 0.0, 0.0, (7.0e-3, 0.0, 0.0), 0.002)
    (emcy,) = _emcys(frames)
    assert emcy.code == 0xFF01 and emcy.register & 0x01 and emcy.vendor[0] == DeviceState.FAULT_HOLD
    assert node.state == DeviceState.FAULT_HOLD
    assert node.store[Obj.STATUS_WORD] & CW_R
    # hold set-point latched at the measured position; the node holds there
    assert node.command(7e-3) == pytest.approx(7.1e-3)
    # the TPDOs of that cycle carry the fault state
    tpdo1 = next(d for cob, d in frames if cob == 0x181)
    assert status_state(struct.unpack("<iHH", tpdo1)[2]) == DeviceState.FAULT_HOLD
    # reset the fault with R: EMCY 0x0000 and HOLD
    _sdo_write(node, Obj.CONTROL_WORD, CW_D | CW_H | CW_R, "H")
    assert node.state == DeviceState.HOLD


@pytest.mark.parametrize("true, code", [((0.0, 0.31, 0.0), 0xFF02), ((0.0, 0.0, -8900.0), 0xFF03)])
def test_velocity_and_force_limits(node, true, code):
    _activate(node)
    (emcy,) = _emcys(node.publish(0.0, 0.0, 0.0, true, 0.0))
    assert emcy.code == code and node.state == DeviceState.FAULT_HOLD


def test_rpdo_event_timer_watchdog(node):
    _sdo_write(node, Obj.RPDO1_EVENT_TIMER, 20, "H")
    _activate(node)
    node.handle(0x201, struct.pack("<iH", 0, 1), 1.000)
    assert not _emcys(node.tick(1.015))
    (emcy,) = _emcys(node.tick(1.021))
    assert emcy.code == 0x8250 and node.state == DeviceState.FAULT_HOLD


def test_heartbeat_producer_period(node):
    _sdo_write(node, Obj.HEARTBEAT_TIME, 50, "H")
    beats = [t for t in np.arange(0.0, 0.5, 0.001) if node.tick(t)]
    assert len(beats) == pytest.approx(10, abs=1)
    assert node.tick(10.0) == [(0x701, b"\x7f")]


def test_pdo_mapping_locked_while_operational(node):
    node.handle(0x000, b"\x01\x00", 0.0)
    reply = _sdo_write(node, (0x1A00, 0), 0, "B")
    assert struct.unpack_from("<I", reply, 4)[0] == 0x08000022


def test_shutdown_sends_emcy_and_stopped_heartbeat(node):
    frames = node.shutdown()
    assert _emcys(frames)[0].code == 0xFF10
    assert (0x701, b"\x04") in frames


# ------------------------------------------------------------------ physics over the wire


def test_step_response_through_the_can_wire_matches_python_control(benchmark_plant_tf):
    from rths.sites.lab.can_setup import open_can_setup

    n = 1200
    with open_can_setup(f"virtual:{uuid.uuid4().hex}", config={"noise": False, "quantize": False}) as setup:
        xs = np.array([setup.step(1e-3)[0] for _ in range(n)])
    t = np.arange(1, n + 1) * DT
    _, y = control.step_response(benchmark_plant_tf, T=np.concatenate([[0.0], t]))
    np.testing.assert_allclose(xs, 1e-3 * y[1:], atol=2e-9)
    assert control.dcgain(benchmark_plant_tf) == pytest.approx(1.0075, abs=1e-4)  # Silva et al. 2020


def test_three_coupled_actuators_reach_the_static_closed_form():
    """Three nodes on one 3-DOF specimen: at rest (K + k_l I) x = k_l g u, k_l = a1b0 / (b2 a3)."""
    from rths.sites.lab.can_setup import open_can_setup

    K = np.array([[2.0e6, -1.0e6, 0.0], [-1.0e6, 2.0e6, -1.0e6], [0.0, -1.0e6, 1.0e6]])
    M = np.diag([29.13, 29.13, 29.13])
    C = 1e-4 * K + 50 * np.eye(3)
    config = {"noise": False, "quantize": False, "samples_per_sync": 64,
              "nodes": [{"node_id": i} for i in (3, 5, 7)],
              "specimen": {"M": M.tolist(), "C": C.tolist(), "K": K.tolist()}}
    u = np.array([1e-3, 0.0, -0.5e-3])
    with open_can_setup(f"virtual:{uuid.uuid4().hex}", config=config) as setup:
        assert setup.n_actuators == 3
        for _ in range(400):   # 6.25 s
            x, f = setup.step(u)
    kl = P.a1b0 / (P.b2 * P.a3)
    x_static = np.linalg.solve(K + kl * np.eye(3), kl * P.gain * u)
    np.testing.assert_allclose(x, x_static, atol=2e-8)
    np.testing.assert_allclose(f, K @ x_static, rtol=2e-4, atol=0.05)
