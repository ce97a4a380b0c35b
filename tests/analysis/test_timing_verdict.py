"""The timing verdict: its documented bounds, each one able to move a run across them."""

import pytest

from rths.analysis.timing import DEGRADED, HELD, LOST, timing_verdict


@pytest.mark.parametrize("missed, late, hold, verdict", [
    (0.3, 0.1, 0.0, HELD),
    (0.99, 0.99, 0.0, HELD),
    (1.0, 0.1, 0.0, DEGRADED),      # at the bound: no longer held
    (0.3, 1.5, 0.0, DEGRADED),
    (0.3, 0.1, 0.5, DEGRADED),      # any hold at all
    (9.99, 9.99, 49.9, DEGRADED),
    (10.0, 0.1, 0.0, LOST),
    (0.3, 21.0, 0.0, LOST),
    (124.0, 21.0, 0.0, LOST),       # the run beside two CPU-bound processes
    (0.3, 0.1, 50.0, LOST),
])
def test_the_verdict_follows_the_documented_bounds(missed, late, hold, verdict):
    v = timing_verdict(missed, late, hold)
    assert v.verdict == verdict
    assert v.as_dict()["missed_percent"] == missed


def test_the_reason_names_what_crossed_a_bound():
    v = timing_verdict(12.0, 0.5, 80.0)
    assert "missed cycles 12 %" in v.why and "longest hold 80 ms" in v.why and "late targets" not in v.why
    assert "no hold" in timing_verdict(0.2, 0.1, 0.0).why
