"""Smoke test of a kernel SocketCAN ``vcan0``: proves the qemu harness of ``.ci/vcan-qemu.sh``.

Two python-can ``socketcan`` buses on ``vcan0`` exchange real frames through the kernel's CAN
core: content, order, identifier kinds, no echo of a bus's own frames, and the one-way latency
(kernel receive timestamp minus the time just before ``send``), which this project measured at about
0.4 ms under qemu TCG emulation.  Skipped where the kernel has no ``vcan0``; ``.ci/run`` runs it
(``pytest -m vcan``) inside a qemu guest that has one.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Iterator

import can
import pytest

CHANNEL = "vcan0"
N_FRAMES = 2000
RECV_TIMEOUT = 2.0  # s; generous for TCG emulation on a loaded machine

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(
        not os.path.exists(f"/sys/class/net/{CHANNEL}"),
        reason=f"no SocketCAN {CHANNEL} in this kernel; .ci/vcan-qemu.sh runs this under qemu",
    ),
]


@pytest.fixture
def bus_pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    """Two independent SocketCAN sockets on ``vcan0`` (sender, receiver)."""
    tx = can.Bus(interface="socketcan", channel=CHANNEL)
    rx = can.Bus(interface="socketcan", channel=CHANNEL)
    try:
        yield tx, rx
    finally:
        tx.shutdown()
        rx.shutdown()


def _frame(i: int) -> can.Message:
    """Frame ``i`` of the sequence: alternates 11-bit and 29-bit ids, length 0-8, data from i."""
    extended = i % 2 == 1
    arbitration_id = (0x1ABC_0000 + i) if extended else (0x100 + i % 0x600)
    length = i % 9
    data = bytes((i + k) & 0xFF for k in range(length))
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended, data=data)


def _assert_same_frame(got: can.Message | None, sent: can.Message, i: int) -> None:
    assert got is not None, f"frame {i} not received within {RECV_TIMEOUT} s"
    assert got.arbitration_id == sent.arbitration_id, f"frame {i}: id"
    assert got.is_extended_id == sent.is_extended_id, f"frame {i}: id kind"
    assert got.dlc == sent.dlc, f"frame {i}: dlc"
    assert bytes(got.data) == bytes(sent.data), f"frame {i}: data"
    assert got.channel == CHANNEL


def test_frames_round_trip_in_order_with_latency(bus_pair, capsys) -> None:
    """2000 frames, one at a time: each arrives intact and in order; one-way latency measured."""
    tx, rx = bus_pair
    latencies = []
    for i in range(N_FRAMES):
        sent = _frame(i)
        t_send = time.time()
        tx.send(sent)
        got = rx.recv(timeout=RECV_TIMEOUT)
        _assert_same_frame(got, sent, i)
        latencies.append(got.timestamp - t_send)
    latencies.sort()
    p50 = statistics.median(latencies)
    p99 = latencies[int(0.99 * (len(latencies) - 1))]
    assert latencies[0] >= -1e-3, "kernel receive timestamp precedes the send: clock mismatch"
    # Behaviour, not speed: an emulated vcan delivers within milliseconds, never seconds.
    assert p50 < 0.1, f"one-way latency p50 {p50 * 1e3:.2f} ms: frames are not flowing promptly"
    with capsys.disabled():
        print(
            f"\nvcan0 one-way latency over {N_FRAMES} frames: p50 {p50 * 1e3:.3f} ms, "
            f"p99 {p99 * 1e3:.3f} ms, max {latencies[-1] * 1e3:.3f} ms"
        )


def test_burst_keeps_order(bus_pair) -> None:
    """A burst of 200 frames queued before reading arrives complete and in send order."""
    tx, rx = bus_pair
    sent = [_frame(i) for i in range(200)]
    for msg in sent:
        tx.send(msg)
    for i, msg in enumerate(sent):
        _assert_same_frame(rx.recv(timeout=RECV_TIMEOUT), msg, i)
    assert rx.recv(timeout=0.05) is None, "more frames received than sent"


def test_sender_does_not_receive_its_own_frames(bus_pair) -> None:
    """Like a CAN controller, a socket sees others' frames but not its own (default options)."""
    tx, rx = bus_pair
    tx.send(can.Message(arbitration_id=0x7E5, is_extended_id=False, data=b"\x01\x02"))
    assert rx.recv(timeout=RECV_TIMEOUT) is not None
    assert tx.recv(timeout=0.05) is None, "sender received its own frame"


def test_kernel_filter_passes_only_matching_ids(bus_pair) -> None:
    """A SocketCAN id filter set on the receiver drops other ids in the kernel."""
    tx, rx = bus_pair
    rx.set_filters([{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
    for arbitration_id in (0x201, 0x181, 0x281, 0x181):
        tx.send(can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=b"\x00"))
    ids = []
    while (msg := rx.recv(timeout=0.2)) is not None:
        ids.append(msg.arbitration_id)
    assert ids == [0x181, 0x181]
