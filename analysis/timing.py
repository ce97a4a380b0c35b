"""Did a run's real time hold?  The timing verdict beside a real-time run's state.

A real-time hybrid test that "completed" may not have been a real-time test: on a loaded machine
the lab's clock misses its cycles (a late tick, a measurement after its deadline, a tick lost to
a stall), targets arrive after their step and are extrapolated, and a target that stays away
makes the actuator brake and hold while the structure goes on.  The criteria of such a run say
what it cost the response, not that its time base held.  :func:`timing_verdict` says it, from
three figures the experimental site measures:

- *missed cycles*: the share of the actuator clock's periods that missed their slot
  (:attr:`rths.sites.loop.hybrid.LoopTiming.missed`);
- *late targets*: the share of numerical steps whose target arrived after the step began (run
  extrapolated);
- *the longest hold*: how long the command stood braked or at rest, waiting for a target, in
  the worst episode (the newest target's lateness beyond the extrapolation bound).

============  =============================================================================
verdict       when
============  =============================================================================
``held``      missed cycles < 1 %, late targets < 1 %, and the command never held
``lost``      missed cycles >= 10 %, or late targets >= 10 %, or a hold of 50 ms or more
``degraded``  anything in between
============  =============================================================================

Why these bounds: at 1 % a late cycle or target is an event (ten a second at 1024 Hz), each
extrapolated to third order, and the criteria of such runs equal those of the lockstep run
within the noise; at 10 % the run's clock is no longer the actuator's, and a 50 ms hold (the
partition's critical round-trip delay is 10-15 ms for the benchmark) leaves the specimen still
for several times what the coupling tolerates.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TimingVerdict", "timing_verdict", "HELD", "DEGRADED", "LOST", "THRESHOLDS"]

HELD, DEGRADED, LOST = "held", "degraded", "lost"

#: the documented bounds: (held below, lost at or above)
THRESHOLDS = {"missed_percent": (1.0, 10.0), "late_percent": (1.0, 10.0), "longest_hold_ms": (0.0, 50.0)}


@dataclass(frozen=True)
class TimingVerdict:
    """The verdict and the figures it was drawn from."""

    verdict: str
    missed_percent: float
    late_percent: float
    longest_hold_ms: float
    why: str

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def timing_verdict(missed_percent: float, late_percent: float, longest_hold_ms: float) -> TimingVerdict:
    """``held``, ``degraded`` or ``lost`` (see the module) for a real-time run's figures."""
    figures = {"missed_percent": float(missed_percent), "late_percent": float(late_percent),
               "longest_hold_ms": max(0.0, float(longest_hold_ms))}
    names = {"missed_percent": "missed cycles", "late_percent": "late targets", "longest_hold_ms": "longest hold"}
    units = {"missed_percent": "%", "late_percent": "%", "longest_hold_ms": "ms"}
    lost = [k for k, v in figures.items() if v >= THRESHOLDS[k][1]]
    # held: below each bound (and no hold at all)
    over = [k for k, v in figures.items() if (v > 0.0 if k == "longest_hold_ms" else v >= THRESHOLDS[k][0])]
    verdict = LOST if lost else DEGRADED if over else HELD

    def say(k: str) -> str:
        return f"{names[k]} {figures[k]:.3g} {units[k]}"

    if verdict == HELD:
        why = (f"missed cycles {figures['missed_percent']:.3g} % and late targets {figures['late_percent']:.3g} % "
               "below 1 %, no hold")
    elif verdict == LOST:
        why = ", ".join(f"{say(k)} (lost at {THRESHOLDS[k][1]:g} {units[k]})" for k in lost)
    else:
        why = ", ".join(say(k) + (" (held: none)" if k == "longest_hold_ms" else
                                  f" (held below {THRESHOLDS[k][0]:g} {units[k]})") for k in over)
    return TimingVerdict(verdict, figures["missed_percent"], figures["late_percent"], figures["longest_hold_ms"], why)
