"""``ActorSite``: the experimental site serving a ``LocalSite`` to a numerical site over zenoh.

OpenFresco's *actor experimental site* (Schellenberg, Mahin & Fenves 2009): it receives the
trials the numerical site's :class:`~rths.sites.distributed.shadow.ShadowSite` publishes, executes them on a
:class:`~rths.sites.loop.local.LocalSite` (a controller and a setup: emulated, or CAN nodes) and
publishes each step's measurement.  How time advances is the test's policy (:class:`Policy`):

- *lockstep*: every step waits for its trial (blocking, on a queue fed by a zenoh callback);
  deterministic, so the criteria equal those of the same test run in one process.
- *realtime*: the experimental site holds the clock (a fixed rate from a steady clock, as the
  lab's controller does) and spins; it polls a FIFO handler (no callback into a spinning
  process).  A trial that has not arrived shortly before its tick is extrapolated from the newest
  one with its own velocity and acceleration (Taylor, :class:`rths.sites.loop.timescale.
  RealTimeTargets`), then held, then the test aborts; each transition is an event, and a late
  trial is never run itself, only extrapolated from.
- *predicted*: as realtime, behind a jitter buffer that releases each trial a fixed playout delay
  after it was sent (:class:`rths.sites.loop.timescale.JitterBuffer`); the numerical site bridges that
  delay with a Smith predictor (:mod:`rths.sites.distributed.numerical`).
- *continuous* (and multi-rate): distributed continuous testing (Mosqueda, Stojadinovic & Mahin
  2007): every actuator period the predictor-corrector (:class:`rths.sites.loop.timescale.
  ContinuousTimeAdvance`) makes the command from the targets as they arrive; when a target is
  reached its measurement goes to the numerical site; the simulation time advances only as
  targets arrive, the actuator never waits and never jumps.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from rths.bus.messages import EVENT, STATUS, Control, Decoder, Trial, encode_control, encode_daq
from rths.bus.sequence import SequenceChecker
from rths.bus.zenoh import Inbox, LivelinessWatch, key, lab_stream
from rths.errors import LinkSilentError, RthsError
from rths.seams import SupervisedSite
from rths.sites.loop.hybrid import Lockstep, LoopTiming, Periodic, StepSeries
from rths.sites.loop.multirate import MultiRate

__all__ = ["ActorSite", "ServeReport", "Policy"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Policy:
    """How the experimental site advances time (the coordinator's ``start`` carries it)."""

    name: str = "lockstep"          # lockstep | realtime | predicted | continuous
    pace: int = 1                   # continuous: actuator periods per numerical step
    playout_s: float = 0.0          # predicted: the jitter buffer's fixed delay
    extrapolate_s: float = 0.01     # realtime/predicted: late targets extrapolated this long
    hold_s: float = 0.1             # ... then held this long, then abort
    extrapolation_limit: float = 0.6
    max_hold_s: float = 10.0
    step_s: float = 0.0             # continuous: the numerical step (s), for the slowdown
    t0: float = 0.0                 # predicted: wall-clock time of the numerical site's first tick

    @classmethod
    def from_dict(cls, body: dict) -> Policy:
        known = cls.__dataclass_fields__
        return cls(**{k: v for k, v in body.items() if k in known})


@dataclass
class ServeReport:
    """What the experimental site did in one test."""

    steps: int = 0
    state: str = "completed"           # completed | void | aborted
    reason: str | None = None
    policy: str = "lockstep"
    predicted_steps: int = 0            # steps run on an extrapolated or held target
    lost_steps: int = 0                 # predicted: steps the lab's clock skipped (no measurement)
    held_steps: int = 0
    late_targets: int = 0               # trials that arrived after their step ran (dropped)
    rejected_messages: int = 0
    timing: dict | None = None          # the real-time loop's figures (rths.sites.loop.hybrid.LoopTiming)
    link_latency_us: dict | None = None  # daq(k-1) published -> trial(k+1) received (predicted: see below)
    link_latency_kind: str = "round trip"  # predicted: "one way" (trial received - its scheduled send)
    late_data: dict | None = None       # the late-data monitor's summary (realtime, predicted)
    events: list = field(default_factory=list)   # the first MAX_EVENTS late-data transitions
    events_total: int = 0                          # all of them (every one is in the MCAP events)
    slowdown: float | None = None       # continuous: wall time over simulated time
    clock_t0_unix: float | None = None  # real time: the wall time the lab's clock started (its t = 0)
    realtime: dict | None = None        # what the loop thread's scheduling got (rths.sites.loop.scheduling.Grant)
    tracking: dict | None = None        # multi-rate: the tracking criteria at the actuator's rate
    xd: StepSeries | list = field(default_factory=list, repr=False)   # the targets executed (received or predicted)

    #: late-data transitions kept in :attr:`events` (a half-hour test on a noisy link has tens of thousands)
    MAX_EVENTS = 1000

    def summary(self) -> dict:
        """Everything but the executed trials, JSON-ready."""
        return {k: v for k, v in self.__dict__.items() if k != "xd"}


class ActorSite:
    """Serve ``local`` (a :class:`~rths.sites.loop.local.LocalSite`) to a numerical site.

    Parameters
    ----------
    session : zenoh.Session
    test_id : str
    local : rths.seams.SupervisedSite
        The lab's site behind its interlocks (a SafetySupervisor around a LocalSite).
    watch : LivelinessWatch
        Liveliness of the other sites.
    dt : float
        The lab's period (s), for the record's times.
    realtime : bool
        The clock :meth:`serve` will run (it decides how trials are received, so it is known
        before the numerical site starts publishing).
    link_timeout : float
        Seconds without a trial (lockstep) before the link counts as silent.
    recorder : rths.sites.recording.recorder.Recorder, optional
        Where the site records trial, command, daq, timing and events (never waited on).
    site : str
        This site's id: ``experimental``, or ``experimental.<lab>`` in a test with several labs.
    peers : tuple of str
        The sites whose departure stops this one: the numerical site, and in a test with several
        labs every other lab (a fault at any site puts every site's actuators in HOLD).
    """

    def __init__(self, session: zenoh.Session, test_id: str, local: SupervisedSite, *, watch: LivelinessWatch,
                 dt: float, realtime: bool, link_timeout: float = 5.0, recorder=None, site: str = "experimental",
                 peers: tuple = ("numerical",)) -> None:
        self.session = session
        self.dt = float(dt)
        self.test_id = test_id
        self.local = local
        self.watch = watch
        self.link_timeout = float(link_timeout)
        self.recorder = recorder
        self.site = site
        self.peers = tuple(peers)
        self._pub = session.declare_publisher(key(test_id, site, "daq"),
                                              congestion_control=zenoh.CongestionControl.BLOCK,
                                              priority=zenoh.Priority.REAL_TIME, express=True)
        self._status = session.declare_publisher(key(test_id, site, "status"))
        self._events = session.declare_publisher(key(test_id, site, "event"))
        # real time never waits for the link: poll a FIFO; lockstep waits: in the FIFO's recv() on
        # the loop thread, which zenoh's receiving thread wakes directly
        self.realtime = bool(realtime)
        self._inbox = Inbox(session, key(test_id, "numerical", lab_stream("trial", site)), poll=self.realtime,
                            recv=not self.realtime)
        self._commands = Inbox(session, key(test_id, "coordinator", "command"), poll=True)
        self._decode = Decoder("numerical")
        self.stop_reason: str | None = None
        from rths.sites.lab.safety import RecorderWatch

        self._recorder_watch = RecorderWatch(recorder) if recorder is not None else None
        self._internals = local.controller.internals

    def close(self) -> None:
        for item in (self._inbox, self._commands):
            item.close()
        for pub in (self._pub, self._status, self._events):
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass

    # ------------------------------------------------------------------ serving
    def serve(self, n_steps: int, clock: Lockstep | Periodic | None = None, policy: Policy | None = None) -> ServeReport:
        """Run ``n_steps`` numerical steps for the numerical site; return what happened."""
        clock = Lockstep() if clock is None else clock
        policy = policy or Policy("realtime" if clock.period > 0 else "lockstep")
        if (clock.period > 0) != self.realtime:
            raise ValueError(f"this site was opened for {'real time' if self.realtime else 'lockstep'}; "
                             f"serve() got a {type(clock).__name__} clock")
        self._rep = ServeReport(policy=policy.name, xd=StepSeries(n_steps),
                                link_latency_kind="one way" if policy.name == "predicted" else "round trip")
        self._trials: dict[int, Trial] = {}
        self._seq_check = SequenceChecker(bits=32)
        self._last_seq: int | None = None
        self._seq = 0
        self._daq_sent_ns: dict[int, int] = {}
        self._schedule = (0.0, 1.0)   # predicted: (wall time the schedule sends trial 0, period)
        self._lat = StepSeries(n_steps)   # link round trips (s)
        self._stale: list[tuple[int, float, float, float]] = []   # (k, x_d, v_d, a_d)
        multirate = isinstance(self.local, MultiRate)
        if multirate and policy.name not in ("realtime", "lockstep"):
            raise ValueError(f"policy {policy.name!r} drives the lab's loop itself; the site was built multi-rate")
        serve = {"lockstep": self._serve_lockstep, "realtime": self._serve_multirate if multirate else self._serve_realtime,
                 "predicted": self._serve_realtime, "continuous": self._serve_continuous}[policy.name]
        rep = self._rep
        try:
            if multirate:   # real time: the lab's clock, and the trials as they arrive, every actuator period
                realtime = clock.period > 0
                self.local.attach(clock if realtime else None, source=self._hand_trials if realtime else None)
                self.local.prepare(n_steps)
            self.local.reset(clock.period)
            serve(n_steps, clock, policy)
            if multirate and rep.state == "completed":
                rep.tracking = self.local.tracking_criteria()
        except LinkSilentError as exc:
            rep.state, rep.reason = "aborted", str(exc)
        except (RthsError, TimeoutError) as exc:   # a CAN cycle that never completed, a protocol fault
            rep.state, rep.reason = "aborted", f"experimental site at step {rep.steps}: {exc}"
        finally:
            clock.stop()
        rep.rejected_messages = self._decode.total_rejected
        if len(self._lat):
            a = np.asarray(self._lat) * 1e6
            rep.link_latency_us = {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
                                   "max": float(a.max())}
        return rep

    def _serve_lockstep(self, n_steps: int, clock, policy: Policy) -> None:  # noqa: ARG002 - the interface's signature
        rep, local = self._rep, self.local
        one = local.n_actuators == 1
        # a multi-rate site interpolates between targets k and k + 1: it needs both before step k
        ahead = 1 if isinstance(local, MultiRate) else 0
        given: dict[int, Trial] = {}
        for k in range(n_steps):
            for i in range(k, min(k + ahead, n_steps - 1) + 1):
                if i in given:
                    continue
                self._drain(i)
                trial = self._trials.pop(i, None) or self._wait_trial(i, self.link_timeout * (4 if i == 0 else 1))
                if trial is None:
                    rep.state, rep.reason = "aborted", self.stop_reason
                    return
                xd_i, vd_i, ad_i = _values(trial, one)
                local.set_trial(i, xd_i, vd_i, ad_i, np.array(trial.aux) if trial.aux else None)
                given[i] = trial
            xd, vd, ad = _values(given.pop(k), one)
            rep.xd.append(xd)
            xm, fm = local.get_daq(k)
            if self._publish(k, xd, vd, ad, xm, fm, False, 0.0, realtime=False):
                return

    def _serve_realtime(self, n_steps: int, clock: Periodic, policy: Policy) -> None:
        """The lab's clock; late targets extrapolated, then held, then abort (predicted: behind
        a jitter buffer)."""
        from rths.sites.loop.timescale import JitterBuffer, RealTimeTargets

        rep, local = self._rep, self.local
        one = local.n_actuators == 1
        if not one:
            raise ValueError("the real-time policies drive one actuator (use lockstep for several)")
        targets = RealTimeTargets(clock.period, policy.extrapolate_s, policy.hold_s, order=2, on_event=self._late_event)
        # allocated before the first trial: the clock starts with it
        lateness, late_daq, can_latency = StepSeries(n_steps), StepSeries(n_steps, bool), StepSeries(n_steps)
        buffer = JitterBuffer(policy.playout_s) if policy.name == "predicted" else None
        first = self._wait_trial(0, self.link_timeout * 4)   # the first trial starts the clock
        if first is None:
            rep.state, rep.reason = "aborted", self.stop_reason
            return
        targets.reset(first.xd[0])
        if buffer is not None:
            # the lab runs trial k a playout delay after the numerical site sent it; the numerical
            # loop sends trial k just after its tick k - 2 (rths.sites.loop.hybrid), and both clocks
            # start at the time the coordinator gave (policy.t0)
            clock.start_at = policy.t0 + policy.playout_s - 2 * clock.period
            self._schedule = (policy.t0 - 2 * clock.period, clock.period)
            for k_early in sorted(self._trials):
                t = self._trials[k_early]
                buffer.push(t.k, t, self._scheduled_send_s(t.k), time.time())
            self._trials.clear()
        clock.start()   # (a full collection first: tens of milliseconds on this heap)
        # the agreed start (predicted) is seconds away: wait for it here, before the first
        # set-point goes out, or the node's set-point watchdog (RPDO event timer) fires meanwhile
        rep.clock_t0_unix = clock.first_tick_unix()
        if buffer is not None and not self._sleep_until(rep.clock_t0_unix - 0.005):
            rep.state, rep.reason = "aborted", self.stop_reason
            return
        history: list[tuple[float, float, float]] = []
        k = -1
        while k + 1 < n_steps:
            k += 1
            if k == 0:
                chosen = first
            elif buffer is None:
                self._drain(k)
                chosen = self._trials.pop(k, None) or self._await_before_tick(k, clock)
                while self._stale:
                    targets.fill(*self._stale.pop())
            else:
                self._drain(k, buffer)
                # released when due by this step's tick (the command leaves before the tick); half
                # a period of tolerance: trial k is due exactly at tick k, in two clocks' rounding
                released = buffer.pop(time.time() + (clock.next_tick() - time.monotonic()) + 0.5 * clock.period)
                chosen = released[1] if released is not None else None
                if chosen is not None and chosen.k > k:
                    # the lab's clock skipped ticks (an overrun): it is at the step the playout
                    # schedule says, the steps in between are lost (the Smith predictor bridges
                    # them; the controller steps through them, interpolated, unexecuted)
                    rep.lost_steps += chosen.k - k
                    local.bridge(_bridge_targets(history[-1], _values(chosen, True), chosen.k - k))
                    k = targets.k = chosen.k
                    targets.k -= 1
            if k == 0:
                xd, vd, ad = _values(chosen, True)
                targets.k = 0
            else:
                cmd = targets.step((chosen.k, chosen.xd[0], chosen.vd[0], chosen.ad[0]) if chosen is not None else None)
                if targets.aborted:
                    rep.state = "aborted"
                    rep.reason = (f"no trial from the numerical site for {targets.monitor.worst_late_s * 1e3:.1f} ms "
                                  f"at step {k}: extrapolated, held, then aborted")
                    break
                # the trial itself when on time; else extrapolated from the newest trial with its
                # own rates, held at rest, or rejoining the trials after a hold
                xd, vd, ad = cmd, targets.velocity, targets.acceleration
            predicted = chosen is None or chosen.k != k
            rep.predicted_steps += predicted
            history.append((xd, vd, ad))
            del history[:-3]
            local.set_trial(k, xd, vd, ad, None if predicted or not chosen.aux else np.array(chosen.aux))
            rep.xd.append(xd)
            late_s = clock.wait(k)
            lateness.append(late_s)
            xm, fm = local.get_daq(k, clock.deadline())
            late_daq.append(local.late)
            can_latency.append(local.latency)
            if self._publish(k, xd, vd, ad, xm, fm, predicted, late_s, realtime=True):
                break
        rep.held_steps = targets.held
        rep.late_data = targets.monitor.summary()
        if buffer is not None:
            rep.late_data.update(buffer_late=buffer.late, buffer_dropped=buffer.dropped, playout_ms=policy.playout_s * 1e3)
        rep.timing = LoopTiming(clock.period, np.asarray(lateness), np.asarray(late_daq),
                                np.asarray(can_latency), clock.skipped, clock.late).summary()

    def _serve_multirate(self, n_steps: int, clock: Periodic, policy: Policy) -> None:  # noqa: ARG002 - the dispatch's signature
        """Real time through :class:`~rths.sites.loop.multirate.MultiRate`: the lab's clock never
        waits for the network; every numerical step runs its ``ratio`` actuator periods with the
        command made from the targets that arrived, and its measurement is published at its last
        period whatever the link did (the numerical site steps at its own rate, paced by it)."""
        rep, mr = self._rep, self.local
        if mr.n_actuators != 1:
            raise ValueError("the real-time policies drive one actuator (use lockstep for several)")
        first = self._wait_trial(0, self.link_timeout * 4)   # the first trial starts the clock
        if first is None:
            rep.state, rep.reason = "aborted", self.stop_reason
            return
        mr.start_from(first.xd[0], np.array(first.aux) if first.aux else None)
        for early in sorted(self._trials):   # trial 1 comes right behind trial 0
            t = self._trials.pop(early)
            mr.set_trial(t.k, t.xd[0], t.vd[0], t.ad[0], np.array(t.aux) if t.aux else None)
        for k in range(n_steps):
            late_before = mr.generators[0].late_steps
            xm, fm = mr.get_daq(k)
            if k == 0:
                rep.clock_t0_unix = clock.first_tick_unix()
            g = mr.generators[0]
            predicted = g.late_steps > late_before
            rep.predicted_steps += predicted
            xd, vd, ad = mr.step_target
            # published whatever happened: a lab that stopped within the step tells the numerical
            # site at once (the step it awaits carries the void), it does not go silent
            stop = self._publish(k, xd, vd, ad, xm, fm, predicted, mr.step_lateness, realtime=True)
            if mr.aborted:   # no trial for too long: the link's failure, not the specimen's
                rep.state, rep.reason = "aborted", mr.void_reason
            if stop or mr.aborted:
                break
        g = mr.generators[0]
        rep.held_steps = -(-g.held // mr.ratio)    # periods held, in numerical steps (rounded up)
        rep.late_data = mr.late_data()
        timing = mr.timing()
        rep.timing = timing.summary() if timing is not None else None

    def _hand_trials(self) -> None:
        """Every actuator period of a multi-rate step: the trials that arrived, to the generator."""
        get, mr = self._inbox.try_get, self.local
        while (data := get()) is not None:
            msg = self._decode(data)
            if not isinstance(msg, Trial) or not self._seq_check.accept(msg.seq, self._last_seq):
                continue
            self._last_seq = msg.seq
            sent = self._daq_sent_ns.pop(msg.k - 2, None)   # trial k+1 answers daq k-1
            if sent is not None:
                self._lat.append((time.monotonic_ns() - sent) * 1e-9)
            if msg.k * mr.ratio < mr.tick:   # its step began before it came: it only steers the later ones
                self._rep.late_targets += 1
            mr.set_trial(msg.k, msg.xd[0], msg.vd[0], msg.ad[0], np.array(msg.aux) if msg.aux else None)

    def _serve_continuous(self, n_steps: int, clock: Periodic, policy: Policy) -> None:
        """Continuous testing (and multi-rate): the predictor-corrector fills each step with
        ``pace`` actuator periods.

        The lockstep convention (:mod:`rths.sites.loop.hybrid`) reads the measurement at the start of
        step ``i`` (``daq(i - 1)``) when the actuator should be at target ``i``: here, the moment
        the command reaches target ``i``.  The numerical site answers it with target ``i + 1``,
        which must arrive within the extrapolation limit of the next step (``pace`` is chosen
        from the measured round trip for that).
        """
        from rths.sites.loop.timescale import ContinuousTimeAdvance

        rep, local = self._rep, self.local
        one = local.n_actuators == 1
        pace = int(policy.pace)
        ticks = n_steps * pace   # the actuator periods of a run at real-time pace (more if it slows down)
        lateness, late_daq, can_latency = StepSeries(ticks), StepSeries(ticks, bool), StepSeries(ticks)
        first = self._wait_trial(0, self.link_timeout * 4)
        if first is None:
            rep.state, rep.reason = "aborted", self.stop_reason
            return
        x0 = _values(first, one)[0]
        cta = ContinuousTimeAdvance(pace, clock.period, order=2, extrapolation_limit=policy.extrapolation_limit,
                                    max_hold_s=policy.max_hold_s, step_s=policy.step_s or clock.period * pace,
                                    on_event=self._late_event)
        cta.reset(x0)
        gen = cta.generator
        queued = 0        # the newest target handed to the generator
        published = -1    # the newest daq sent
        # the newest target's auxiliary command (a damper's current set-point), handed to the
        # devices with the first period that moves toward that target
        aux = np.array(first.aux) if first.aux else None
        clock.start()
        rep.clock_t0_unix = clock.first_tick_unix()
        j = 0
        while published < n_steps - 1:
            self._drain(queued + 1)
            while queued + 1 in self._trials:
                queued += 1
                trial = self._trials.pop(queued)
                gen.push(_values(trial, one)[0])
                if trial.aux:
                    aux = np.array(trial.aux)
            if queued == n_steps - 1 and gen.pending == 0 and gen.step_index == queued and gen.target_reached:
                queued += 1
                gen.push(gen.command)      # the last step: hold at the last target for one more step
            cmd = cta.step(None) if j else x0
            if cta.aborted:
                rep.state, rep.reason = "aborted", (f"no target for {policy.max_hold_s:g} s at step {gen.step_index}: "
                                                    "the numerical site is gone or the link is cut")
                break
            vd, ad = (gen.velocity, gen.acceleration) if j else (0.0 * x0, 0.0 * x0)
            local.set_trial(j, cmd, vd, ad, aux)
            aux = None
            late_s = clock.wait(j)
            lateness.append(late_s)
            xm, fm = local.get_daq(j, clock.deadline())
            late_daq.append(local.late)
            can_latency.append(local.latency)
            j += 1
            i = gen.step_index
            if gen.target_reached and i - 1 > published:   # at target i: the measurement of the start of step i
                published = i - 1
                rep.xd.append(cmd)
                if self._publish(published, cmd, vd, ad, xm, fm, False, late_s, realtime=True):
                    break
            elif local.void:
                # between targets: the step the numerical site awaits gets the void measurement,
                # so it stops with the lab's reason instead of waiting for a silent link
                published += 1
                rep.xd.append(cmd)
                self._publish(published, cmd, vd, ad, xm, fm, False, late_s, realtime=True)   # sets the state
                break
        rep.steps = published + 1
        rep.predicted_steps = gen.extrapolated_ticks
        rep.held_steps = gen.held_ticks
        rep.slowdown = cta.slowdown
        rep.late_data = cta.monitor.summary()
        rep.timing = LoopTiming(clock.period, np.asarray(lateness), np.asarray(late_daq),
                                np.asarray(can_latency), clock.skipped, clock.late).summary()

    def _publish(self, k, xd, vd, ad, xm, fm, predicted: bool, late_s: float, *, realtime: bool) -> bool:
        """The measurement of step ``k`` to the numerical site; True when the test must stop."""
        local, rep = self.local, self._rep
        self._seq += 1
        self._daq_sent_ns[k] = time.monotonic_ns()
        self._pub.put(encode_daq(k, self._seq, xm, fm, local.command, truth=local.truth(),
                                 late=local.late, void=local.void, predicted=predicted))
        rep.steps = k + 1
        if self.recorder is not None:
            self._record(k, realtime, late_s, xd, vd, ad, xm, fm, predicted)
        if local.void:   # a device fault voids the run; the site's own interlocks abort it
            rep.state = "aborted" if local.tripped else "void"
            rep.reason = local.void_reason
            return True
        if self._recorder_watch is not None and not (k & 255):   # a lab does not go on unrecorded
            why = self._recorder_watch.check(k)
            if why is not None:
                rep.state, rep.reason = "aborted", why
                return True
        if self._check_stop(k):
            rep.state, rep.reason = "aborted", self.stop_reason
            return True
        return False

    # ------------------------------------------------------------------ receiving
    def _take(self, data: bytes, k: int, buffer=None) -> None:
        msg = self._decode(data)
        if not isinstance(msg, Trial):
            return
        if not self._seq_check.accept(msg.seq, self._last_seq):
            return
        self._last_seq = msg.seq
        sent = self._daq_sent_ns.pop(msg.k - 2, None)   # trial k+1 answers daq k-1
        if msg.k < k:
            # its step already ran on a prediction: never applied, but still the best node for
            # extrapolating the steps after it (a gap would make the targets hold instead)
            self._rep.late_targets += 1
            self._stale.append((msg.k, msg.xd[0], msg.vd[0], msg.ad[0]))
            return
        if buffer is not None:
            # predicted: the numerical site sends on its own schedule, not in answer to a daq, so
            # the link's figure is the trial's delay after its scheduled send (one way)
            now = time.time()
            self._lat.append(now - self._scheduled_send_s(msg.k))
            buffer.push(msg.k, msg, self._scheduled_send_s(msg.k), now)
        else:
            if sent is not None:
                self._lat.append((time.monotonic_ns() - sent) * 1e-9)
            self._trials[msg.k] = msg

    def _scheduled_send_s(self, k: int) -> float:
        """When the agreed schedule sends trial ``k`` (wall time): the jitter buffer's reference.

        Not the trial's send stamp: a numerical site that wakes late (its clock sleeps) would
        make its trial late at the lab by as much, with the playout margin added on both sides;
        on the schedule, the margin absorbs the sender's lateness as well as the link's jitter.
        """
        t0, period = self._schedule
        return t0 + k * period

    def _drain(self, k: int, buffer=None) -> None:
        """Take every message that arrived (the trial of the next step usually among them)."""
        get = self._inbox.try_get
        while (data := get()) is not None:
            self._take(data, k, buffer)

    def _wait_trial(self, k: int, timeout: float) -> Trial | None:
        """Block until trial ``k`` (in slices, checking for a stop between them); None if stopped."""
        end = time.monotonic() + timeout
        while True:
            trial = self._trials.pop(k, None)
            if trial is not None:
                return trial
            data = self._inbox.get(0.05)
            if data is not None:
                self._take(data, k)
                continue
            if self._check_stop(k):
                return None
            if time.monotonic() > end:
                raise LinkSilentError(f"no trial of step {k} from the numerical site for {timeout:g} s: "
                                      "the link is silent")

    def _await_before_tick(self, k: int, clock: Periodic) -> Trial | None:
        """Real time: poll for trial ``k`` until shortly before its tick (the command must leave)."""
        guard = min(100e-6, clock.period / 8)
        until = clock.next_tick() - guard
        spin_from = until - clock.spin
        get, now, sleep = self._inbox.try_get, time.monotonic, time.sleep
        while (t := now()) < until:
            data = get()
            if data is not None:
                self._take(data, k)
                trial = self._trials.pop(k, None)
                if trial is not None:
                    return trial
            elif t < spin_from:
                # not yet in the clock's spin window: give the core to the numerical site (on a
                # 2-core machine it is the process that produces this trial)
                sleep(50e-6)
        return None

    def _sleep_until(self, t_unix: float) -> bool:
        """Sleep until wall time ``t_unix``, in slices that honour a stop; False if stopped."""
        while (left := t_unix - time.time()) > 0:
            if self._check_stop(0):
                return False
            time.sleep(min(left, 0.05))
        return True

    def _check_stop(self, k: int) -> bool:
        """A coordinator command or a departed numerical site stops the loop (sets stop_reason)."""
        data = self._commands.try_get()
        while data is not None:
            msg = self._decode(data)
            if isinstance(msg, Control) and msg.body.get("command") in ("abort", "stop"):
                why = msg.body.get("reason", "")
                self.stop_reason = f"{msg.body.get('command')} from the coordinator at step {k}: {why}".rstrip(": ")
                return True
            if (isinstance(msg, Control) and msg.body.get("command") == "inject"   # a dry run's fault
                    and msg.body.get("site", self.site) == self.site):
                from rths.sites.lab.faults import inject_at_site

                inject_at_site(self, msg.body, k)
            data = self._commands.try_get()
        self.watch.update()
        for peer in self.peers:
            if peer in self.watch.gone:
                self.stop_reason = f"the {peer} site left (its liveliness token is gone) at step {k}"
                return True
        return False

    # ------------------------------------------------------------------ telling
    def publish_status(self, body: dict) -> None:
        self._status.put(encode_control(STATUS, 0, 0, body))

    def _late_event(self, event) -> None:
        """A late-data transition: on the event stream, in the record and in the report."""
        body = {"level": "warning", "name": "late-data", **event.as_dict()}
        rep = self._rep
        rep.events_total += 1
        if len(rep.events) < rep.MAX_EVENTS:
            rep.events.append(event.as_dict())
        self._events.put(encode_control(EVENT, event.step, 0, body))
        if self.recorder is not None:
            self.recorder.log_event("warning", f"late data: {event.as_dict()}", k=event.step, name="late-data")

    def _record(self, k, realtime, lateness, xd, vd, ad, xm, fm, predicted) -> None:
        rec, dt = self.recorder, self.dt
        t = k * dt
        rec.log_trial(k, t, xd, vd, ad, self.local.auxiliary)
        rec.log_command(k, t, self.local.command)
        truth = self.local.truth()
        if truth is None:
            rec.log_daq(k, t + dt, xm, fm)
        else:
            rec.log_daq(k, t + dt, xm, fm, truth[0], truth[1])
        if realtime:
            rec.log_timing(k, t, lateness, self.local.latency, self.local.late, predicted)
        internals = self._internals()
        if internals:
            rec.log_controller(k, t, internals)


def _bridge_targets(last: tuple, new: tuple, n: int) -> list[tuple[float, float, float]]:
    """The ``n`` targets between the last executed ``(xd, vd, ad)`` and the next one, linearly."""
    a, b = np.asarray(last, float), np.asarray(new, float)
    return [tuple(a + (b - a) * (i / (n + 1))) for i in range(1, n + 1)]


def _values(trial: Trial, one: bool) -> tuple:
    if one:
        return trial.xd[0], trial.vd[0], trial.ad[0]
    return np.array(trial.xd), np.array(trial.vd), np.array(trial.ad)
