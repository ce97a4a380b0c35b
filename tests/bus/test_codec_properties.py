"""Property-based tests (hypothesis) of the CAN-side codecs: PDO codecs, the SDO server, EDS parsing
and the bus URL parser.  Malformed input is answered (an SDO abort), rejected with a clear error
(ValueError / UserError) or ignored; it never raises anything else.  Bounded for CI: each test
runs at most a few hundred examples, the file in a few seconds."""

import ipaddress
import struct

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from rths.bus.can import DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT, parse_bus_url
from rths.bus.canopen_proto import ABORT, Emcy, ObjectStore, PdoCodec, SdoAbort, SdoServer, decode_heartbeat, eds_path
from rths.errors import UserError

FAST = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
_STORE = ObjectStore(eds_path(), 1)
_INITIAL = dict(_STORE.values)


def _fresh_server() -> SdoServer:
    """An SDO server on the shared store with its initial values (parsing the EDS takes 20 ms)."""
    _STORE.values = dict(_INITIAL)
    return SdoServer(_STORE)
_ABORT_CODES = set(ABORT.values())
#: byte-aligned scalars of the shipped EDS that a PDO may map: (index, sub, bits, struct code)
_MAPPABLE = []
for (index, sub), var in sorted(_STORE._vars.items()):
    code = {1: "?", 2: "b", 3: "h", 4: "i", 5: "B", 6: "H", 7: "I", 8: "f", 0x11: "d", 0x15: "q", 0x1B: "Q"}.get(var.data_type)
    if code is not None:
        _MAPPABLE.append((index, sub, struct.calcsize(code) * 8, code))


def _value(code):
    if code == "?":
        return st.booleans()
    if code == "f":
        return st.floats(width=32, allow_nan=False)
    if code == "d":
        return st.floats(allow_nan=False)
    bits = struct.calcsize(code) * 8
    if code.islower():
        return st.integers(-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
    return st.integers(0, 2**bits - 1)


@st.composite
def _mapping(draw):
    """Up to 8 bytes of mappable entries of the shipped EDS, and values for them."""
    entries, size = [], 0
    for entry in draw(st.lists(st.sampled_from(_MAPPABLE), min_size=1, max_size=8)):
        if size + entry[2] // 8 <= 8:
            entries.append(entry)
            size += entry[2] // 8
    values = tuple(draw(_value(code)) for *_, code in entries)
    return entries, values


@FAST
@given(_mapping())
def test_pdo_codec_round_trip(mapping):
    entries, values = mapping
    codec = PdoCodec(_STORE.od, [(i, s, b) for i, s, b, _ in entries])
    data = codec.pack(*values)
    assert len(data) == len(codec) == sum(b for _, _, b, _ in entries) // 8 <= 8
    assert codec.unpack(data) == values


@FAST
@given(_mapping(), st.binary(max_size=12))
def test_pdo_codec_rejects_every_other_length(mapping, data):
    entries, _ = mapping
    codec = PdoCodec(_STORE.od, [(i, s, b) for i, s, b, _ in entries])
    assume(len(data) != len(codec))
    with pytest.raises(struct.error):
        codec.unpack(data)


@FAST
@given(st.lists(st.tuples(st.one_of(st.sampled_from(sorted({i for i, _ in _STORE._vars})), st.integers(0, 0xFFFF)),
                          st.integers(0, 255), st.integers(0, 255)), max_size=10))
def test_pdo_codec_of_an_arbitrary_mapping_is_built_or_refused_with_an_abort(entries):
    try:
        codec = PdoCodec(_STORE.od, entries)
    except SdoAbort as exc:
        assert exc.code in _ABORT_CODES
        return
    assert len(codec) <= 8 and len(codec.keys) == len(entries)


_KEYS = sorted(_STORE._vars)


@st.composite
def _sdo_request(draw):
    """An 8-byte SDO request: arbitrary bytes, or a command byte on an existing object."""
    if draw(st.booleans()):
        return draw(st.binary(min_size=8, max_size=8))
    index, sub = draw(st.sampled_from(_KEYS))
    return bytes([draw(st.integers(0, 255))]) + struct.pack("<HB", index, sub) + draw(st.binary(min_size=4, max_size=4))


@FAST
@given(st.lists(st.one_of(_sdo_request(), st.binary(max_size=9)), min_size=1, max_size=30))
def test_sdo_server_answers_every_frame_or_ignores_it(requests):
    server = _fresh_server()
    for data in requests:
        response = server.handle(data)
        if len(data) != 8:
            assert response is None  # CiA 301: an SDO frame has 8 bytes; others are dropped
            continue
        if data[0] >> 5 == 4:  # the client aborted
            assert response is None
            continue
        assert isinstance(response, bytes) and len(response) == 8
        if response[0] == 0x80:
            code = struct.unpack_from("<I", response, 4)[0]
            assert code in _ABORT_CODES, hex(code)


@FAST
@given(_sdo_request())
def test_sdo_unknown_command_specifier_is_aborted(data):
    assume(data[0] >> 5 in (5, 6, 7))  # block transfers and the reserved specifier
    response = _fresh_server().handle(data)
    assert response[0] == 0x80 and struct.unpack_from("<I", response, 4)[0] == ABORT["command"]


_EDS_TEXT = eds_path().read_text()
_EDS_LINES = _EDS_TEXT.splitlines()


@st.composite
def _mutated_eds(draw):
    lines = list(_EDS_LINES)
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        kind = draw(st.sampled_from(["delete", "duplicate", "garble", "value", "truncate"]))
        if kind == "delete":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        elif kind == "garble":
            lines[i] = draw(st.text(max_size=20))
        elif kind == "value" and "=" in lines[i]:
            key = lines[i].split("=", 1)[0]
            lines[i] = key + "=" + draw(st.sampled_from(["", "x", "0x", "-1", "0xFFFFFFFFFFFF", "1e9", "$NODEID+", "nan"]))
        elif kind == "truncate":
            lines = lines[:i]
        if not lines:
            lines = [""]
    return "\n".join(lines)


def test_the_shipped_eds_parses():
    store = ObjectStore(eds_path(), 1)
    assert store[(0x1000, 0)] & 0xFFFF == 408 and len(store.values) > 50


@pytest.mark.parametrize("mutate", [lambda t: t.replace("[DeviceInfo]", "[FileInfo]"),   # duplicate section
                                    lambda t: t[: len(t) // 2],                           # truncated
                                    lambda t: t.replace("DataType=0x0007", "DataType=seven", 1),
                                    lambda t: t.replace("DefaultValue=0x00000198", "DefaultValue=0x19G")])  # not dropped to 0
def test_broken_eds_files_give_one_clear_error(tmp_path, mutate):
    path = tmp_path / "broken.eds"
    path.write_text(mutate(_EDS_TEXT))
    with pytest.raises(UserError, match="EDS .*broken.eds: "):
        ObjectStore(path, 1)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(_mutated_eds())
def test_a_mutated_eds_parses_or_fails_with_a_clear_error(tmp_path, text):
    path = tmp_path / "mutated.eds"
    path.write_text(text)
    try:
        store = ObjectStore(path, 1)
    except UserError as exc:
        assert str(path) in str(exc)
        return
    SdoServer(store).handle(b"\x40\x00\x10\x00\x00\x00\x00\x00")  # still answers an upload


@FAST
@given(st.binary(max_size=16))
def test_emcy_and_heartbeat_decoders(data):
    try:
        emcy = Emcy.decode(data)
    except ValueError:
        assert len(data) > 8
    else:
        assert 0 <= emcy.code <= 0xFFFF and len(emcy.vendor) == 5
    try:
        decode_heartbeat(data)
    except ValueError as exc:
        assert "heartbeat" in str(exc)


# --------------------------------------------------------------------- bus URLs

_FF11 = ipaddress.IPv6Network("ff11::/16")


@FAST
@given(st.one_of(st.text(max_size=60), st.from_regex(r"(udp|UDP|socketcan|virtual|tcp)?:.{0,40}", fullmatch=True),
                 st.builds(lambda g, p: f"udp:{g}@{p}", st.ip_addresses(v=6).map(str), st.integers(-5, 70000)),
                 st.none(), st.integers()))
def test_bus_url_parser_accepts_or_explains(url):
    try:
        parsed = parse_bus_url(url)
    except ValueError as exc:
        assert "valid forms" in str(exc)
        return
    assert parsed.interface in ("udp_multicast", "socketcan", "virtual")
    if parsed.interface == "udp_multicast":
        # the network rule: CAN over UDP only to interface-local groups, never off this host
        assert ipaddress.IPv6Address(parsed.channel.split("%")[0]) in _FF11
        assert 1 <= parsed.port <= 65535
    else:
        assert parsed.channel and parsed.port is None


@FAST
@given(st.integers(0, 0xFFFF).map(lambda low: f"ff11::{low:x}"), st.integers(1, 65535))
def test_interface_local_udp_urls_round_trip(group, port):
    parsed = parse_bus_url(f"udp:{group}@{port}")
    assert (parsed.channel, parsed.port) == (str(ipaddress.IPv6Address(group)), port)
    url = f"udp:[{group}]@{port}"
    assert parse_bus_url(url) == parsed.__class__(url, *([parsed.interface, parsed.channel, port]))


def test_udp_default():
    parsed = parse_bus_url("udp:")
    assert (parsed.channel, parsed.port) == (DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT)


@FAST
@given(st.ip_addresses(v=6))
def test_no_group_outside_ff11_is_accepted(address):
    assume(address not in _FF11)
    with pytest.raises(ValueError, match="valid forms"):
        parse_bus_url(f"udp:{address}@43113")
