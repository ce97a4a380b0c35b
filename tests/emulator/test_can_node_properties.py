"""Property-based tests (hypothesis) of the emulated CiA 408 node's frame handling: any sequence of
frames addressed to it (NMT, SDO, RPDO, of any length and content), interleaved with its cyclic
duties, is answered, counted, aborted or ignored; it never raises, and whatever it sends is a
valid CAN frame.  Bounded for CI (a few hundred sequences, a few seconds)."""

import functools
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rths.bus.canopen_proto import ABORT, CW_D, CW_H, CW_M, DeviceState, NmtState, Obj
from rths.emulator.can_node import CanNode

DT = 1 / 4096
NID = 1
_TEMPLATE = CanNode(NID, DT, 1.0261)
_KEYS = sorted(_TEMPLATE.store.values)
#: PDO communication and mapping parameters, where a write reconfigures the node's cyclic path
_PDO_KEYS = [k for k in _KEYS if 0x1400 <= k[0] <= 0x1BFF]
_ABORT_CODES = set(ABORT.values())
_SDO_OK = {0x60, 0x20, 0x30, 0x41, 0x43, 0x47, 0x4B, 0x4F, 0x80} | {b << 4 | n << 1 | c for b in (0, 1)
                                                                  for n in range(8) for c in (0, 1)}


@pytest.fixture(scope="module", autouse=True)
def _parse_the_eds_once():
    """Every node of this file parses the same EDS: share the parsed object dictionary (20 ms a
    parse).  ObjectStore keeps the values in its own dict and only reads the dictionary."""
    from rths.bus import canopen_proto

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(canopen_proto.od_mod, "import_od", functools.lru_cache(canopen_proto.od_mod.import_od))
        yield


@st.composite
def _sdo(draw):
    """An SDO request on an existing object (download or upload, any payload), or 0-9 random bytes."""
    if draw(st.integers(0, 3)) == 0:
        return draw(st.binary(max_size=9))
    index, sub = draw(st.one_of(st.sampled_from(_KEYS), st.sampled_from(_PDO_KEYS)))
    command = draw(st.one_of(st.sampled_from([0x23, 0x2B, 0x2F]),  # expedited downloads of 4, 2, 1 bytes
                             st.sampled_from([0x27, 0x21, 0x22, 0x40, 0x60, 0x70, 0x00, 0x10, 0x80])))
    payload = draw(st.one_of(st.binary(min_size=4, max_size=4),  # anything, or a small count/word
                             st.integers(0, 12).map(lambda v: struct.pack("<I", v)),
                             st.sampled_from([0x20000020, 0x20010020, 0x60400010, 0x20300108, 0x80000201])
                             .map(lambda v: struct.pack("<I", v))))
    return bytes([command]) + struct.pack("<HB", index, sub) + payload


_FRAME = st.one_of(
    st.tuples(st.just(0x000), st.one_of(st.binary(max_size=3),
                                        st.tuples(st.sampled_from([1, 2, 0x80, 0x81, 0x82, 0x7F]),
                                                  st.sampled_from([0, NID, 2])).map(bytes))),
    st.tuples(st.just(0x600 + NID), _sdo()),
    st.tuples(st.sampled_from([0x200 + NID, 0x300 + NID]), st.binary(max_size=9)),
    st.tuples(st.integers(0, 0x7FF), st.binary(max_size=8)),
)
_STEP = st.one_of(_FRAME.map(lambda f: ("frame",) + f),
                  st.tuples(st.just("publish"), st.floats(allow_nan=True, allow_infinity=True, width=32)),
                  st.tuples(st.just("tick"), st.floats(0, 2.0)))


def _node(active: bool) -> CanNode:
    node = CanNode(NID, DT, 1.0261)
    node.boot(0.0)
    if active:
        node.handle(0x000, bytes([1, NID]), 0.0)
        word = struct.pack("<H", CW_D | CW_H | CW_M)
        node.handle(0x600 + NID, b"\x2B\x40\x60\x00" + word + b"\x00\x00", 0.0)
        assert node.state == DeviceState.ACTIVE and node.nmt == NmtState.OPERATIONAL
    return node


def _check_frames(frames):
    for cob_id, data in frames:
        assert 0 <= cob_id <= 0x7FF and isinstance(data, bytes) and len(data) <= 8
        if cob_id == 0x580 + NID:
            assert len(data) == 8 and data[0] in _SDO_OK, data.hex()
            if data[0] == 0x80:
                assert struct.unpack_from("<I", data, 4)[0] in _ABORT_CODES


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.booleans(), st.lists(_STEP, min_size=1, max_size=40))
def test_any_frame_sequence_is_handled_without_an_exception(active, steps):
    node = _node(active)
    now = 0.0
    for step in steps:
        now += 1e-3
        if step[0] == "frame":
            _, cob_id, data = step
            if cob_id in (0x000, 0x600 + NID, 0x200 + NID, 0x300 + NID):  # what the host routes to it
                _check_frames(node.handle(cob_id, data, now))
        elif step[0] == "publish":
            x = step[1]
            u = node.command(x)
            assert isinstance(u, float)
            driving = node.state == DeviceState.ACTIVE and node.nmt == NmtState.OPERATIONAL
            _check_frames(node.publish(x, 0.0, 0.0, (x, 0.0, 0.0), now))
            if driving and not abs(x) < node.store[Obj.STROKE_LIMIT]:
                assert node.state == DeviceState.FAULT_HOLD  # a diverged or out-of-stroke actuator holds
        else:
            now += step[1]
            _check_frames(node.tick(now))
        assert isinstance(node.state, DeviceState) and isinstance(node.nmt, NmtState)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=12))
def test_an_rpdo_of_the_wrong_length_is_ignored(data):
    node = _node(active=True)
    before = dict(node.store.values)
    frames = node.handle(0x200 + NID, data, 0.001)
    if len(data) != 6:  # RPDO1: position set-point INT32 + counter UINT16
        assert frames == [] and node.store.values == before
    else:
        assert node.store[Obj.SETPOINT_COUNTER] == struct.unpack_from("<H", data, 4)[0]
