"""The current driver's wire: set-points in mA, rounded and saturated to INTEGER16; TPDO1 decoded."""

import struct

import pytest

from rths.bus.current_driver_proto import (
    ACTUAL_COB_BASE,
    CURRENT_UNIT,
    SETPOINT_COB_BASE,
    current_driver_eds_path,
    decode_actual,
    encode_setpoint,
    milliamps,
)


@pytest.mark.parametrize("amps, counts", [(1.2345, 1234), (1.2346, 1235), (-0.5, -500), (0.0, 0),
                                          (40.0, 32767), (-40.0, -32768), (float("nan"), 0)])
def test_milliamps_round_and_saturate(amps, counts):
    assert milliamps(amps) == counts


def test_setpoint_and_actual_layouts():
    assert encode_setpoint(2.5, 0x1_0003) == struct.pack("<hH", 2500, 3)     # the counter wraps at 16 bits
    current, cycle, status = decode_actual(struct.pack("<hHH", -1250, 7, 0x9))
    assert current == pytest.approx(-1250 * CURRENT_UNIT) and (cycle, status) == (7, 0x9)


def test_cob_ids_and_eds():
    assert (SETPOINT_COB_BASE, ACTUAL_COB_BASE) == (0x200, 0x180)            # RPDO1, TPDO1 (CiA 301)
    assert current_driver_eds_path().is_file()
