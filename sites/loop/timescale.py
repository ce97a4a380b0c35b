"""The numerics of the time-scale policies of a distributed test (no sockets, no clocks).

A hybrid test whose sites are far apart cannot close a stiff interface in real time over the
link directly (:mod:`rths.analysis.stability`).  Two policies change how time advances; this
module holds their pieces, each in the step interface and each driven by the caller's clock:

- :class:`JitterBuffer`: turns a random arrival delay into a fixed *playout* delay chosen from
  the link's statistics (p99 plus a margin); the latest value wins; late and dropped messages
  are counted.
- :class:`DelayEstimator`: the link's delay, estimated online from timestamped messages (a
  sliding window for the quantiles, exponential averages for the trend), and the playout it
  recommends.
- :class:`SmithPredictor`: a local model of the remote substructure predicts the force over the
  fixed delay and the delayed measurement corrects it (Smith 1957); the correction is aligned by
  step index, so the delay it bridges is known exactly at every step.
- :class:`ModelLab`: such a model, built from an identified transfer-system model and the
  experimental site's controller (OpenFresco's "simulated" experimental control).
- :class:`LateDataMonitor`: the experimental site's rule for late data: extrapolate for a
  bounded time, then hold, then abort; every transition is an event with its step and time.
- :class:`RealTimeTargets`: the experimental site's input stage for the real-time policies
  (``realtime``, ``predicted``): once per actuator period it takes the newest target released
  by the jitter buffer, or None, and returns the command, extrapolating a late target (Lagrange
  through the last targets) under the monitor's rule.
- :class:`ContinuousTimeAdvance`: distributed continuous testing (Mosqueda, Stojadinovic & Mahin
  2007): the actuator command comes in real time from the predictor-corrector, the simulation
  time advances only as targets arrive, slowing and holding when they are late, never jumping.

References
----------
.. [1] O. J. M. Smith, "Closer control of loops with dead time", Chem. Eng. Prog. 53(5),
   217-219, 1957.
.. [2] G. Mosqueda, B. Stojadinovic and S. A. Mahin, "Real-time error monitoring for hybrid
   simulation. Part II: structural response modification due to errors", J. Struct. Eng.
   133(8), 1109-1117, 2007; G. Mosqueda, B. Stojadinovic, J. Hanley, M. Sivaselvan and A.
   Reinhorn, "Hybrid seismic response simulation on a geographically distributed bridge model",
   J. Struct. Eng. 134(4), 535-543, 2008 (distributed continuous testing, event-driven
   predictor-corrector).
.. [3] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009.
.. [4] J. Kim, J. Park, D. Kim and others, on geographically distributed RTHS with delay
   compensation; C. Chen and J. M. Ricles, "Analysis of actuator delay compensation methods for
   real-time testing", Eng. Struct. 31(11), 2643-2655, 2009.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rths.controllers.delay import lagrange_extrapolation, positive_int
from rths.controllers.predictor_corrector import PredictorCorrector

__all__ = ["JitterBuffer", "DelayEstimator", "SmithPredictor", "ModelPlant", "ModelLab", "LateEvent", "LateDataMonitor",
           "MonitoredTargets", "RealTimeTargets", "ContinuousTimeAdvance", "ON_TIME", "EXTRAPOLATING", "HOLDING", "ABORTED"]

ON_TIME, EXTRAPOLATING, HOLDING, ABORTED = "on-time", "extrapolating", "holding", "aborted"


def _positive(value, field_name: str, allow_zero: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{field_name} must be a {'non-negative' if allow_zero else 'positive'} time in seconds, got {value!r}")
    return v


# ---------------------------------------------------------------------------------------------
# jitter buffer and delay estimate
# ---------------------------------------------------------------------------------------------
class JitterBuffer:
    """Releases each message at its send time plus a fixed playout delay.

    A message sent at ``sent_s`` is released at ``sent_s + playout_s`` (times in the receiver's
    clock: on one machine CLOCK_MONOTONIC is shared; between machines map the sender's clock
    first).  Arrival delays below the playout delay become exactly the playout delay; a message
    that arrives after its release time is *late* (counted; released at once if still the
    newest).  Of several messages due at once the newest wins and the older ones are dropped;
    a message older than the last released one, or a duplicate, is dropped on arrival.

    Parameters
    ----------
    playout_s : float
        The fixed delay (s).

    Attributes
    ----------
    received, released, late, dropped : int
        Counters since :meth:`reset`.
    """

    def __init__(self, playout_s: float) -> None:
        self.playout_s = _positive(playout_s, "playout_s", allow_zero=True)
        self.reset()

    @classmethod
    def from_link(cls, stats, margin_s: float = 0.002) -> JitterBuffer:
        """Playout = the link's one-way p99 plus ``margin_s`` (``stats``: a LinkStats of one-way delays)."""
        return cls(stats.p99_s + _positive(margin_s, "margin_s", allow_zero=True))

    def reset(self) -> None:
        self._heap: list = []  # (due, k, value)
        self._queued: set = set()
        self.last_released = -1
        self.received = self.released = self.late = self.dropped = 0

    def __len__(self) -> int:
        return len(self._queued)

    def push(self, k: int, value, sent_s: float, now_s: float) -> bool:
        """A message of step ``k`` sent at ``sent_s`` arrived at ``now_s``; False if dropped."""
        self.received += 1
        if k == self.last_released or k in self._queued:  # a duplicate
            self.dropped += 1
            return False
        due = sent_s + self.playout_s
        if now_s > due:
            self.late += 1
        if k < self.last_released:  # superseded by a newer one already released
            self.dropped += 1
            return False
        heapq.heappush(self._heap, (due, k, value))
        self._queued.add(k)
        return True

    def pop(self, now_s: float):
        """The newest message due by ``now_s`` as ``(k, value)``, or None; older due ones are dropped."""
        best = None
        heap = self._heap
        while heap and heap[0][0] <= now_s:
            _, k, value = heapq.heappop(heap)
            self._queued.discard(k)
            if k <= self.last_released:
                self.dropped += 1
                continue
            if best is not None:
                self.dropped += 1
                if k < best[0]:
                    continue
            best = (k, value)
        if best is None:
            return None
        self.last_released = best[0]
        self.released += 1
        return best


class DelayEstimator:
    """The link delay, estimated online from ``arrival - send`` samples.

    Parameters
    ----------
    window : int
        Samples kept for the quantiles (default 2000).
    memory : int
        Time constant, in samples, of the exponential mean and variance (default 200).
    """

    def __init__(self, window: int = 2000, memory: int = 200) -> None:
        self.window = positive_int(window, "window", minimum=10)
        self.lam = 1.0 - 1.0 / positive_int(memory, "memory")
        self.reset()

    def reset(self) -> None:
        self._samples: deque = deque(maxlen=self.window)
        self.n = 0
        self.mean_s = math.nan
        self._var = 0.0

    def add(self, delay_s: float) -> None:
        d = float(delay_s)
        self._samples.append(d)
        self.n += 1
        if self.n == 1:
            self.mean_s = d
            return
        diff = d - self.mean_s
        self.mean_s += (1.0 - self.lam) * diff
        self._var = self.lam * (self._var + (1.0 - self.lam) * diff * diff)

    @property
    def jitter_s(self) -> float:
        """Exponentially weighted standard deviation (s)."""
        return math.sqrt(self._var)

    def quantile_s(self, q: float) -> float:
        if not self._samples:
            return math.nan
        return float(np.quantile(np.fromiter(self._samples, float), q))

    @property
    def p99_s(self) -> float:
        return self.quantile_s(0.99)

    def playout_s(self, margin_s: float = 0.002) -> float:
        """The playout delay this estimate recommends: p99 of the window plus ``margin_s``."""
        return self.p99_s + margin_s


# ---------------------------------------------------------------------------------------------
# the Smith predictor and its model of the remote site
# ---------------------------------------------------------------------------------------------
class ModelPlant:
    """An identified transfer-system model as a plant in the step interface: ``x, f = step(u)``.

    The rational part discretised with a zero-order hold (``scipy.signal.cont2discrete``), the
    force from the state through the specimen impedance (``IdentifiedModel.state_space(
    with_force=True)``), the model's pure delay as whole periods on the command.
    """

    def __init__(self, model, dt: float) -> None:
        from scipy import signal

        a, b, c, d = model.state_space(with_force=True)
        ad, bd, cd, _, _ = signal.cont2discrete((a, b, c, d), float(dt), method="zoh")
        self.A, self.B, self.C = ad, bd[:, 0], cd
        self.lag = int(round(model.delay_s / dt))
        self.dt = float(dt)
        self.reset()

    def reset(self) -> None:
        self._z = np.zeros(self.A.shape[0])
        self._u = deque([0.0] * self.lag)

    def step(self, u: float) -> tuple[float, float]:
        self._u.append(float(u))
        self._z = self.A @ self._z + self.B * self._u.popleft()
        x, f = self.C @ self._z
        return float(x), float(f)


class ModelLab:
    """A simulated experimental site: the site's controller on an identified plant model.

    ``f_hat = step(x_d)`` advances the controller and the discretised model one period and
    returns the predicted measured force at its end (the lockstep convention: the controller sees
    the model's measurement of the previous period), as the real site would return it.

    Parameters
    ----------
    controller : Controller
        A copy of the experimental site's outer-loop controller (its own state).
    model : rths.identification.siso.IdentifiedModel
        With the specimen impedance (force output); its pure delay becomes whole periods.
    dt : float
        Actuator period (s).
    """

    def __init__(self, controller, model, dt: float) -> None:
        self.controller = controller
        self.plant = ModelPlant(model, dt)
        self.dt = float(dt)
        self.reset()

    def reset(self) -> None:
        self.controller.reset()
        self.plant.reset()
        self.xm = self.fm = 0.0

    def step(self, xd: float) -> float:
        u = self.controller.step(xd, self.xm, self.fm)
        self.xm, self.fm = self.plant.step(u)
        return self.fm


class SmithPredictor:
    """The force for the numerical site: the model's prediction, corrected by the delayed mismatch.

    Each step ``k`` the numerical site feeds the target to the local model (:meth:`predict`), and
    the force it integrates with is ``f_hat_k + (f_j - f_hat_j)`` with ``j`` the newest step whose
    measurement ``f_j`` has come back (Smith 1957, with the delay line replaced by the step
    index, so that a delay that varies is corrected exactly).  With an exact model the
    correction vanishes and the loop behaves as if the link had no delay; its robustness to model
    error is :func:`rths.analysis.stability.smith_loop`.

    Parameters
    ----------
    model : object
        ``reset()``, ``step(x_d) -> f_hat`` (e.g. :class:`ModelLab`).
    horizon : int
        Predictions kept (steps); a measurement older than that is ignored (default 65536).
    """

    def __init__(self, model, horizon: int = 65536) -> None:
        self.model = model
        self.horizon = positive_int(horizon, "horizon")
        self.reset()

    def reset(self) -> None:
        self.model.reset()
        self._pred: dict[int, float] = {}
        self._k = -1
        self._f_hat = 0.0
        self.correction = 0.0
        self.newest_measured = -1
        self._se = self._sf = 0.0
        self._n = 0

    def predict(self, k: int, xd) -> float:
        """Feed target ``k`` to the model; return the predicted force at the end of step ``k``."""
        f = float(self.model.step(xd))
        self._pred[k] = f
        self._k, self._f_hat = k, f
        old = k - self.horizon
        if old in self._pred:
            del self._pred[old]
        return f

    def measured(self, j: int, f, judge: bool = True) -> bool:
        """The measured force of step ``j`` arrived; False if it is older than the newest one used.

        ``judge=False``: the lab ran step ``j`` on a target other than the model's (it held or
        extrapolated a late one), so the mismatch corrects the force but does not count in
        :attr:`model_error`, which judges the model, not the link.
        """
        if j <= self.newest_measured or j not in self._pred:
            return False
        e = float(f) - self._pred[j]
        self.correction = e
        self.newest_measured = j
        if judge:
            self._se += e * e
            self._sf += float(f) ** 2
            self._n += 1
        for i in [i for i in self._pred if i < j]:
            del self._pred[i]
        return True

    @property
    def force(self) -> float:
        """``f_hat_k + (f_j - f_hat_j)``: the force to integrate with after :meth:`predict` of step k."""
        return self._f_hat + self.correction

    @property
    def bridged_steps(self) -> int:
        """``k - j``: how many steps the model is predicting across right now."""
        return self._k - self.newest_measured

    @property
    def model_error(self) -> float:
        """RMS of ``f_j - f_hat_j`` over RMS of ``f_j`` (0: a perfect model), over the steps the
        lab ran on the model's own target (see :meth:`measured`)."""
        return math.sqrt(self._se / self._sf) if self._sf > 0 else math.nan


# ---------------------------------------------------------------------------------------------
# late data at the experimental site
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LateEvent:
    """A transition of the late-data state machine (for the MCAP events and the summary)."""

    step: int
    time_s: float
    previous: str
    state: str
    late_s: float

    def as_dict(self) -> dict:
        return {"step": self.step, "time_s": self.time_s, "from": self.previous, "to": self.state,
                "late_ms": self.late_s * 1e3}


class LateDataMonitor:
    """Late data at the experimental site: extrapolate for a bounded time, then hold, then abort.

    Call :meth:`update` once per period with how late the newest data is (``late_s``: 0 when the
    data due now is there; for a target stream, the steps between the one due and the newest
    received, times the step).  Up to ``extrapolate_s`` the state is EXTRAPOLATING, up to
    ``extrapolate_s + hold_s`` HOLDING, beyond that ABORTED (final); on time again, ON_TIME.
    Every transition is recorded as a :class:`LateEvent` and passed to ``on_event``.

    Parameters
    ----------
    extrapolate_s, hold_s : float
        The bounds (s); ``hold_s = inf`` never aborts.
    on_event : callable, optional
        ``on_event(event)`` at every transition (e.g. write it to the MCAP events channel).
    """

    def __init__(self, extrapolate_s: float, hold_s: float, on_event: Callable | None = None) -> None:
        self.extrapolate_s = _positive(extrapolate_s, "extrapolate_s", allow_zero=True)
        self.hold_s = float(hold_s)
        if not self.hold_s >= 0:
            raise ValueError(f"hold_s must be a non-negative time in seconds (inf: never abort), got {hold_s!r}")
        self.on_event = on_event
        self.reset()

    #: transitions kept in :attr:`events` (all of them go to ``on_event``, i.e. the MCAP events
    #: channel); a long test on a noisy link has tens of thousands, and memory must stay flat
    KEEP_EVENTS = 1000

    def reset(self) -> None:
        self.state = ON_TIME
        self.events: list[LateEvent] = []   # the first KEEP_EVENTS transitions
        self.n_events = 0
        self.late_episodes = 0
        self.periods = {ON_TIME: 0, EXTRAPOLATING: 0, HOLDING: 0, ABORTED: 0}
        self.worst_late_s = 0.0

    @property
    def aborted(self) -> bool:
        return self.state == ABORTED

    def update(self, step: int, now_s: float, late_s: float) -> str:
        """The newest data is ``late_s`` late at ``now_s`` (step ``step``); return the state."""
        if self.state != ABORTED:
            late = max(0.0, float(late_s))
            self.worst_late_s = max(self.worst_late_s, late)
            new = (ON_TIME if late == 0.0 else EXTRAPOLATING if late <= self.extrapolate_s else
                   HOLDING if late <= self.extrapolate_s + self.hold_s else ABORTED)
            if new != self.state:
                ev = LateEvent(int(step), float(now_s), self.state, new, late)
                self.n_events += 1
                self.late_episodes += self.state == ON_TIME
                if len(self.events) < self.KEEP_EVENTS:
                    self.events.append(ev)
                if self.on_event is not None:
                    self.on_event(ev)
                self.state = new
        self.periods[self.state] += 1
        return self.state

    def summary(self) -> dict:
        """Counts for the test summary."""
        return {"state": self.state, "late_episodes": self.late_episodes,
                "worst_late_ms": self.worst_late_s * 1e3, "events": self.n_events,
                "periods": dict(self.periods)}


class MonitoredTargets:
    """A target stream whose late-data state is its :class:`LateDataMonitor`'s (``self.monitor``)."""

    monitor: LateDataMonitor

    @property
    def aborted(self) -> bool:
        return self.monitor.aborted

    @property
    def state(self) -> str:
        return self.monitor.state


class RealTimeTargets(MonitoredTargets):
    """The experimental site's target stream in a real-time policy, one call per period.

    ``step(new)`` takes the target the link delivered for this period, ``(k, x_d)`` or
    ``(k, x_d, v_d, a_d)`` (or None), and returns the command for step ``self.k`` (which
    advances by one per call).  On time, the target itself; late, an extrapolation to the current
    step, but never further than ``extrapolate_s`` past the newest target: beyond that the command
    holds there; beyond ``extrapolate_s + hold_s`` the monitor aborts.  The latest value wins: a
    late target is still taken (:meth:`fill`: it shortens the extrapolation), an older one is
    ignored.

    The extrapolation is the Taylor expansion of the newest target when it carries its
    integrator's rates (``x + v tau + a tau^2 / 2``, with the command's own rates
    :attr:`velocity` and :attr:`acceleration` consistent with it), else the Lagrange
    extrapolation of the last ``order + 1`` consecutive targets (Horiuchi et al. 1999's
    predictor).  The Taylor form needs no run of consecutive targets, so a stream where every
    target comes a step late is followed to third order, not held.

    After a hold (not after extrapolating, whose error is third order) the newest target may be
    millimetres from the held command: the command then carries on from the hold, position and
    velocity, and the difference (:attr:`offset`) is taken out, critically damped, at a bounded
    rate.

    Parameters
    ----------
    period_s : float
        Actuator period = numerical step (s).
    extrapolate_s, hold_s : float
        The late-data bounds (:class:`LateDataMonitor`).
    order : int
        Lagrange extrapolation order for targets without rates (default 2).
    on_event : callable, optional
        Passed to the monitor.
    rejoin_s, rejoin_mps : float
        Time constant and largest rate at which the offset after a hold is taken out.
    """

    def __init__(self, period_s: float, extrapolate_s: float = 0.01, hold_s: float = 0.1, order: int = 2,
                 on_event: Callable | None = None, *, rejoin_s: float = 0.02, rejoin_mps: float = 0.05) -> None:
        self.period_s = _positive(period_s, "period_s")
        self.order = positive_int(order, "order", minimum=0)
        self.monitor = LateDataMonitor(extrapolate_s, hold_s, on_event)
        self._b_max = self.monitor.extrapolate_s / self.period_s
        self._w = 1.0 / _positive(rejoin_s, "rejoin_s")
        self._decay = math.exp(-self.period_s * self._w)
        self._max_rate = _positive(rejoin_mps, "rejoin_mps")
        self.reset()

    def reset(self, x0: float = 0.0) -> None:
        """At rest at ``x0``, step 0 (the next call is step 1)."""
        self.monitor.reset()
        self._hist: deque = deque([(j, float(x0)) for j in range(-self.order, 1)], maxlen=self.order + 1)
        #: the newest target's rates (v_d, a_d), when it came with them
        self._rates: tuple[float, float] | None = (0.0, 0.0)
        self.k = 0
        self.command = float(x0)
        #: the command's velocity and acceleration (m/s, m/s^2) when they are known: the target's
        #: own, or those of its Taylor extrapolation (0 while holding); None after a Lagrange one
        self.velocity: float | None = 0.0
        self.acceleration: float | None = 0.0
        self.extrapolated = 0
        self.held = 0
        #: what the command still differs from the targets by, after a hold (m), and the rate of
        #: that difference (m/s): the command rejoins the targets, never jumps
        self.offset = 0.0
        self.offset_rate = 0.0
        self._holding = False
        self._newest_stepped = 0   # the newest target when the last step ran
        self._command_before = self.command

    def step(self, new=None) -> float:
        """One period with the released target ``(k, x_d[, v_d, a_d])`` or None; return the command."""
        self.k += 1
        # the newest target of the last step (late ones may have been filled in since)
        previous, newest_before = self.command, self._newest_stepped
        if new is not None:
            self.fill(*new)
        newest, value = self._hist[-1]
        late = max(0, self.k - newest)
        state = self.monitor.update(self.k, self.k * self.period_s, late * self.period_s)
        raw = previous - self.offset   # holding: where the last command was headed
        self.velocity = self.acceleration = 0.0
        if late == 0:
            raw = value
            self.velocity, self.acceleration = self._rates if self._rates is not None else (None, None)
        elif state != ABORTED and (self._rates is not None or self._consecutive()):
            raw = self._extrapolate(value, min(float(late), self._b_max), holding=state == HOLDING)
            if state == EXTRAPOLATING:
                self.extrapolated += 1
            else:
                self.held += 1
        else:
            self.held += 1
        if self._holding and newest != newest_before:
            # new targets after a hold: the command carries on from the hold, position and
            # velocity, and the difference is taken out at a bounded rate
            self.offset = 2.0 * previous - self._command_before - raw
            v_hold = (previous - self._command_before) / self.period_s
            self.offset_rate = v_hold - self.velocity if self.velocity is not None else 0.0
            a_offset = 0.0   # this period carries on from the hold; the rejoin starts with the next
        else:
            a_offset = self._take_out_offset()
        self._holding = late > 0 and state != EXTRAPOLATING
        self._newest_stepped = newest
        self.command = raw + self.offset
        if self.velocity is not None and self.acceleration is not None:
            self.velocity += self.offset_rate
            self.acceleration += a_offset
        self._command_before = previous
        return self.command

    def _extrapolate(self, value: float, b: float, holding: bool) -> float:
        """The newest target carried ``b`` periods ahead (sets the command's rates)."""
        if self._rates is None:
            coeffs = lagrange_extrapolation(self.order, b)
            self.velocity = self.acceleration = None
            return sum(c * v for c, (_, v) in zip(coeffs, reversed(self._hist)))
        v, a = self._rates
        tau = b * self.period_s
        if not holding:   # holding at the bound's value: at rest
            self.velocity, self.acceleration = v + a * tau, a
        return value + v * tau + 0.5 * a * tau * tau

    def _take_out_offset(self) -> float:
        """Take :attr:`offset` out as a critically damped motion of time constant ``rejoin_s``,
        its rate at most ``rejoin_mps``; returns the offset's acceleration this period.

        After a hold of tens of milliseconds the newest target may be millimetres away from the
        held command, and moving at another velocity; taking either in one period would ask the
        actuator for metres per second (and a model-based feedforward, which differentiates the
        command, for far more).  Starting from the hold's own position and velocity, the
        command's velocity stays continuous: this is the ramp a lab's controller makes after a
        hold.
        """
        e0, v0 = self.offset, self.offset_rate
        if e0 == 0.0 and v0 == 0.0:
            return 0.0
        h, w = self.period_s, self._w
        c = v0 + w * e0
        e1 = (e0 + c * h) * self._decay
        v1 = (v0 - w * c * h) * self._decay
        if abs(v1) > self._max_rate:
            v1 = math.copysign(self._max_rate, v1)
            e1 = e0 + 0.5 * (v0 + v1) * h
        if abs(e1) < 1e-9 and abs(v1) < 1e-6:   # 1 nm: below the PDO resolution
            e1, v1 = 0.0, 0.0
        self.offset, self.offset_rate = e1, v1
        return (v1 - v0) / h

    def fill(self, k: int, xd: float, vd: float | None = None, ad: float | None = None) -> None:
        """Take target ``k``: a late one fills its gap in the history (never a command itself,
        but the node the steps after it are extrapolated from); one older than the history is
        ignored."""
        idx = [j for j, _ in self._hist]
        if k in idx or k < idx[0]:
            return
        if k > idx[-1]:
            self._rates = None if vd is None or ad is None else (float(vd), float(ad))
        self._hist.append((int(k), float(xd)))
        ordered = sorted(self._hist)
        self._hist.clear()
        self._hist.extend(ordered)

    def _consecutive(self) -> bool:
        idx = [j for j, _ in self._hist]
        return all(b - a == 1 for a, b in zip(idx, idx[1:]))


# ---------------------------------------------------------------------------------------------
# distributed continuous testing
# ---------------------------------------------------------------------------------------------
@dataclass
class ContinuousTimeAdvance:
    """Continuous testing's clock at the experimental site (Mosqueda et al. 2007, 2008).

    The actuator command is generated every period by the predictor-corrector from the targets
    as they arrive; the simulation time is the generator's (it advances only while the next
    target is known or being extrapolated within the bound, and stops while the generator holds);
    a hold longer than ``max_hold_s`` aborts (the link is gone, not slow).  ``step(new)`` once
    per period; ``target_reached`` tells when to report the measurement of a step.

    Parameters
    ----------
    ratio : int
        Actuator periods per numerical step.
    dt : float
        Actuator period (s).
    order, extrapolation_limit :
        Of the predictor-corrector.
    max_hold_s : float
        Longest hold before the test aborts (default 10 s).
    step_s : float, optional
        Numerical step (s) when the actuator does not run in real time (``ratio`` periods of
        ``dt`` per step are then a planned slowdown ``ratio dt / step_s``); default ``ratio dt``.
    on_event : callable, optional
        Receives the hold/resume/abort :class:`LateEvent` transitions.
    """

    ratio: int
    dt: float
    order: int = 2
    extrapolation_limit: float = 0.6
    max_hold_s: float = 10.0
    step_s: float | None = None
    on_event: Callable | None = None
    generator: PredictorCorrector = field(init=False)
    monitor: LateDataMonitor = field(init=False)

    def __post_init__(self) -> None:
        self.dt = _positive(self.dt, "dt")
        self.step_s = self.ratio * self.dt if self.step_s is None else _positive(self.step_s, "step_s")
        self.generator = PredictorCorrector(self.ratio, self.order, self.extrapolation_limit, dt=self.dt)
        # extrapolating within the bound is the generator's normal work here: only holds are late
        self.monitor = LateDataMonitor(0.0, self.max_hold_s, self.on_event)
        self.reset()

    def reset(self, x0=0.0) -> None:
        self.generator.reset(x0)
        self.monitor.reset()
        self.ticks = 0
        self._hold_ticks = 0

    @property
    def target_reached(self) -> bool:
        return self.generator.target_reached

    @property
    def sim_time_s(self) -> float:
        return self.generator.sim_time_steps * self.step_s

    @property
    def wall_time_s(self) -> float:
        return self.ticks * self.dt

    @property
    def slowdown(self) -> float:
        """Wall time over simulation time so far (1: real time)."""
        return self.wall_time_s / self.sim_time_s if self.sim_time_s > 0 else math.nan

    @property
    def aborted(self) -> bool:
        return self.monitor.aborted

    def step(self, new_target=None):
        """One actuator period with the target that arrived (or None); return the command."""
        self.ticks += 1
        g = self.generator
        cmd = g.step(new_target)
        self._hold_ticks = self._hold_ticks + 1 if g.mode == "hold" else 0
        self.monitor.update(g.step_index, self.wall_time_s, self._hold_ticks * self.dt)
        return cmd
