"""A distributed hybrid test over a modelled link, simulated in process: the link policies as sites.

The numerical and the experimental site exchange targets and measurements through two
:class:`rths.bus.link_model.LinkChannel` models (the same delay distributions the WAN relay imposes
on real sockets, here applied to the messages' timestamps), so a whole test over a 150 ms link
runs deterministically, as fast as the machine allows.

As OpenFresco keeps prediction and the actuator's own rate inside the experimental control, so
that the analysis loop never changes (Schellenberg, Mahin & Fenves 2009), each time-scale policy
is an experimental site that :func:`rths.sites.loop.hybrid.run_hybrid` drives like any other:
``set_trial(k)`` sends target ``k`` over the modelled link, ``get_daq(k)`` runs the lab's
actuator periods (its controller and setup) up to where the numerical site has its next force,
and returns that force.  The site keeps the lab's own record at the actuator rate.

- :class:`ClockedLinkSite`, :func:`simulate_realtime`: both sites advance in real time, each with
  the newest data it has from the other (no compensation): the link's round trip sits in the loop.
- :class:`ClockedLinkSite` with a :class:`Prediction`, :func:`simulate_predicted`: real time, with
  a jitter buffer at the experimental site (fixed playout delay, late targets extrapolated, held,
  then the test aborted) and a Smith predictor at the numerical site
  (:class:`rths.sites.loop.timescale.SmithPredictor`) correcting the force it is handed.
- :class:`ContinuousLinkSite`, :func:`simulate_continuous`: distributed continuous testing: the
  experimental site's predictor-corrector runs in real time, the numerical site is event-driven,
  the simulation time advances as data arrives (:class:`rths.sites.loop.timescale.ContinuousTimeAdvance`).

The distributed sites (zenoh peers) use the same components; these sites exist to measure the
policies over links that the machine does not have (``bench/long_links.py``).  With a link of zero
delay and ``ratio = 1`` every policy reduces to the lockstep loop (tests check it to the last bit).
Each ``simulate_*`` returns a :class:`rths.sites.loop.hybrid.HybridResult` whose tracking arrays
are the lab's, at the actuator period, and ``x_hybrid`` the numerical site's, at its step.

References
----------
.. [1] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009.
.. [2] S. Mosqueda, B. Stojadinovic and S. Mahin, "Real-time error monitoring for hybrid
   simulation. Part II: structural response modification due to errors", J. Struct. Eng. 133(8),
   1109-1117, 2007.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from rths.analysis.stability import link_stats
from rths.bus.link_model import LinkChannel, WanProfile
from rths.seams import NO_DEADLINE, StepController
from rths.sites.loop.hybrid import UNSTABLE_DISPLACEMENT, HybridResult, StepSeries, run_hybrid
from rths.sites.loop.timescale import ContinuousTimeAdvance, DelayEstimator, JitterBuffer, RealTimeTargets, SmithPredictor

__all__ = ["ClockedLinkSite", "ContinuousLinkSite", "Prediction", "probe_round_trip", "simulate_realtime",
           "simulate_predicted", "simulate_continuous", "continuous_pace"]


def _channels(up: WanProfile, down: WanProfile):
    return LinkChannel(up, ordered=True, stream=0), LinkChannel(down, ordered=True, stream=1)


def probe_round_trip(up: WanProfile, down: WanProfile, n: int = 2000, spacing_s: float | None = 0.01):
    """The coordinator's pre-test measurement, on the model: ``n`` timestamped probes.

    One probe every ``spacing_s`` (the message rate of the test to come: a stream's order
    constraint depends on it), or, with ``spacing_s=None``, ping-pong: each probe leaves when the
    previous one is back (the continuous policy's exchange).  Returns the
    :class:`rths.analysis.stability.LinkStats` of the round trips and of the one-way delays ``up``
    (numerical to experimental) and ``down``.
    """
    a, b = LinkChannel(up, ordered=True, stream=100), LinkChannel(down, ordered=True, stream=101)
    sent, there, back = np.empty(n), np.empty(n), np.empty(n)
    t = 0.0
    for i in range(n):
        sent[i] = t
        there[i] = a.delivery(t)
        back[i] = b.delivery(there[i])
        t = back[i] if spacing_s is None else (i + 1) * spacing_s
    return link_stats(back - sent), link_stats(there - sent), link_stats(back - there)


def _delivered(t: float | None) -> float:
    """A delivery time of the link's model (its channels here lose nothing)."""
    assert t is not None, "a lossless channel lost a message"
    return t


def _unstable(xd) -> bool:
    return not abs(xd) < UNSTABLE_DISPLACEMENT


@dataclass(frozen=True)
class Prediction:
    """The predicted policy's parts (:func:`simulate_predicted` documents them)."""

    model: object
    playout_s: float
    extrapolate_s: float = 0.01
    hold_s: float = 0.1
    order: int = 2


class _LinkedLab:
    """What both link sites share: the lab's controller and setup, the two channels, the lab's
    record at the actuator rate, and the site's void state."""

    n_actuators = 1
    late = False
    latency = math.nan
    void: bool
    void_reason: str | None

    def __init__(self, setup, controller: StepController, up: WanProfile, down: WanProfile, periods: int) -> None:
        self.setup, self.controller = setup, controller
        self.dt = float(setup.dt)
        self.up, self.down = up, down
        self._periods = max(16, int(periods))
        self.void, self.void_reason = False, None
        self.u = None            # the last command, for the record

    def reset(self, period: float = 0.0) -> None:  # noqa: ARG002 - the simulated clock is the lab's own
        self.ch_up = LinkChannel(self.up, ordered=True, stream=0)
        self.ch_dn = LinkChannel(self.down, ordered=True, stream=1)
        self.setup.reset()
        self.controller.reset()
        self.void, self.void_reason = False, None
        self.rec = {name: StepSeries(self._periods) for name in ("xd", "xm", "fm", "u")}
        self.xm = self.fm = 0.0          # the lab's latest measurement
        self.u = None
        self.t0 = time.perf_counter()

    def _period(self, target: float, cmd: float) -> None:
        """One actuator period: the controller on ``cmd``, the record, the setup's step."""
        u = self.controller.step(cmd, self.xm, self.fm)
        rec = self.rec
        rec["xd"].append(target)
        rec["xm"].append(self.xm)
        rec["fm"].append(self.fm)
        rec["u"].append(u)
        self.u = u
        self.xm, self.fm = self.setup.step(u)
        if self.setup.void:
            self._stop(self.setup.void_reason)

    def _stop(self, reason: str | None) -> None:
        self.void, self.void_reason = True, reason

    @property
    def command(self):
        return self.u

    def truth(self):
        return None

    def close(self) -> None:
        """Nothing to release: the lab is in this process."""

    def result(self, run: HybridResult, policy: str, step_s: float, counters: dict, events: list) -> HybridResult:
        """The run with the lab's own record at the actuator rate in place of the loop's."""
        arr = {k: np.asarray(v, dtype=float) for k, v in self.rec.items()}
        m = len(arr["xd"]) if policy == "continuous" else min(run.steps, len(arr["xd"]))
        void = run.void or self.void
        return HybridResult(dt=self.dt, xd=arr["xd"][:m], xm=arr["xm"][:m], fm=arr["fm"][:m], u=arr["u"][:m],
                            x_hybrid=run.x_hybrid[: len(run.x_hybrid) if policy == "continuous" else m],
                            true_x=None, true_f=None, void=void, void_reason=run.void_reason if void else None,
                            wall_s=time.perf_counter() - self.t0, dt_step=step_s, policy=policy,
                            counters=counters, events=events)


class ClockedLinkSite(_LinkedLab):
    """An experimental site across a modelled link, both sites in real time (numerical step =
    actuator period, one actuator).

    Target ``k`` leaves the numerical site at ``t_k`` and the lab runs its controller on the
    newest target that has arrived (holding the last one otherwise), or, with a
    :class:`Prediction`, on the jitter buffer's release ``playout`` periods late; each period's
    measurement leaves at its end.  ``get_daq(k)`` runs the lab's period of ``t_k`` and returns
    the newest measured force the numerical site has at ``t_k+1`` (Smith-corrected with a
    prediction), which ``run_hybrid`` hands to step ``k + 2``'s integration.
    """

    buffer: JitterBuffer | None
    targets: RealTimeTargets | None
    smith: SmithPredictor | None
    estimator: DelayEstimator | None

    def __init__(self, setup, controller: StepController, up: WanProfile, down: WanProfile, n_steps: int,
                 prediction: Prediction | None = None) -> None:
        super().__init__(setup, controller, up, down, n_steps)
        self.n = int(n_steps)
        self.prediction = prediction
        self.lag = 0 if prediction is None else int(math.ceil(prediction.playout_s / self.dt - 1e-9))

    def reset(self, period: float = 0.0) -> None:
        super().reset(period)
        p = self.prediction
        self.buffer = self.targets = self.smith = self.estimator = None
        if p is not None:
            self.buffer = JitterBuffer(self.lag * self.dt)
            self.targets = RealTimeTargets(self.dt, p.extrapolate_s, p.hold_s, p.order)
            self.smith = SmithPredictor(p.model)
            self.estimator = DelayEstimator()
        self.sent: list = []          # the numerical site's targets, by step
        self.to_lab: deque = deque()  # (arrival, k, x_d, sent)
        self.to_num: deque = deque()  # (arrival, k, f_m)
        self.f_num = 0.0              # the newest force the numerical site has
        self.lab_cmd = 0.0
        self.g = 0                    # the next period of the common clock

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:  # noqa: ARG002 - positions only
        self.sent.append(xd)
        self.to_lab.append((self.ch_up.delivery(k * self.dt), k, xd, k * self.dt))
        if k == 0:
            self.lab_cmd = xd
            if self.targets is not None:
                self.targets.reset(xd)
            if self.smith is not None and self.n > 1:
                self.smith.predict(0, xd)

    def get_daq(self, k: int, deadline: float = NO_DEADLINE):  # noqa: ARG002 - the clock is simulated
        last = len(self.sent) <= k + 1      # no target after this one: the lab's playout runs out
        if last and k < self.n - 1:         # the loop rejected target k + 1: the test stops before this period
            return self.xm, self.f_num
        end = self.g + 1 + (self.lag if last else 0)
        while self.g < end and not self.void:
            self._lab(self.g)
            self.g += 1
        if not last and not self.void:
            self._numerical(k + 1)
        return self.xm, self.f_num

    def _numerical(self, g: int) -> None:
        """The numerical site at ``t_g``: the measurements that arrived, the force for step ``g + 1``."""
        now = g * self.dt + 1e-6 * self.dt   # times are k * dt: compare them without round-off
        smith, to_num = self.smith, self.to_num
        while to_num and to_num[0][0] <= now:
            _, j, f = to_num.popleft()
            if smith is not None:
                smith.measured(j, f)
            else:
                self.f_num = f
        if smith is not None and g + 1 < self.n:
            self.f_num = smith.force          # f_hat_{g-1} + (f_j - f_hat_j)
            smith.predict(g, self.sent[g])    # the model's f_hat_g

    def _lab(self, g: int) -> None:
        """The lab's period ``k = g - lag`` at ``t_g``."""
        k = g - self.lag
        if k < 0:
            return
        now = g * self.dt + 1e-6 * self.dt
        to_lab = self.to_lab
        buffer, targets, estimator = self.buffer, self.targets, self.estimator
        if buffer is None or targets is None or estimator is None:
            while to_lab and to_lab[0][0] <= now:
                self.lab_cmd = to_lab.popleft()[2]
        else:
            while to_lab and to_lab[0][0] <= now:
                arr, j, x, sent = to_lab.popleft()
                buffer.push(j, x, sent, arr)
                estimator.add(arr - sent)
            released = buffer.pop(now)
            self.lab_cmd = targets.step(released) if k > 0 else self.sent[0]  # step 0: the rest position
            if targets.aborted:
                self._stop(f"aborted at step {k}: no target for {targets.monitor.worst_late_s * 1e3:.1f} ms")
                return
        self._period(self.sent[min(k, len(self.sent) - 1)], self.lab_cmd)
        self.to_num.append((self.ch_dn.delivery((g + 1) * self.dt), k, self.fm))

    def counters(self) -> dict:
        """The link's and the policy's counts: the jitter buffer's, the late-target rule's, the Smith
        predictor's model error, the one-way delays seen."""
        out: dict = {"round_trip_periods": self.lag}
        b, t, smith, est = self.buffer, self.targets, self.smith, self.estimator
        if b is not None and t is not None and smith is not None and est is not None:
            out.update(late=b.late, dropped=b.dropped, released=b.released, extrapolated=t.extrapolated,
                       held=t.held, playout_ms=self.lag * self.dt * 1e3, smith_model_error=smith.model_error,
                       one_way_mean_ms=est.mean_s * 1e3, one_way_p99_ms=est.p99_s * 1e3,
                       **t.monitor.summary())
        return out

    def events(self) -> list:
        return [] if self.targets is None else [e.as_dict() for e in self.targets.monitor.events]


def simulate_realtime(numerical, setup, controller, up: WanProfile, down: WanProfile) -> HybridResult:
    """Plain real-time coupling over the link: each site uses the newest data it has.

    One actuator, numerical step = actuator period.  At ``t_k`` the numerical site sends target
    ``k`` and integrates step ``k + 1`` with the newest measured force that has arrived; the
    experimental site runs its controller on the newest target that has arrived (holding the
    last one otherwise) and sends its measurement at the end of the period.
    """
    return _run_clocked(numerical, ClockedLinkSite(setup, controller, up, down, _clocked_steps(numerical, setup)))


def simulate_predicted(numerical, setup, controller, up: WanProfile, down: WanProfile, model, *,
                       playout_s: float, extrapolate_s: float = 0.01, hold_s: float = 0.1,
                       order: int = 2) -> HybridResult:
    """Real time with a jitter buffer at the experimental site and a Smith predictor at the numerical one.

    Parameters
    ----------
    model : object
        The numerical site's model of the experimental site, ``reset()``, ``step(x_d) -> f_hat``
        (a :class:`rths.sites.loop.timescale.ModelLab`).
    playout_s : float
        Fixed delay of the targets, rounded up to whole periods (from the pre-test probe: p99 of
        the one-way delay plus a margin).
    extrapolate_s, hold_s, order :
        Late-target rule of :class:`rths.sites.loop.timescale.RealTimeTargets`.
    """
    prediction = Prediction(model, playout_s, extrapolate_s, hold_s, order)
    site = ClockedLinkSite(setup, controller, up, down, _clocked_steps(numerical, setup), prediction)
    return _run_clocked(numerical, site)


def _clocked_steps(numerical, setup) -> int:
    dt = float(setup.dt)
    if abs(numerical.dt - dt) > 1e-12 * dt or numerical.n_actuators != 1:
        raise ValueError("the real-time policies run one actuator with the numerical step equal to the "
                         f"actuator period: numerical.dt = {numerical.dt:.6g} s, setup.dt = {dt:.6g} s")
    return int(numerical.n_steps)


def _run_clocked(numerical, site: ClockedLinkSite) -> HybridResult:
    run = run_hybrid(numerical, site)
    policy = "realtime" if site.prediction is None else "predicted"
    return site.result(run, policy, site.dt, site.counters(), site.events())


class ContinuousLinkSite(_LinkedLab):
    """An experimental site across a modelled link under distributed continuous testing.

    The lab generates the command every period with the predictor-corrector of a
    :class:`~rths.sites.loop.timescale.ContinuousTimeAdvance`, ``pace`` periods per numerical
    step; when it reaches target ``i`` its newest measurement leaves for the numerical site,
    which integrates step ``i + 1`` when it arrives (plus ``compute_s``) and sends the target
    back.  ``get_daq(k)`` runs the lab's periods until it reaches target ``k + 1`` and returns
    the force measured then (less the rate forces, :func:`simulate_continuous`).
    """

    def __init__(self, setup, controller: StepController, up: WanProfile, down: WanProfile, n_steps: int, pace: int,
                 step_s: float, *, order: int = 2, extrapolation_limit: float = 0.6, max_hold_s: float = 10.0,
                 compute_s: float = 0.0, rate_forces: tuple[float, float] | None = None) -> None:
        super().__init__(setup, controller, up, down, int(n_steps) * int(pace))
        self.pace, self.n = int(pace), int(n_steps)
        self.clock = ContinuousTimeAdvance(self.pace, self.dt, order, extrapolation_limit, max_hold_s, step_s=step_s)
        self.max_hold_s, self.compute_s, self.rate_forces = max_hold_s, compute_s, rate_forces

    def reset(self, period: float = 0.0) -> None:
        super().reset(period)
        self.pending: tuple[float, float] | None = None   # (arrival at the lab, target)
        self.reached_at = 0.0    # when the lab reached the newest target
        self.j = 0               # the lab's period
        self.cmd, self.reached, self.i = 0.0, True, 0
        self.last_trial = -1

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:  # noqa: ARG002 - positions only
        self.last_trial = k
        if k == 0:
            self.clock.reset(xd)
            self.cmd = xd
            return
        at_num = _delivered(self.ch_dn.delivery(self.reached_at))     # the measurement of the target reached
        self.pending = (_delivered(self.ch_up.delivery(at_num + self.compute_s)), xd)

    def get_daq(self, k: int, deadline: float = NO_DEADLINE):  # noqa: ARG002 - the clock is simulated
        g, dt, eps = self.clock.generator, self.dt, 1e-6 * self.dt
        if self.last_trial <= k < self.n - 1:   # the loop rejected target k + 1: the test stops here
            return self.xm, self.fm
        while not self.void:
            self._period(self.cmd, self.cmd)
            if self.void:
                break
            if _unstable(self.cmd):
                self._stop(f"unstable: desired displacement {self.cmd:.3g} m at step {self.i}")
                break
            if self.reached and self.i == self.n - 1:
                break
            self.j += 1
            now = self.j * dt
            new = None
            if self.pending is not None and self.pending[0] <= now + eps:
                new, self.pending = self.pending[1], None
            self.cmd = self.clock.step(new)
            self.reached, self.i = self.clock.target_reached, g.step_index
            if self.clock.aborted:
                self._stop(f"aborted at step {self.i}: held {self.max_hold_s} s without a target")
                break
            if self.reached:
                self.reached_at = now
                break
        if self.rate_forces is None:
            return self.xm, self.fm
        m_r, c_r = self.rate_forces
        return self.xm, self.fm - (m_r * g.acceleration + c_r * g.velocity)

    def counters(self) -> dict:
        g = self.clock.generator
        return {"pace": self.pace, "extrapolated": g.extrapolated_ticks, "held": g.held_ticks,
                **self.clock.monitor.summary()}

    def events(self) -> list:
        return [e.as_dict() for e in self.clock.monitor.events]


def simulate_continuous(numerical, setup, controller, up: WanProfile, down: WanProfile, pace: int, *,
                        order: int = 2, extrapolation_limit: float = 0.6, max_hold_s: float = 10.0,
                        compute_s: float = 0.0, rate_forces: tuple[float, float] | None = None) -> HybridResult:
    """Distributed continuous testing over the link (Mosqueda, Stojadinovic & Mahin 2007).

    The experimental site generates the command every period with the predictor-corrector,
    spreading each numerical step over ``pace`` periods; when it reaches target ``i`` it sends
    the newest measurement; the numerical site integrates step ``i + 1`` as soon as that arrives
    (plus ``compute_s``) and sends the target back.  If the target is not there by the
    extrapolation limit the actuator holds and the simulation time stops; a hold longer than
    ``max_hold_s`` aborts.  ``pace * dt / numerical.dt`` is the planned slowdown: choose it from
    the round trip (:func:`continuous_pace`) and the actuator moves smoothly, holding only when
    the link is slower than planned.

    The actuator then moves slower than the real structure would, so the specimen's
    rate-dependent forces are under-measured.  Pseudodynamic practice: the numerical
    substructure carries the specimen's mass and damping, and with ``rate_forces = (m, c)`` the
    experimental site reports ``f_m - m a_c - c v_c`` (``v_c``, ``a_c``: the command's velocity and
    acceleration in the lab's time), so that the two agree at any pace.  Use an integrator that
    closes equilibrium with the force measured at the target (``cr``, ``newmark-explicit``).
    """
    site = ContinuousLinkSite(setup, controller, up, down, numerical.n_steps, pace, float(numerical.dt), order=order,
                              extrapolation_limit=extrapolation_limit, max_hold_s=max_hold_s, compute_s=compute_s,
                              rate_forces=rate_forces)
    run = run_hybrid(numerical, site)
    return site.result(run, "continuous", float(numerical.dt), site.counters(), site.events())


def continuous_pace(round_trip_s: float, step_s: float, dt: float, extrapolation_limit: float = 0.6,
                    compute_s: float = 0.0) -> int:
    """Actuator periods per numerical step so that a target asked for at the end of one step
    arrives within the extrapolation limit of the next: ``ceil((rtt + compute) / (limit dt))``,
    and at least real time (``step_s / dt``)."""
    real_time = int(round(step_s / dt))
    if extrapolation_limit <= 0:
        return max(real_time, int(math.ceil((round_trip_s + compute_s) / dt)) + 1)
    return max(real_time, int(math.ceil((round_trip_s + compute_s) / (extrapolation_limit * dt))))
