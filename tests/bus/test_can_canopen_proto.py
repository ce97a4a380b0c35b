"""CiA 301 framing: frames checked byte by byte against the layouts of CiA 301."""

import struct

import pytest

from rths.bus.canopen_proto import (
    ABORT,
    Emcy,
    NmtCommand,
    NmtState,
    Obj,
    ObjectStore,
    PdoCodec,
    SdoServer,
    check_node_id,
    decode_heartbeat,
    eds_path,
    encode_heartbeat,
    encode_nmt,
    encode_sync,
)


@pytest.fixture
def server():
    return SdoServer(ObjectStore(eds_path(), 5))


def _req(first: int, index: int, sub: int, payload: bytes = b"") -> bytes:
    return bytes([first]) + index.to_bytes(2, "little") + bytes([sub]) + payload.ljust(4, b"\x00")


def test_nmt_sync_heartbeat_layouts():
    assert encode_nmt(NmtCommand.START, 5) == b"\x01\x05"          # CiA 301 7.2.8.3.1
    assert encode_nmt(NmtCommand.RESET_NODE) == b"\x81\x00"
    assert encode_sync() == b"" and encode_sync(7) == b"\x07"
    assert encode_heartbeat(NmtState.OPERATIONAL) == b"\x05"
    assert decode_heartbeat(b"\xff") == NmtState.PRE_OPERATIONAL   # toggle bit ignored


def test_emcy_layout_is_code_le_register_vendor():
    data = Emcy(0x8250, 0x11, b"\x06\x02\x01").encode()
    assert data == b"\x50\x82\x11\x06\x02\x01\x00\x00"
    assert Emcy.decode(data) == Emcy(0x8250, 0x11, b"\x06\x02\x01\x00\x00")


@pytest.mark.parametrize("bad", [0, 128, -1, 1.0])
def test_node_id_range(bad):
    with pytest.raises(ValueError, match="1..127"):
        check_node_id(bad)


def test_expedited_upload_of_device_type(server):
    # scs=2, n=0, e=1, s=1 -> 0x43; 0x1000 = 0x00000198 (profile 408 in the low word)
    assert server.handle(_req(0x40, 0x1000, 0)) == b"\x43\x00\x10\x00\x98\x01\x00\x00"


def test_expedited_upload_of_one_byte_sets_n(server):
    # INTEGER8 control mode 9: n = 3 unused bytes -> 0x4F
    assert server.handle(_req(0x40, 0x6043, 0)) == b"\x4f\x43\x60\x00\x09\x00\x00\x00"


def test_segmented_upload_with_toggle(server):
    name = b"rths CiA 408 servo-hydraulic actuator emulator"
    first = server.handle(_req(0x40, 0x1008, 0))
    assert first[0] == 0x41 and struct.unpack_from("<I", first, 4)[0] == len(name)
    out, toggle = b"", 0
    while True:
        seg = server.handle(bytes([0x60 | toggle << 4]) + b"\x00" * 7)
        assert seg[0] >> 5 == 0 and (seg[0] >> 4) & 1 == toggle
        n = (seg[0] >> 1) & 7
        out += seg[1:8 - n]
        toggle ^= 1
        if seg[0] & 1:
            break
    assert out == name


def test_segmented_upload_wrong_toggle_aborts(server):
    server.handle(_req(0x40, 0x1008, 0))
    reply = server.handle(bytes([0x70]) + b"\x00" * 7)
    assert reply[0] == 0x80 and struct.unpack_from("<I", reply, 4)[0] == ABORT["toggle"]


def test_expedited_and_segmented_download(server):
    assert server.handle(_req(0x23, 0x2030, 1, struct.pack("<f", 0.005))) == b"\x60\x30\x20\x01\x00\x00\x00\x00"
    assert server.store[(0x2030, 1)] == pytest.approx(0.005)
    # segmented: initiate with size 4, then one last segment with n = 3
    assert server.handle(_req(0x21, 0x2030, 2, (4).to_bytes(4, "little")))[0] == 0x60
    reply = server.handle(bytes([0x00 | 3 << 1 | 1]) + struct.pack("<f", 0.25) + b"\x00" * 3)
    assert reply[0] == 0x20
    assert server.store[(0x2030, 2)] == 0.25


@pytest.mark.parametrize("request_, code", [
    (_req(0x23, 0x1000, 0, b"\x01\x02\x03\x04"), "read_only"),
    (_req(0x40, 0x5FFF, 0), "no_object"),
    (_req(0x40, 0x2030, 9), "no_sub"),
    (_req(0x2B, 0x2030, 1, b"\x01\x00"), "length"),     # 2 bytes into a REAL32
    (_req(0xA0, 0x1000, 0), "command"),                   # block upload: not supported
])
def test_aborts(server, request_, code):
    reply = server.handle(request_)
    assert reply[0] == 0x80 and struct.unpack_from("<I", reply, 4)[0] == ABORT[code]
    assert reply[1:4] == request_[1:4]


def test_pdo_codec_layout_from_the_shipped_mapping():
    store = ObjectStore(eds_path(), 1)
    tpdo1 = PdoCodec.from_od(store.od, 0x1A00)
    assert tpdo1.keys == (Obj.POSITION_ACTUAL, Obj.CYCLE_COUNTER, Obj.STATUS_WORD)
    data = tpdo1.pack(-1234567, 65535, 0x4007)
    assert data == (-1234567).to_bytes(4, "little", signed=True) + b"\xff\xff" + b"\x07\x40"
    assert tpdo1.unpack(data) == (-1234567, 65535, 0x4007)
    assert len(PdoCodec.from_od(store.od, 0x1600)) == 6


def test_pdo_codec_rejects_wrong_bit_length():
    store = ObjectStore(eds_path(), 1)
    with pytest.raises(Exception, match="cannot be mapped"):
        PdoCodec(store.od, [(0x2010, 0, 16)])
