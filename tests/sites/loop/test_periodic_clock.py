"""The loop clock's overrun rules (rths.sites.loop.hybrid.Periodic): skip, or catch up within a limit.

Real sleeps on the machine's monotonic clock; the stalls are long against the period so that a
loaded machine cannot turn one rule into the other."""

import time

import pytest

from rths.sites.loop.hybrid import Periodic

PERIOD = 1 / 1024


def _run(clock: Periodic, stall_at: int, stall_s: float, n: int = 80) -> list[float]:
    clock.start()
    late = []
    try:
        for k in range(n):
            late.append(clock.wait(k))
            if k == stall_at:
                time.sleep(stall_s)
    finally:
        clock.stop()
    return late


def test_an_actuator_clock_skips_the_ticks_an_overrun_took():
    clock = Periodic(PERIOD, spin=0.0004)
    late = _run(clock, 10, 0.02)
    # 20 ms is about 20 ticks: all skipped, not run late back to back (catching up would make
    # some 20 ticks late by more than 5 periods; a stall of this loaded machine may make one)
    assert clock.skipped >= 15
    assert sum(l > 5 * PERIOD for l in late) < 5


def test_a_catching_up_clock_runs_the_steps_gone_within_its_limit():
    clock = Periodic(PERIOD, spin=0.0004, catch_up=True, catch_up_limit=60)
    late = _run(clock, 10, 0.02)
    assert clock.skipped == 0
    assert late[11] > 0.015                  # the step after the stall ran at once, 20 ms late
    assert late[-1] < 0.25 * PERIOD or late[-1] < late[11] / 10   # and the clock caught up


def test_a_stall_beyond_the_catch_up_limit_is_skipped():
    clock = Periodic(PERIOD, spin=0.0004, catch_up=True, catch_up_limit=5)
    _run(clock, 10, 0.02)
    assert clock.skipped >= 15


def test_a_catching_up_clock_gives_each_measurement_half_a_period():
    clock = Periodic(PERIOD, spin=0.0004, catch_up=True)
    clock.start()
    try:
        clock.wait(0)
        time.sleep(0.01)
        clock.wait(1)                        # ten periods behind
        now = time.monotonic()
        assert clock.deadline() >= now + 0.5 * PERIOD - 1e-4
        assert clock.deadline() < now + PERIOD
    finally:
        clock.stop()
    plain = Periodic(PERIOD)
    plain.start()
    plain.wait(0)
    assert plain.deadline() == pytest.approx(plain.tick + PERIOD - plain.margin)
    plain.stop()
