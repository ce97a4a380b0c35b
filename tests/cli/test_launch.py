"""rths.cli.launch: the processes of one ``rths run`` (each lab's bus, the coordinator's
endpoints, stopping real processes in order)."""

from __future__ import annotations

import ipaddress
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rths.cli.launch import _check_buses, coordinator_endpoints, private_bus, stop
from rths.config.definition import apply_overrides, load_test
from rths.errors import UserError

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_private_bus_is_an_interface_local_group_of_its_own():
    buses = {private_bus("udp:") for _ in range(20)}
    assert len(buses) > 1   # not the one default group every run on the host shares
    for bus in buses:
        m = re.fullmatch(r"udp:(ff11::[0-9a-f]+)@(\d+)", bus)
        assert m, bus
        assert ipaddress.IPv6Address(m.group(1)) in ipaddress.IPv6Network("ff11::/16")   # the network rule
        assert 40000 <= int(m.group(2)) < 60000
    assert private_bus("socketcan:vcan0") == "socketcan:vcan0"   # a named bus is the user's


def test_two_labs_on_one_socketcan_bus_are_refused():
    defn = load_test(EXAMPLES / "two_specimens.toml")
    _check_buses(defn)   # both on udp: (each gets its own group)
    same = apply_overrides(defn, **{"labs.A.bus": "socketcan:vcan7", "labs.B.bus": "socketcan:vcan7"})
    with pytest.raises(UserError, match=r"experimental\.B\.bus = 'socketcan:vcan7' is lab A's bus too"):
        _check_buses(same)


def test_coordinator_endpoints_through_a_router():
    defn = load_test(EXAMPLES / "two_specimens.toml")
    routed = apply_overrides(defn, **{"sites.router": ["tcp/127.0.0.1:7599"]})
    assert coordinator_endpoints(routed) == ["tcp/127.0.0.1:7599"]


def test_stop_waits_for_the_sites_and_ends_the_services_last():
    site = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit(3)"])
    service = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    codes = stop({"emulator.A": service, "numerical": site}, timeout=10.0)
    assert list(codes) == ["numerical", "emulator.A"]   # the sites first, the emulator last
    assert codes["numerical"] == 3
    assert codes["emulator.A"] == -15   # told to stop (SIGTERM), not waited for
