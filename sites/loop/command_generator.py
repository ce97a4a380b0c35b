"""The actuator command between numerical targets, continuous to the acceleration (multi-rate).

In a multi-rate test (Nakashima & Masaoka 1999) the response analysis steps every ``h`` and the
actuator's controller every ``dt = h / ratio``; between two targets the command must be made at
the actuator's rate, and in real time the next target is still travelling when the step begins.
OpenFresco's predictor-corrector (Schellenberg, Mahin & Fenves 2009) extrapolates the last
targets, interpolates to the new one when it arrives and holds when it is late: its command is
continuous, but its velocity jumps at every switch, at every target and at a hold, and a
model-based feedforward (which differentiates the command three times) turns each jump into a
spike.  :class:`CommandGenerator` keeps the command continuous to its acceleration (its jerk is
bounded) whatever the targets do:

- **interpolate**: between two known targets the command is the quintic Hermite polynomial
  through both targets' displacement, velocity and acceleration (the integrator's own rates);
  consecutive segments share their end values, so the command is C2 through every target and
  exact at it;
- **predict**: while the next target is not known the newest one is carried forward by its
  Taylor expansion (``x + v tau + a tau^2 / 2 + j tau^3 / 6``, the jerk from the last two targets'
  accelerations);
- **late, then hold**: a target later than its step is extrapolated for ``extrapolate_s``, then
  the command *decelerates to rest* along a cubic velocity profile that starts from the
  extrapolation's own velocity and acceleration (no velocity step), over at least ``brake_s``
  and long enough for ``jerk_limit``; beyond ``extrapolate_s + hold_s`` the test aborts
  (:class:`rths.sites.loop.timescale.LateDataMonitor` states and events);
- **blend**: whenever new knowledge changes the plan (a target arrives, a hold ends) the
  difference between the old and the new plan at that instant (value, velocity, acceleration)
  becomes an *offset* that is taken out along a minimum-jerk quintic (Flash & Hogan 1985) over a
  time long enough for ``velocity_limit``, ``acceleration_limit`` and ``jerk_limit``: the
  command never jumps in value, velocity or acceleration, and it rejoins the targets within the
  step when the correction is small (a target that arrived in time is met at its step).

The step interface of the lab's fast loop: :meth:`reset`, :meth:`push` targets as they arrive
(any order; a late one still counts as a node), then :meth:`step` once per actuator period,
returning the command and its velocity and acceleration.

References
----------
.. [1] M. Nakashima and N. Masaoka, "Real-time on-line test for MDOF systems", Earthquake Eng.
   Struct. Dyn. 28(4), 393-420, 1999.
.. [2] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009 (the predictor-corrector of the three-loop architecture).
.. [3] T. Flash and N. Hogan, "The coordination of arm movements: an experimentally confirmed
   mathematical model", J. Neurosci. 5(7), 1688-1703, 1985 (the minimum-jerk quintic).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from rths.controllers.delay import positive_int
from rths.sites.loop.timescale import EXTRAPOLATING, ON_TIME, LateDataMonitor, MonitoredTargets

__all__ = ["CommandGenerator", "Quintic", "hermite_quintic", "brake_duration"]


@dataclass(frozen=True)
class Quintic:
    """``p(t) = sum_k c_k s^k``, ``s = (t - t0) / T`` on ``[t0, t0 + T]``; constant beyond its end."""

    t0: float
    T: float
    c: tuple[float, float, float, float, float, float]
    #: the values at ``t0`` exactly (a target's own, where the segment starts at one)
    start: tuple[float, float, float] | None = None

    def at(self, t: float) -> tuple[float, float, float]:
        """Value, first and second derivative at ``t`` (the end values after the end)."""
        if t == self.t0 and self.start is not None:
            return self.start
        T = self.T
        s = (t - self.t0) / T
        if s >= 1.0:
            s = 1.0
        c0, c1, c2, c3, c4, c5 = self.c
        p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        d1 = c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
        d2 = 2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
        return p, d1 / T, d2 / (T * T)

    def peak_jerk(self) -> float:
        """Largest ``|p'''|`` on the segment (a quadratic in ``s``: its ends and its vertex)."""
        _, _, _, c3, c4, c5 = self.c
        pts = [0.0, 1.0]
        if c5 != 0.0:
            v = -c4 / (5.0 * c5)
            if 0.0 < v < 1.0:
                pts.append(v)
        return max(abs(6 * c3 + s * (24 * c4 + 60 * c5 * s)) for s in pts) / self.T ** 3


def hermite_quintic(t0: float, T: float, start: tuple[float, float, float],
                    end: tuple[float, float, float]) -> Quintic:
    """The quintic through ``start = (p, v, a)`` at ``t0`` and ``end`` at ``t0 + T``."""
    p0, v0, a0 = start
    p1, v1, a1 = end
    dp = p1 - p0
    V0, V1, A0, A1 = v0 * T, v1 * T, a0 * T * T, a1 * T * T
    c3 = 10 * dp - 6 * V0 - 4 * V1 - 1.5 * A0 + 0.5 * A1
    c4 = -15 * dp + 8 * V0 + 7 * V1 + 1.5 * A0 - A1
    c5 = 6 * dp - 3 * V0 - 3 * V1 - 0.5 * A0 + 0.5 * A1
    return Quintic(t0, T, (p0, V0, 0.5 * A0, c3, c4, c5), (float(p0), float(v0), float(a0)))


def _brake(t0: float, T: float, p: float, v: float, a: float) -> Quintic:
    """To rest from ``(p, v, a)`` over ``T`` along a cubic velocity profile (a quartic: the quintic
    through the end position the profile itself reaches)."""
    return hermite_quintic(t0, T, (p, v, a), (p + 0.5 * v * T + a * T * T / 12.0, 0.0, 0.0))


def brake_duration(v: float, a: float, minimum: float, jerk_limit: float) -> float:
    """The shortest ``T >= minimum`` over which a cubic velocity profile from ``(v, a)`` to rest
    keeps ``|jerk| <= jerk_limit`` (its jerk is largest at an end: ``2 |3 v + 2 a T| / T^2`` and
    ``2 |3 v + a T| / T^2``)."""
    T = max(minimum, 1e-6)

    def peak(T: float) -> float:
        return 2.0 * max(abs(3 * v + 2 * a * T), abs(3 * v + a * T)) / (T * T)

    while peak(T) > jerk_limit and T < 10.0:
        T *= 1.25
    return T


class CommandGenerator(MonitoredTargets):
    """The actuator command between numerical targets, C2 in time (see the module).

    Parameters
    ----------
    ratio : int
        Actuator periods per numerical step.
    dt : float
        Actuator period (s); the numerical step is ``h = ratio * dt``.
    extrapolate_s, hold_s : float
        A target later than its step is extrapolated this long, then the command brakes to rest
        and holds; beyond both the state is ABORTED.
    brake_s : float
        Shortest deceleration to rest (s).
    velocity_limit, jerk_limit : float
        What the offset blends and the brake are sized for (m/s, m/s^3): a blend of a small
        correction ends within the step, a large one (after a hold) lasts as long as they ask,
        up to :attr:`MAX_BLEND_S`.
    on_event : callable, optional
        ``on_event(LateEvent)`` at every late-data transition.

    Attributes
    ----------
    late_steps : int
        Steps whose target was not known when the step began (each one ran extrapolated).
    extrapolated, held : int
        Actuator periods spent beyond the newest target's step while extrapolating, and while
        braking or at rest.
    """

    #: longest blend of an offset (s)
    MAX_BLEND_S = 0.1

    def __init__(self, ratio: int, dt: float, *, extrapolate_s: float = 0.01, hold_s: float = 0.1,
                 brake_s: float = 0.04, velocity_limit: float = 0.1, jerk_limit: float = 1000.0,
                 on_event: Callable | None = None) -> None:
        self.ratio = positive_int(ratio, "ratio")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive actuator period in seconds, got {dt!r}")
        for name, value in (("brake_s", brake_s), ("velocity_limit", velocity_limit), ("jerk_limit", jerk_limit)):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        self.dt = float(dt)
        self.h = self.ratio * self.dt
        self.brake_s = float(brake_s)
        self.v_lim, self.j_lim = float(velocity_limit), float(jerk_limit)
        self.monitor = LateDataMonitor(extrapolate_s, hold_s, on_event)
        self.reset()

    # ------------------------------------------------------------------ step interface
    def reset(self, x0: float = 0.0) -> None:
        """At rest at ``x0``: target 0; the next :meth:`step` is tick 0."""
        self.monitor.reset()
        self._targets: dict[int, tuple[float, float, float]] = {0: (float(x0), 0.0, 0.0)}
        self.newest = 0
        self._j = 0
        self._plan: tuple = ("extrapolate", 0, None)   # what the base trajectory is made of
        self._segment: Quintic | None = None
        self._segment_key: tuple[int, int] | None = None
        self._brake: Quintic | None = None
        self._offset: Quintic | None = None
        self.late_steps = self.extrapolated = self.held = 0
        self.blends = 0
        self.command, self.velocity, self.acceleration = float(x0), 0.0, 0.0

    @property
    def tick(self) -> int:
        """The tick the next :meth:`step` makes."""
        return self._j

    def push(self, i: int, x: float, v: float = 0.0, a: float = 0.0) -> None:
        """Target of numerical step ``i`` (displacement, velocity, acceleration); older than the
        step in progress and already known ones are ignored."""
        i = int(i)
        x, v, a = float(x), float(v), float(a)
        if not (math.isfinite(x) and math.isfinite(v) and math.isfinite(a)):
            raise ValueError(f"target {i} must be finite, got ({x!r}, {v!r}, {a!r})")
        if i == 0 and self._j == 0:   # the initial state itself (its rates: the integrator's at rest)
            self._targets[0] = (x, v, a)
            self.command, self.velocity, self.acceleration = x, v, a
            return
        if i in self._targets or i < min(self._targets):
            return
        self._targets[i] = (x, v, a)
        if i > self.newest:
            self.newest = i
        if len(self._targets) > 8:   # keep what the plans can use: the targets ahead, three behind
            i0 = self._j // self.ratio
            behind = sorted(k for k in self._targets if k <= i0)
            in_use = self._plan[1:]
            for old in behind[:-3]:
                if old not in in_use:
                    del self._targets[old]

    def step(self) -> tuple[float, float, float]:
        """The command of the next actuator period: ``(x, v, a)``."""
        j = self._j
        self._j += 1
        t = j * self.dt
        r = self.ratio
        if j % r == 0 and j // r not in self._targets and j // r > self.newest:
            self.late_steps += 1
        # the target of step newest + 1 is the command of its first tick: from then on it is late
        late_s = t - (self.newest + 1) * self.h + self.dt if j // r > self.newest else 0.0
        state = self.monitor.update(j // r, t, late_s)
        plan = self._choose(j, state)
        if plan != self._plan:
            self._switch(plan, t)
        base = self._base(t)
        p, v, a = base
        if self._offset is not None:
            op, ov, oa = self._offset.at(t)
            p, v, a = p + op, v + ov, a + oa
            if t >= self._offset.t0 + self._offset.T:
                self._offset = None
        if late_s > 0.0:
            if plan[0] == "extrapolate":
                self.extrapolated += 1
            else:
                self.held += 1
        self.command, self.velocity, self.acceleration = p, v, a
        return p, v, a

    # ------------------------------------------------------------------ plans
    def _choose(self, j: int, state: str) -> tuple:
        """What the base trajectory is at tick ``j``: a segment between two known targets, the
        newest target's extrapolation, or the brake after it."""
        i0 = j // self.ratio
        below = [i for i in self._targets if i <= i0]
        above = [i for i in self._targets if i > i0]
        a = max(below)
        if above:
            return ("segment", a, min(above))
        if state in (ON_TIME, EXTRAPOLATING):
            return ("extrapolate", a, None)
        return ("brake", a, None)

    def _switch(self, plan: tuple, t: float) -> None:
        """New knowledge: the difference between the old and the new plan at ``t`` becomes an
        offset taken out smoothly (the command stays C2)."""
        old = self._base(t)
        kind = plan[0]
        if kind == "brake":   # decelerate from where the extrapolation is now
            p, v, a = old
            T = brake_duration(v, a, self.brake_s, self.j_lim)
            self._brake = _brake(t, T, p, v, a)
        self._plan = plan
        new = self._base(t)
        e = [o - n for o, n in zip(old, new)]
        if self._offset is not None:
            e = [x + y for x, y in zip(e, self._offset.at(t))]
        if max(abs(e[0]), abs(e[1]) * self.dt, abs(e[2]) * self.dt * self.dt) < 1e-12:
            self._offset = None
            return
        self.blends += 1
        self._offset = self._blend(t, e)

    def _blend(self, t: float, e: list[float]) -> Quintic:
        """The offset ``e`` at ``t`` (value, velocity, acceleration) to zero along a quintic.

        Its duration: what is left of the step (at least half a step), so that a target that came
        in time is met at its step; longer when the offset asks for it: about ``jerk_limit`` (each
        initial value alone, ``e0``, ``e1``, ``e2``, gives the quintic a starting jerk of
        ``60 e0 / T^3``, ``36 e1 / T^2``, ``9 e2 / T``) and ``velocity_limit`` (``1.875 e0 / T``
        for a pure displacement); never more than :attr:`MAX_BLEND_S`, since an offset taken out
        slowly carries its initial velocity and acceleration far before it turns back.
        """
        step_end = (math.floor(t / self.h + 1e-9) + 1) * self.h
        J = self.j_lim
        T = max(step_end - t, 0.5 * self.h, (60 * abs(e[0]) / J) ** (1 / 3), (36 * abs(e[1]) / J) ** 0.5,
                9 * abs(e[2]) / J, 1.875 * abs(e[0]) / self.v_lim)
        return hermite_quintic(t, min(T, self.MAX_BLEND_S), (e[0], e[1], e[2]), (0.0, 0.0, 0.0))

    def _base(self, t: float) -> tuple[float, float, float]:
        kind, a, b = self._plan
        if kind == "segment":
            segment = self._segment
            if segment is None or self._segment_key != (a, b):
                segment = self._segment = hermite_quintic(a * self.h, (b - a) * self.h, self._targets[a],
                                                          self._targets[b])
                self._segment_key = (a, b)
            return segment.at(t)
        if kind == "brake" and self._brake is not None:
            return self._brake.at(t)
        return self._taylor(a, t)

    def _taylor(self, n: int, t: float) -> tuple[float, float, float]:
        """Target ``n`` carried to ``t`` by its Taylor expansion (jerk from the target before it)."""
        x, v, a = self._targets[n]
        prev = self._targets.get(n - 1)
        jerk = (a - prev[2]) / self.h if prev is not None else 0.0
        tau = t - n * self.h
        return (x + tau * (v + tau * (0.5 * a + tau * jerk / 6.0)),
                v + tau * (a + 0.5 * jerk * tau), a + jerk * tau)
