"""``MultiRate``: an experimental site at the numerical step over a site at the actuator's rate.

Nakashima and Masaoka (1999) separate the *response analysis*, which steps at a rate chosen for
the structure (e.g. every 3.9 ms), from the *signal generation*, which drives the actuator every
period of its controller (e.g. 1 ms); OpenFresco keeps that generation inside the experimental
site, so the analysis loop never changes (Schellenberg, Mahin & Fenves 2009).  ``MultiRate`` is
that: to :func:`rths.sites.loop.hybrid.run_hybrid` (in process) or to an
:class:`~rths.sites.distributed.actor.ActorSite` (across a link) it is an
:class:`~rths.seams.ExperimentalSite` whose step is the numerical step ``h``;
underneath, every step runs ``ratio`` periods of the inner site (a
:class:`~rths.sites.loop.local.LocalSite`, usually behind its
:class:`~rths.sites.lab.safety.SafetySupervisor`), each with the command the
:class:`~rths.sites.loop.command_generator.CommandGenerator` makes from the targets known so far.

- **Lockstep** (no clock): ``run_hybrid`` hands the site target ``k + 1`` before it runs step
  ``k``, so every step interpolates between two known targets: deterministic, C2 through every
  target.
- **Real time** (:meth:`attach` a :class:`~rths.sites.loop.hybrid.Periodic` clock at the
  actuator's period, and a ``source`` that hands the site the targets that arrived): the
  actuator's clock never waits for the network.  Each period takes what arrived, extrapolates a
  target still travelling, brakes to rest and holds when one is late, and rejoins without a kink;
  the run aborts when a target is later than ``extrapolate_s + hold_s``.  The measurement of step
  ``k`` is returned at its last period whatever the link did, so the numerical site steps at its
  own rate, paced by the lab's clock.

The site keeps the fast-rate record (command, measurement, truth, timing) in arrays allocated and
touched before the first step (:meth:`prepare`): :meth:`tracking_criteria` gives the tracking
criteria at the actuator's rate (the benchmark's J1-J3 are the actuator's), :meth:`timing` the
actuator clock's figures.

References
----------
.. [1] M. Nakashima and N. Masaoka, "Real-time on-line test for MDOF systems", Earthquake Eng.
   Struct. Dyn. 28(4), 393-420, 1999.
.. [2] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rths.controllers.delay import positive_int
from rths.seams import NO_DEADLINE, LabSite, SupervisedSite
from rths.sites.loop.command_generator import CommandGenerator
from rths.sites.loop.hybrid import LoopTiming, Periodic, StepSeries

__all__ = ["MultiRate"]


class MultiRate:
    """An experimental site stepping every ``ratio`` periods of ``inner`` (see the module).

    Parameters
    ----------
    inner : LabSite
        At the actuator's period (one actuator in real time; several in lockstep): a
        :class:`~rths.sites.loop.local.LocalSite`, or one behind its interlocks (a
        :class:`~rths.seams.SupervisedSite`, whose trip and energy indicator this site reports).
    ratio : int
        Actuator periods per numerical step.
    dt : float
        The actuator's period (s).
    extrapolate_s, hold_s, brake_s, velocity_limit, jerk_limit : float
        Of the :class:`~rths.sites.loop.command_generator.CommandGenerator`.
    on_event : callable, optional
        Late-data transitions (:class:`rths.sites.loop.timescale.LateEvent`).
    """

    def __init__(self, inner: LabSite, ratio: int, dt: float, *, extrapolate_s: float = 0.01, hold_s: float = 0.1,
                 brake_s: float = 0.04, velocity_limit: float = 0.1, jerk_limit: float = 1000.0,
                 on_event: Callable | None = None) -> None:
        self.inner = inner
        self.ratio = positive_int(ratio, "ratio")
        self.dt = float(dt)
        self.n_actuators = int(inner.n_actuators)
        opts = {"extrapolate_s": extrapolate_s, "hold_s": hold_s, "brake_s": brake_s, "velocity_limit": velocity_limit,
                "jerk_limit": jerk_limit}
        # one generator per actuator; late-data events come from the first (they share the targets)
        self.generators = [CommandGenerator(self.ratio, self.dt, on_event=on_event if i == 0 else None, **opts)
                           for i in range(self.n_actuators)]
        self.clock: Periodic | None = None
        self.source: Callable[[], None] | None = None
        self.on_tick: Callable | None = None
        self._n = 0
        self.reset()

    # ------------------------------------------------------------------ set-up
    def attach(self, clock: Periodic | None, source: Callable[[], None] | None = None,
               on_tick: Callable | None = None) -> None:
        """Real time: the actuator's ``clock``; ``source()`` is called every period and hands
        the site the targets that arrived (:meth:`set_trial`); ``on_tick(j, xd, vd, ad, xm, fm,
        lateness)`` after every period (a recorder's hook: it must not wait)."""
        if clock is not None and abs(clock.period - self.dt) > 1e-12:
            raise ValueError(f"the clock's period {clock.period:g} s is not the actuator's {self.dt:g} s")
        self.clock, self.source, self.on_tick = clock, source, on_tick

    def prepare(self, n_steps: int) -> None:
        """Allocate (and touch) the fast-rate record of ``n_steps`` numerical steps."""
        n = max(1, int(n_steps)) * self.ratio
        self._n = n
        self._xd, self._xm, self._xt = StepSeries(n), StepSeries(n), StepSeries(n)
        self._lateness, self._late_daq, self._latency = StepSeries(n), StepSeries(n, bool), StepSeries(n)
        self._truth_known = True

    # ------------------------------------------------------------------ ExperimentalSite
    @property
    def void(self) -> bool:
        return self._void_reason is not None or bool(self.inner.void)

    @property
    def void_reason(self) -> str | None:
        return self._void_reason or self.inner.void_reason

    @property
    def aborted(self) -> bool:
        """The late-data monitor gave up (a target later than ``extrapolate_s + hold_s``)."""
        return self.generators[0].aborted

    @property
    def command(self):
        return self.inner.command

    @property
    def late(self) -> bool:
        """A period of the last step whose measurement missed its deadline."""
        return self._late

    @property
    def latency(self) -> float:
        return self.inner.latency

    def truth(self):
        return self.inner.truth()

    def reset(self, period: float = 0.0) -> None:
        """At rest; ``period`` (the numerical step) > 0 announces real time to the inner site."""
        fast = self.clock.period if self.clock is not None else (period / self.ratio if period else 0.0)
        self.inner.reset(fast)
        for g in self.generators:
            g.reset(0.0)
        self._aux: dict[int, object] = {}
        self._void_reason: str | None = None
        self._late = False
        self._step_target: tuple = (0.0, 0.0, 0.0)
        self._step_lateness = 0.0
        self._started = False
        if self._n:
            self.prepare(self._n // self.ratio)

    def start_from(self, x0, aux=None) -> None:
        """Real time: the first target (step 0) is where the actuators start (at rest)."""
        if self.n_actuators == 1:
            self.generators[0].reset(float(x0))
        else:
            for g, x in zip(self.generators, np.asarray(x0, dtype=float)):
                g.reset(float(x))
        if aux is not None:
            self._aux[0] = aux

    @property
    def tick(self) -> int:
        """The actuator period the next step begins with (or the one in progress)."""
        return self.generators[0].tick

    @property
    def step_target(self) -> tuple:
        """``(x, v, a)`` the last step began with (its target when it came in time)."""
        return self._step_target

    @property
    def step_lateness(self) -> float:
        """The latest the actuator's clock reached a tick of the last step (s)."""
        return self._step_lateness

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:
        """Target ``k`` (any time, any order: one that comes late is still a node)."""
        if self.n_actuators == 1:
            self.generators[0].push(k, xd, 0.0 if vd is None else vd, 0.0 if ad is None else ad)
        else:
            zero = np.zeros(self.n_actuators)
            v, a = (zero if vd is None else vd), (zero if ad is None else ad)
            for i, g in enumerate(self.generators):
                g.push(k, xd[i], v[i], a[i])
        if aux is not None:
            self._aux[k] = aux

    def get_daq(self, k: int, deadline: float = NO_DEADLINE):  # noqa: ARG002 - its clock sets each period's deadline
        """Run the ``ratio`` periods of step ``k``; the measurement at its end."""
        inner, clock, source, r = self.inner, self.clock, self.source, self.ratio
        if clock is not None and not self._started:   # the clock starts with the first step
            self._started = True
            clock.start()
        self._late = False
        self._step_lateness = 0.0
        xm = fm = None
        for m in range(r):
            j = k * r + m
            if source is not None:
                source()
            x, v, a = self._command()
            aux = None
            if m == 0:
                self._step_target = (x, v, a)
                aux = self._aux.pop(k, None)
            inner.set_trial(j, x, v, a, aux)
            if clock is not None:
                lateness = clock.wait(j)
                xm, fm = inner.get_daq(j, clock.deadline())
            else:
                lateness = 0.0
                xm, fm = inner.get_daq(j)
            self._record(j, x, xm, lateness)
            if lateness > self._step_lateness:
                self._step_lateness = lateness
            if self.on_tick is not None:
                self.on_tick(j, x, v, a, xm, fm, lateness)
            if inner.void:
                break
            if self.aborted:
                g = self.generators[0]
                self._void_reason = (f"no trial from the numerical site for {g.monitor.worst_late_s * 1e3:.1f} ms at "
                                     f"step {k}: extrapolated, braked to rest and held, then aborted")
                break
        return xm, fm

    def close(self) -> None:
        if self.clock is not None and self._started:
            self.clock.stop()
        self.inner.close()

    def set_on_event(self, on_event: Callable | None) -> None:
        """Where the late-data transitions go (an actor's events stream)."""
        self.generators[0].monitor.on_event = on_event

    # ------------------------------------------------------------------ the lab site under it
    # (a SupervisedSite to the actor that serves it: its interlocks are the inner site's)
    @property
    def local(self) -> LabSite:
        return self.inner.local if isinstance(self.inner, SupervisedSite) else self.inner

    @property
    def tripped(self) -> bool:
        """The site's interlocks stopped the test."""
        return isinstance(self.inner, SupervisedSite) and self.inner.tripped

    @property
    def trip_kind(self) -> str | None:
        return self.inner.trip_kind if isinstance(self.inner, SupervisedSite) else None

    @property
    def energy(self):
        return self.inner.energy if isinstance(self.inner, SupervisedSite) else None

    @property
    def watchdog_ms(self) -> int:
        return self.inner.watchdog_ms if isinstance(self.inner, SupervisedSite) else 0

    @property
    def watchdog_armed(self) -> bool:
        return isinstance(self.inner, SupervisedSite) and self.inner.watchdog_armed

    @property
    def setup(self):
        return self.inner.setup

    @property
    def controller(self):
        return self.inner.controller

    @property
    def auxiliary(self):
        return self.inner.auxiliary

    def bridge(self, targets) -> None:
        """Ticks lost (the predicted policy's): the inner site's controller steps through them."""
        self.inner.bridge(targets)

    # ------------------------------------------------------------------ the fast-rate record
    def timing(self) -> LoopTiming | None:
        """The actuator clock's figures (real time), one entry per period run."""
        if self.clock is None or not self._n:
            return None
        return LoopTiming(self.clock.period, np.asarray(self._lateness), np.asarray(self._late_daq),
                          np.asarray(self._latency), self.clock.skipped, self.clock.late)

    def late_data(self) -> dict:
        """The generator's late-data figures: the monitor's summary, late steps, periods
        extrapolated beyond a target and held, blends."""
        g = self.generators[0]
        return {**g.monitor.summary(), "late_steps": g.late_steps, "extrapolated_periods": g.extrapolated,
                "held_periods": g.held, "blends": g.blends}

    def tracking(self) -> dict:
        """Fast-rate arrays of the first actuator: ``xd`` (the command), ``xm`` (the measurement at
        the start of each period), ``x_true`` (None where unknown) and ``dt``."""
        xd = np.asarray(self._xd)
        n = xd.size
        xm = np.zeros(n)
        xm[1:] = np.asarray(self._xm)[: n - 1]   # the measurement a period starts from
        xt = None
        if self._truth_known:
            xt = np.zeros(n)
            xt[1:] = np.asarray(self._xt)[: n - 1]
        return {"dt": self.dt, "xd": xd, "xm": xm, "x_true": xt}

    def tracking_criteria(self) -> dict:
        """J1, J1_signed, J2, J3, J2_true at the actuator's rate (and ``J2_floor`` when the setup
        knows its measurement chain), with ``tracking_rate_hz``."""
        from rths.analysis.criteria import nrms, peak_error, signed_tracking_delay, tracking_delay

        a = self.tracking()
        xd, xm = a["xd"], a["xm"]
        if xd.size < 4:
            return {}
        e = xm - xd
        out = {"J1": 1e3 * tracking_delay(xd, xm, self.dt), "J1_signed": 1e3 * signed_tracking_delay(xd, xm, self.dt),
               "J2": nrms(e, xd), "J3": peak_error(e, xd),
               "J2_true": None if a["x_true"] is None else nrms(a["x_true"] - xd, xd),
               "tracking_rate_hz": 1.0 / self.dt}
        floor = self.inner.setup.ideal_sensor_error(xd)
        if floor is not None:
            out["J2_floor"] = nrms(floor, xd)
        return out

    # ------------------------------------------------------------------ internals
    def _command(self):
        if self.n_actuators == 1:
            return self.generators[0].step()
        cmds = [g.step() for g in self.generators]
        return tuple(np.array(c) for c in zip(*cmds))

    def _record(self, j: int, x, xm, lateness: float) -> None:
        if not self._n or j >= self._n:
            return
        one = self.n_actuators == 1
        self._xd.append(x if one else x[0])
        self._xm.append(xm if one else xm[0])
        truth = self.inner.truth()
        if truth is None:
            self._truth_known = False
            self._xt.append(math.nan)
        else:
            self._xt.append(truth[0] if one else truth[0][0])
        if self.clock is not None:
            late = bool(self.inner.late)
            self._late = self._late or late
            self._lateness.append(lateness)
            self._late_daq.append(late)
            self._latency.append(self.inner.latency)
