"""The master's side of the MR damper current driver (rths.bus.current_driver) on a real
python-can bus, with the emulated driver node behind it: the identity and parameters read by
SDO, a parameter written in pre-operational, and the actual current of each cycle against the
closed-form first-order rise ``i_sp (1 - exp(-n dt / tau))`` (rounded to the wire's mA)."""

from __future__ import annotations

import math

import pytest

from rths.bus.current_driver import DRIVER_PRODUCT_CODE, CurrentDriverClient
from rths.bus.current_driver_proto import STATUS_ENABLED, DriverObj
from rths.errors import ProtocolError
from rths.experiments.mr_damper.lab import open_damper_can_setup
from rths.experiments.mr_damper.model import RATE_HZ

DT = 1 / RATE_HZ


def _rise(setup, driver, setpoint, n):
    actual = []
    for _ in range(n):
        driver.send(setpoint)
        setup.master.cycle([0.0])
        assert driver.cycle == setup.master.k & 0xFFFF and driver.status & STATUS_ENABLED
        actual.append(driver.actual)
    return actual


def test_the_driver_client_reads_configures_and_drives_the_node(bus_url):
    with open_damper_can_setup(bus_url("virtual")) as setup:
        d = setup.driver
        assert isinstance(d, CurrentDriverClient)
        assert d.read((0x1018, 2)) == DRIVER_PRODUCT_CODE
        d.check_device()
        tau, rated, span = d.parameters()
        assert (tau, rated, span) == pytest.approx((0.025, 2.5, 5.0))
        setup.reset()
        got = _rise(setup, d, 1.0, 30)
        expected = [1.0 - math.exp(-n * DT / tau) for n in range(1, 31)]
        assert got == pytest.approx(expected, abs=1e-3)       # one mA: the wire's unit
        assert d.problem() is None and d.setpoint == 1.0
        # a slower driver, written by SDO while pre-operational (reset halts, then starts)
        d.halt()
        d.write(DriverObj.TIME_CONSTANT, 0.05)
        assert d.parameters()[0] == pytest.approx(0.05)
        setup.reset()
        got = _rise(setup, d, 2.0, 10)
        assert got == pytest.approx([2.0 * (1.0 - math.exp(-n * DT / 0.05)) for n in range(1, 11)], abs=1e-3)


def test_a_tpdo_of_another_layout_or_cycle(bus_url):
    with open_damper_can_setup(bus_url("virtual")) as setup:
        d = setup.driver
        with pytest.raises(ProtocolError, match="TPDO1 of 2 bytes is not the rths layout"):
            d._on_actual(b"\x00\x01", 1)
        assert d._on_actual(bytes(6), 5) is False            # cycle 0 answering cycle 5: stale, ignored
        assert d.problem() == f"current driver node {d.node_id} is not enabled (status 0x00)"
