"""Equivalence (issue 4): the benchmark with the transfer system behind the CAN wire gives the
same criteria as the in-process run, within converter resolution (|delta J2| < 0.2 points)."""

import pytest

from rths.experiments.vrths import run_case
from rths.sites.lab.can_setup import open_can_setup
from rths.structures.ground_motion import GroundMotion, elcentro


@pytest.fixture(scope="module")
def record():
    gm = elcentro().scaled(0.4)
    n = int(5.0 / gm.dt)
    return GroundMotion(dt=gm.dt, accel=gm.accel[:n], name="elcentro-5s")


@pytest.mark.parametrize("kind", ["virtual", "udp"])
def test_criteria_over_can_match_in_process(record, kind, bus_url):
    local = run_case(1, "pi-lead", record, seed=3)
    with open_can_setup(bus_url(kind, "bench"), seed=3, spawn_emulator=True) as setup:
        wire = run_case(1, "pi-lead", record, seed=3, setup=setup)
    assert not local.void and not wire.void
    for key in ("J1", "J3", "J4", "J7"):
        assert wire.criteria[key] == pytest.approx(local.criteria[key], abs=0.2)
    assert abs(wire.criteria["J2"] - local.criteria["J2"]) < 0.2
    assert local.criteria["J2"] > 1.0   # a real tracking error, not zeros
    # the floor: over the wire from the emulator's own noise sequence (an ideal actuator through
    # its measurement chain), in process from the true displacement; they differ only in where
    # the A/D rounds
    assert wire.criteria["J2_floor"] == pytest.approx(local.criteria["J2_floor"], abs=0.01)
    assert 0.05 < local.criteria["J2_floor"] < local.criteria["J2"]


def test_the_floor_of_nodes_started_elsewhere_is_unknown(record, bus_url):
    """Nodes this setup did not start (another host, real devices): their noise is not ours to replay."""
    from rths.bus.can import open_bus
    from rths.emulator.host import EmulatorHost

    url = bus_url("virtual", "elsewhere")
    with open_bus(url) as bus:
        host = EmulatorHost(bus, {"seed": 3}).start_thread()
        try:
            with open_can_setup(url, seed=3, spawn_emulator=False) as setup:
                wire = run_case(1, "pi-lead", record, seed=3, setup=setup)
        finally:
            host.stop()
    assert wire.criteria["J2"] > 1.0 and wire.criteria.get("J2_floor") is None
