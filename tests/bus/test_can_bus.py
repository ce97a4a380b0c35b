"""Bus URLs: parsing, the network rule, and real frames over virtual, udp and vcan."""

import can
import pytest

from rths.bus.can import DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT, open_bus, parse_bus_url

TRANSPORTS = [pytest.param("virtual"), pytest.param("udp"), pytest.param("vcan", marks=pytest.mark.vcan)]


def test_default_udp_url_is_the_rths_interface_local_group():
    url = parse_bus_url("udp:")
    assert (url.interface, url.channel, url.port) == ("udp_multicast", DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT)
    assert DEFAULT_UDP_GROUP.startswith("ff11:") and DEFAULT_UDP_PORT == 43113


@pytest.mark.parametrize("text, interface, channel, port", [
    ("udp:ff11::5@40000", "udp_multicast", "ff11::5", 40000),
    ("udp:[ff11::abcd]@43113", "udp_multicast", "ff11::abcd", 43113),
    ("udp:ff11::7", "udp_multicast", "ff11::7", DEFAULT_UDP_PORT),
    ("socketcan:vcan0", "socketcan", "vcan0", None),
    ("socketcan:can1", "socketcan", "can1", None),
    ("virtual:lab", "virtual", "lab", None),
])
def test_valid_urls(text, interface, channel, port):
    url = parse_bus_url(text)
    assert (url.interface, url.channel, url.port) == (interface, channel, port)


@pytest.mark.parametrize("text, word", [
    ("udp:ff15::1@43113", "interface-local"),     # python-can's default group: site-local scope
    ("udp:ff02::1", "interface-local"),
    ("udp:239.0.0.1@43113", "IPv6"),
    ("udp:ff11::1@70000", "port"),
    ("udp:ff11::1@x", "port"),
    ("can0", "scheme"),
    ("serial:/dev/ttyS0", "unknown scheme"),
    ("socketcan:", "channel"),
    ("virtual:", "virtual bus"),
])
def test_bad_urls_name_the_url_and_the_valid_forms(text, word):
    with pytest.raises(ValueError) as err:
        parse_bus_url(text)
    assert repr(text) in str(err.value) and word in str(err.value) and "valid forms" in str(err.value)


def test_bad_url_is_rejected_before_anything_opens():
    with pytest.raises(ValueError, match="ff11::/16"):
        open_bus("udp:ff05::1@43113")


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_frames_cross_and_own_frames_do_not_come_back(kind, bus_url):
    url = bus_url(kind)
    with open_bus(url) as a, open_bus(url) as b:
        sent = [can.Message(arbitration_id=0x180 + i, data=bytes([i] * (i % 9)), is_extended_id=False)
                for i in range(1, 20)]
        for msg in sent:
            a.send(msg)
        got = [b.recv(1.0) for _ in sent]
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(m.arbitration_id, bytes(m.data)) for m in sent]
        assert a.recv(0.05) is None  # a CAN controller does not receive its own frames
        b.send(can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False))
        back = a.recv(1.0)
        assert back.arbitration_id == 0x701 and bytes(back.data) == b"\x05"
