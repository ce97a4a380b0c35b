"""The hybrid loop: one loop for every placement of the sites and every clock.

``run_hybrid(numerical, site, clock)`` runs a real-time hybrid simulation: the numerical
substructure (:class:`rths.seams.NumericalSubstructure`) computes where the interface must go, the
experimental site (:mod:`rths.seams`: in this process, behind the CAN wire, or across a zenoh
link) makes the actuators go there, and the measured force goes back into the next step.  The same
loop runs the benchmark, tracking tests (a prescribed trajectory in place of the structure),
identification excitations and real-time CAN cycles.

Timing (that of the benchmark's Simulink model, Silva et al. 2020, so J1 compares with the
paper): at step ``k`` the controller sees the trial ``x_d[k]`` and the measurement ``x_m[k]``,
``f_m[k]`` read at the end of step ``k - 1``; its command is held over ``[t_k, t_k+1]``; the
numerical substructure advances to ``k + 1`` with ``f_m[k]`` held; ``x_m[k+1]``, ``f_m[k+1]`` are
read at the end of the step.  Trial ``k + 1`` depends on ``f_m[k]`` only, so the loop computes,
checks and hands it to the site *before* it executes step ``k``: a remote site has it one step
early, and a CAN site sends the next set-point right after the current measurement.

Clocks: :class:`Lockstep` waits for every measurement (deterministic, as fast as the parts allow);
:class:`Periodic` holds a fixed rate from a steady clock, as a lab's controller does, spinning to
each tick (a sleeping process wakes late on a virtual machine) with the garbage collector frozen,
and counts lateness, late measurements and skipped ticks, never assuming them away.

Every trial is validated before it is sent (:class:`TargetLimits`); a rejected one ends the run
with the reason, before the actuator moves.

References
----------
.. [1] C. E. Silva, D. Gomez, A. Maghareh, S. J. Dyke and B. F. Spencer Jr., "Benchmark control
   problem for real-time hybrid simulation", Mech. Syst. Signal Process. 135, 106381, 2020.
.. [2] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009.
"""

from __future__ import annotations

import gc
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rths.analysis.criteria import CRITERIA, evaluate
from rths.errors import RthsError
from rths.seams import NO_DEADLINE, ExperimentalSite, NumericalSubstructure

__all__ = ["run_hybrid", "HybridResult", "RTHSResult", "Lockstep", "Periodic", "TargetLimits", "StepSeries",
           "LoopTiming", "UNSTABLE_DISPLACEMENT"]

#: a desired displacement beyond this (m) means the loop has gone unstable
UNSTABLE_DISPLACEMENT = 1.0


# ---------------------------------------------------------------------------------------------
# target validation
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TargetLimits:
    """Bounds every trial must respect before it is sent (site-level safety).

    Parameters
    ----------
    displacement : float
        Largest ``|x_d|`` (m); default :data:`UNSTABLE_DISPLACEMENT`, beyond which the loop is
        unstable whatever the actuator; give the stroke to refuse targets beyond it.
    velocity, acceleration : float
        Largest ``|v_d|`` (m/s) and ``|a_d|`` (m/s^2); default unbounded.
    increment : float
        Largest ``|x_d[k+1] - x_d[k]|`` (m); default unbounded.
    force : float
        Largest measured ``|f_m|`` (N) before the next step may run (:meth:`check_force`; the
        experimental site's interlock, :mod:`rths.sites.lab.safety`); default unbounded.
    """

    displacement: float = UNSTABLE_DISPLACEMENT
    velocity: float = math.inf
    acceleration: float = math.inf
    increment: float = math.inf
    force: float = math.inf

    def __post_init__(self) -> None:
        for name in ("displacement", "velocity", "acceleration", "increment", "force"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"TargetLimits.{name} must be positive (m, m/s, m/s^2, m, N), got {value!r}")

    def check(self, k: int, xd, vd, ad, previous) -> str | None:
        """None when the trial of step ``k`` is acceptable, else why not."""
        x = np.abs(np.asarray(xd, dtype=float))
        if not np.all(x < self.displacement):  # also catches NaN
            return f"target rejected at step {k}: |x_d| = {np.max(x):.4g} m, limit {self.displacement:.4g} m"
        for name, value, limit, unit in (("v_d", vd, self.velocity, "m/s"), ("a_d", ad, self.acceleration, "m/s^2")):
            if value is not None and limit < math.inf:
                v = np.abs(np.asarray(value, dtype=float))
                if not np.all(v < limit):
                    return f"target rejected at step {k}: |{name}| = {np.max(v):.4g} {unit}, limit {limit:.4g} {unit}"
        if previous is not None and self.increment < math.inf:
            d = np.abs(np.asarray(xd, dtype=float) - np.asarray(previous, dtype=float))
            if not np.all(d <= self.increment):
                return (f"target rejected at step {k}: increment {np.max(d):.4g} m in one step, "
                        f"limit {self.increment:.4g} m")
        return None

    def check_force(self, k: int, fm) -> str | None:
        """None when the force measured at the end of step ``k`` is within bounds, else why not."""
        if self.force == math.inf:
            return None
        f = np.abs(np.asarray(fm, dtype=float))
        if not np.all(f < self.force):   # also catches NaN
            return f"measured force rejected at step {k}: |f_m| = {np.max(f):.1f} N, limit {self.force:g} N"
        return None

    @property
    def simple(self) -> bool:
        """Only the displacement bound (the hot path checks it on a float)."""
        return self.velocity == self.acceleration == self.increment == math.inf


# ---------------------------------------------------------------------------------------------
# clocks
# ---------------------------------------------------------------------------------------------
class Lockstep:
    """Wait for every measurement: no wall clock, deterministic."""

    period = 0.0

    def start(self) -> None:
        """Nothing to prepare."""

    def wait(self, k: int) -> float:  # noqa: ARG002
        return 0.0

    def deadline(self) -> float:
        return NO_DEADLINE

    def stop(self) -> None:
        """Nothing to release."""


class Periodic:
    """A fixed rate from a steady clock (``time.monotonic``), as a lab's controller keeps.

    Parameters
    ----------
    period : float
        Step period (s).
    spin : float, optional
        Sleep until ``spin`` before each tick, then spin; default (None) the whole period is spun:
        ``time.sleep`` on a virtual machine overshoots by about 0.1 ms at the median and by 2 ms
        or more once in a thousand (``bench/vm_wakeup.py``).
    late : float, optional
        A tick reached more than ``late`` after its time is late (default a quarter period);
        after an overrun the ticks already gone are skipped and counted, never burst through.
    margin : float
        The measurement deadline is ``margin`` before the next tick (default 50 us), so the next
        command leaves before it.
    lead : float
        Seconds from :meth:`start` to the first tick.
    freeze_gc : bool
        ``gc.freeze()`` and ``gc.disable()`` during the run: a full collection of the heap an
        import leaves pauses for tens of milliseconds.
    catch_up : bool
        After an overrun, run the steps gone back to back until the clock is caught up instead
        of skipping their ticks (a numerical site that feeds a lab's playout buffer must not
        drift behind it; an actuator loop must never burst, the default).
    catch_up_limit : int, optional
        With ``catch_up``: catch up at most this many periods; an overrun longer than that skips
        its ticks as without ``catch_up`` (default: no limit).
    start_at : float, optional
        Wall-clock time (``time.time()``) of the first tick, instead of ``lead`` after
        :meth:`start`: two sites that agreed on it run their clocks in step (the ``predicted``
        policy; their clocks must be synchronised, e.g. by NTP or PTP).
    """

    def __init__(self, period: float, *, spin: float | None = None, late: float | None = None,
                 margin: float = 50e-6, lead: float = 0.01, freeze_gc: bool = True, catch_up: bool = False,
                 start_at: float | None = None, catch_up_limit: int | None = None) -> None:
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period must be a positive step in seconds, got {period!r}")
        self.period = float(period)
        self.spin = self.period if spin is None else float(spin)
        if not self.spin >= 0:
            raise ValueError(f"spin must be >= 0 seconds, got {spin!r}")
        self.late = self.period / 4 if late is None else float(late)
        self.margin = float(margin)
        self.lead = float(lead)
        self.freeze_gc = freeze_gc
        self.catch_up = bool(catch_up)
        self.catch_up_limit = math.inf if catch_up_limit is None else int(catch_up_limit)
        self.start_at = start_at
        self.tick = 0.0
        self.skipped = 0
        self.late_ticks = 0
        self._gc = False
        self._first = True

    def start(self) -> None:
        if self.freeze_gc:
            gc.collect()
            gc.freeze()
            self._gc = gc.isenabled()
            gc.disable()
        lead = self.lead if self.start_at is None else max(0.0, self.start_at - time.time())
        self.tick = time.monotonic() + lead
        self.skipped = self.late_ticks = 0
        self._first = True

    def wait(self, k: int) -> float:  # noqa: ARG002 - the tick advances once per call
        """Wait for the next tick; return how late it was reached (s)."""
        clock, period = time.monotonic, self.period
        if self._first:
            self._first = False
        else:
            self.tick += period
        behind = clock() - self.tick
        if behind > self.late and (not self.catch_up or behind > self.catch_up_limit * period):
            # overrun: skip the ticks already gone, count them
            lost = int(behind // period) + 1
            self.tick += lost * period
            self.skipped += lost
        tick, spin, sleep = self.tick, self.spin, time.sleep
        while True:
            remaining = tick - clock()
            if remaining <= spin:
                break
            sleep(remaining - spin)
        while clock() < tick:
            pass
        lateness = clock() - tick
        if lateness > self.late:
            self.late_ticks += 1
        return lateness

    def first_tick_unix(self) -> float:
        """The wall time (``time.time()``) of the first tick after :meth:`start`: the clock's t = 0."""
        return time.time() + (self.tick - time.monotonic())

    def deadline(self) -> float:
        """When this step's measurement must be in: just before the next tick.

        A clock catching up (ticks in the past) gives each measurement half a period from now
        instead, so that the steps gone are measured, not read stale, and still catch up at
        twice the pace or faster.
        """
        own = self.tick + self.period - self.margin
        if self.catch_up:
            return max(own, time.monotonic() + 0.5 * self.period)
        return own

    def next_tick(self) -> float:
        """When the coming :meth:`wait` returns (before overrun handling)."""
        return self.tick if self._first else self.tick + self.period

    def stop(self) -> None:
        if self.freeze_gc:
            if self._gc:
                gc.enable()
            gc.unfreeze()


# ---------------------------------------------------------------------------------------------
# the record
# ---------------------------------------------------------------------------------------------
@dataclass
class LoopTiming:
    """Real-time figures of a run (seconds; one entry per executed step)."""

    period: float
    lateness: np.ndarray
    late_daq: np.ndarray          # bool: the measurement was not complete by its deadline
    latency: np.ndarray           # trigger (SYNC) to complete measurement; nan where not measured
    skipped_ticks: int = 0
    late_threshold: float = 0.0

    @property
    def late_ticks(self) -> int:
        return int(np.count_nonzero(self.lateness > self.late_threshold))

    @property
    def missed(self) -> int:
        """Steps that missed their slot: a late tick, a late measurement, or a skipped tick."""
        return int(np.count_nonzero((self.lateness > self.late_threshold) | self.late_daq)) + self.skipped_ticks

    def summary(self) -> dict:
        """The figures as JSON-ready numbers (microseconds for times)."""
        lat = self.latency[np.isfinite(self.latency)] * 1e6
        late = self.lateness * 1e6

        def pct(a, q):
            return float(np.percentile(a, q)) if a.size else None

        steps = int(self.lateness.size)
        return {
            "steps": steps, "rate_hz": 1.0 / self.period if self.period else None,
            "late_ticks": self.late_ticks, "late_daq": int(np.count_nonzero(self.late_daq)),
            "skipped_ticks": int(self.skipped_ticks), "missed_cycles": self.missed,
            "missed_percent": 100.0 * self.missed / max(steps + self.skipped_ticks, 1),
            "latency_us": {"p50": pct(lat, 50), "p99": pct(lat, 99), "max": float(lat.max()) if lat.size else None},
            "lateness_us": {"p50": pct(late, 50), "p99": pct(late, 99), "max": float(late.max()) if late.size else None},
        }


@dataclass
class HybridResult:
    """What one run of a hybrid loop produced: the one record of every loop (arrays over what ran).

    As python-control's ``TimeResponseData`` serves all its simulators, this serves the lockstep
    and real-time loop (:func:`run_hybrid`), the link policies (:mod:`rths.sites.loop.link_sim`)
    and the multi-rate loop; the batched loop keeps one per run it keeps whole.  The tracking
    arrays (``xd``, ``xm``, ``fm``, ``u``, ``true_x``, ``true_f``) run at the actuator's period
    ``dt``, ``x_hybrid`` at the numerical step ``dt_step``; the two are the same in the plain loop.
    :meth:`to_dict` gives it as JSON.
    """

    dt: float
    xd: np.ndarray          # (N,) or (N, n_act) desired actuator displacement (trial)
    xm: np.ndarray          # measured actuator displacement at the start of each step
    fm: np.ndarray          # measured actuator force
    u: np.ndarray           # command the controller sent (ctrl)
    x_hybrid: np.ndarray    # (N, ndof) displacement of the numerical substructure's recorded DOFs
    true_x: np.ndarray | None   # noise-free actuator displacement where the site knows it
    true_f: np.ndarray | None
    void: bool = False
    void_reason: str | None = None
    wall_s: float = 0.0
    timing: LoopTiming | None = None
    meta: dict = field(default_factory=dict)
    #: the numerical step (s) when it is not the actuator period (link policies, multi-rate)
    dt_step: float | None = None
    #: the loop that ran: "hybrid", or a link policy ("realtime", "predicted", "continuous"), "multirate"
    policy: str = "hybrid"
    #: what the loop counted (late targets, holds, extrapolated ticks, ...), JSON-ready numbers
    counters: dict = field(default_factory=dict)
    #: what happened during the run (late-target events), as dicts
    events: list = field(default_factory=list)

    @property
    def steps(self) -> int:
        """Numerical steps recorded (``x_hybrid``)."""
        return len(self.x_hybrid)

    @property
    def ticks(self) -> int:
        """Actuator periods recorded (``xd``, ``xm``, ``fm``); ``steps`` in the plain loop."""
        return len(self.xd)

    @property
    def step_s(self) -> float:
        """The numerical step (s): ``dt_step``, else ``dt``."""
        return self.dt if self.dt_step is None else self.dt_step

    @property
    def t(self) -> np.ndarray:
        """Times of the tracking arrays (s)."""
        return np.arange(self.ticks) * self.dt

    @property
    def sim_s(self) -> float:
        """Simulated time the numerical substructure covered (s)."""
        return max(0, self.steps - 1) * self.step_s

    @property
    def lab_s(self) -> float:
        """Time the experimental site ran (s): actuator periods times the period."""
        return self.ticks * self.dt

    @property
    def slowdown(self) -> float:
        """Lab time over simulated time (1: real time; nan for a run of one step)."""
        return self.lab_s / self.sim_s if self.sim_s > 0 else math.nan

    def to_dict(self, arrays: bool = False) -> dict:
        """The run as JSON-ready values: its figures, counters and events, and with ``arrays``
        the recorded arrays as lists (non-finite numbers as None)."""
        out = {"policy": self.policy, "dt": self.dt, "dt_step": self.step_s, "steps": self.steps,
               "ticks": self.ticks, "void": bool(self.void), "void_reason": self.void_reason,
               "wall_s": self.wall_s, "sim_s": self.sim_s, "lab_s": self.lab_s, "slowdown": self.slowdown,
               "counters": self.counters, "events": self.events, "meta": self.meta,
               "timing": None if self.timing is None else self.timing.summary()}
        if arrays:
            for name in ("xd", "xm", "fm", "u", "x_hybrid", "true_x", "true_f"):
                out[name] = getattr(self, name)
        return _jsonable(out)

    @property
    def sensor_error(self) -> np.ndarray | None:
        """Measured minus true displacement (noise plus quantisation), where the truth is known."""
        return None if self.true_x is None else self.xm - self.true_x

    def criteria(self, x_reference: np.ndarray, sensor_error: np.ndarray | None = None) -> dict:
        """The benchmark's criteria of this run against the reference response, its peak force,
        and ``void`` (with ``void_reason``); None for every criterion of a void run.

        ``sensor_error`` (measured minus true displacement, or an ideal actuator's through the same
        measurement chain) gives ``J2_floor``; ``J2_true`` where the truth was recorded.
        """
        crit: dict = dict.fromkeys(CRITERIA)
        if not self.void:
            crit.update(evaluate(self.dt, self.xd, self.xm, self.x_hybrid, x_reference[: self.steps],
                                 sensor_error=sensor_error, true_x=self.true_x))
        peak_f = float(np.max(np.abs(self.true_f if self.true_f is not None else self.fm))) if self.steps else 0.0
        crit.update(peak_force_N=peak_f, void=self.void)
        if self.void:
            crit["void_reason"] = self.void_reason
        return crit


def _jsonable(value):
    """``value`` with numpy's scalars and arrays as Python numbers and lists, non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


#: the name the lockstep runner used; the record is the same
RTHSResult = HybridResult


# ---------------------------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------------------------
def run_hybrid(numerical: NumericalSubstructure, site: ExperimentalSite, clock: Lockstep | Periodic | None = None,
               *, limits: TargetLimits | None = None, progress: Callable[[int, int], None] | None = None,
               abort: threading.Event | None = None, steps: int | None = None,
               on_step: Callable | None = None) -> HybridResult:
    """Run a hybrid simulation of ``numerical`` against ``site`` paced by ``clock``.

    Parameters
    ----------
    numerical : NumericalSubstructure
        Reset here; its ``n_steps`` (or ``steps``, if fewer) steps are run.
    site : ExperimentalSite
        Reset here (with the clock's period: 0 for lockstep).
    clock : Lockstep or Periodic, optional
        Default :class:`Lockstep`.
    limits : TargetLimits, optional
        Every trial is checked before it is sent; default: finite and within
        :data:`UNSTABLE_DISPLACEMENT`.
    progress : callable, optional
        ``progress(k, n)`` about once per percent of the run.
    abort : threading.Event, optional
        Set from another thread to stop the run after the current step (``void_reason`` says so).
    steps : int, optional
        Run only the first ``steps`` steps.
    on_step : callable, optional
        ``on_step(k, trial, xm, fm, ctrl, response, truth)`` after each step, with the trial of
        step ``k``, the measurement at its end (the *daq* of step ``k``) and its truth (or None),
        the command and the numerical response at its start: a recorder's hook (it must not
        wait on I/O).

    Returns
    -------
    HybridResult
        ``void`` when the site voided the run (a device limit, a fault) or a target was rejected.
    """
    clock = Lockstep() if clock is None else clock
    limits = TargetLimits() if limits is None else limits
    n = numerical.n_steps if steps is None else min(int(steps), numerical.n_steps)
    if n < 1:
        raise ValueError(f"steps must be at least 1, got {n}")
    one = site.n_actuators == 1 and numerical.n_actuators == 1
    if site.n_actuators != numerical.n_actuators:
        raise ValueError(f"the numerical substructure has {numerical.n_actuators} actuator DOFs but the "
                         f"experimental site {site.n_actuators}")
    site.reset(clock.period)
    trial = numerical.reset()
    reason = limits.check(0, *trial, None)
    if reason is not None:
        raise ValueError(f"the first target is already out of bounds: {reason}")
    # the record first: touching a half-hour test's buffers takes tens of milliseconds, which a
    # lab whose clock starts at the first trial must not wait for
    rec = _Record(n, one, clock.period > 0, site.n_actuators, numerical.response)
    site.set_trial(0, *trial, aux=numerical.aux)
    t0 = time.perf_counter()
    clock.start()
    try:
        reason = _loop(numerical, site, clock, limits, trial, n, rec, progress, abort, one, on_step)
    finally:
        clock.stop()
    wall = time.perf_counter() - t0
    return rec.result(numerical.dt, reason, wall, clock)


def _loop(numerical, site, clock, limits, trial, n, rec, progress, abort, one, on_step) -> str | None:
    """The steps; returns why the run stopped early, or None."""
    zero = 0.0 if one else np.zeros(site.n_actuators)
    xm = fm = zero
    truth = (zero, zero)
    simple = limits.simple
    bound = limits.displacement
    nstep, set_trial, get_daq, wait, deadline = numerical.step, site.set_trial, site.get_daq, clock.wait, clock.deadline
    site_truth = site.truth
    add, add_timing = rec.add, rec.add_timing
    periodic = clock.period > 0
    report_every = max(1, n // 100)
    reason = None
    for k in range(n):
        response = numerical.response
        rejected = None
        nxt = None
        if k + 1 < n:
            try:
                nxt = nstep(k + 1, fm)
            except RthsError as exc:  # e.g. an OpenSees model that fails to converge: a clear stop
                nxt, rejected = trial, f"the numerical substructure failed at step {k + 1}: {exc}"
            else:
                if one and simple:
                    if not abs(nxt[0]) < bound:
                        rejected = f"target rejected at step {k + 1}: |x_d| = {abs(nxt[0]):.4g} m, limit {bound:.4g} m"
                else:
                    rejected = limits.check(k + 1, *nxt, trial[0])
            if rejected is None:
                set_trial(k + 1, *nxt, aux=numerical.aux)
        if periodic:
            lateness = wait(k)
            xm_next, fm_next = get_daq(k, deadline())
        else:
            lateness = 0.0
            xm_next, fm_next = get_daq(k, NO_DEADLINE)
        add(k, trial[0], xm, fm, site.command, response, truth)
        if periodic:
            add_timing(k, lateness, site)
        xm, fm = xm_next, fm_next
        truth = site_truth()
        if on_step is not None:
            on_step(k, trial, xm, fm, site.command, response, truth)
        if site.void:
            return site.void_reason
        if rejected is not None:
            return rejected
        if abort is not None and abort.is_set():
            return f"aborted at step {k}"
        if progress is not None and k % report_every == 0:
            progress(k, n)
        trial = nxt
    return reason


def _touched(shape, dtype=float, fill=0):
    """An array filled now, so its pages are resident before the test (no page faults during it)."""
    a = np.empty(shape, dtype=dtype)
    a.fill(fill)
    return a


class StepSeries:
    """One number per step in an array allocated (and touched) before the run.

    ``append`` writes into the next slot, so a loop creates no Python object per step and the
    memory stays flat for as long as the run's length was estimated right; a run that outgrows
    its estimate (a continuous test that slowed down) doubles the array once in a while.
    ``np.asarray(series)`` is the filled part.
    """

    def __init__(self, n: int, dtype=float) -> None:
        self._a = _touched(max(16, int(n)), dtype)
        self.n = 0

    def append(self, value) -> None:
        if self.n == self._a.size:
            self._a = np.concatenate([self._a, np.zeros_like(self._a)])
        self._a[self.n] = value
        self.n += 1

    def __len__(self) -> int:
        return self.n

    def __array__(self, dtype=None, copy=None):
        a = self._a[: self.n]
        return a if dtype is None else a.astype(dtype, copy=False)


class _Record:
    """The per-step record of a run, in arrays allocated (and touched) before the first step.

    A lab allocates its data buffers before the test: the run's memory is known at the start and
    stays flat however long it runs, and the loop creates no Python object per step (no list of
    boxed floats for the garbage collector to walk, which on a half-hour test paused the loop).
    """

    def __init__(self, n: int, one: bool, periodic: bool, n_act: int, response) -> None:
        self.one = one
        self.periodic = periodic
        act = (n,) if one else (n, n_act)

        def buf(shape, dtype=float):
            return _touched(shape, dtype, np.nan if dtype is float else 0)

        self.xd, self.xm, self.fm, self.u, self.tx, self.tf = (buf(act) for _ in range(6))
        self.xh = buf((n,) + np.shape(response))
        if periodic:
            self.lateness, self.latency, self.late_daq = buf(n), buf(n), buf(n, bool)
        self.has_truth = True
        self.k = 0   # steps recorded

    def add(self, k: int, xd, xm, fm, u, response, truth) -> None:
        self.xd[k] = xd; self.xm[k] = xm; self.fm[k] = fm; self.u[k] = u; self.xh[k] = response  # noqa: E702
        if truth is None:
            self.has_truth = False
        elif self.has_truth:
            self.tx[k] = truth[0]; self.tf[k] = truth[1]  # noqa: E702
        self.k = k + 1

    def add_timing(self, k: int, lateness: float, site) -> None:
        self.lateness[k] = lateness
        self.late_daq[k] = site.late
        self.latency[k] = site.latency

    def result(self, dt: float, reason: str | None, wall: float, clock) -> HybridResult:
        n = self.k
        timing = None
        if self.periodic:
            timing = LoopTiming(clock.period, self.lateness[:n], self.late_daq[:n],
                                self.latency[:n], clock.skipped, clock.late)
        truth = self.has_truth
        return HybridResult(dt=dt, xd=self.xd[:n], xm=self.xm[:n], fm=self.fm[:n],
                            u=self.u[:n], x_hybrid=self.xh[:n],
                            true_x=self.tx[:n] if truth else None,
                            true_f=self.tf[:n] if truth else None, void=reason is not None,
                            void_reason=reason, wall_s=wall, timing=timing)
