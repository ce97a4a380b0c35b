"""A distributed hybrid test over a modelled link, simulated in process with a simulated clock.

The numerical and the experimental site exchange targets and measurements through two
:class:`rths.bus.link_model.LinkChannel` models (the same delay distributions the WAN relay imposes
on real sockets, here applied to the messages' timestamps), so a whole test over a 150 ms link
runs deterministically, as fast as the machine allows.  One function per time-scale policy:

- :func:`simulate_realtime`: both sites advance in real time, each with the newest data it
  has from the other (no compensation): the link's round trip sits in the loop.
- :func:`simulate_predicted`: real time, with a jitter buffer at the experimental site (fixed
  playout delay, late targets extrapolated, held, then the test aborted) and a Smith predictor
  at the numerical site (:class:`rths.sites.loop.timescale.SmithPredictor`).
- :func:`simulate_continuous`: distributed continuous testing: the experimental site's
  predictor-corrector runs in real time, the numerical site is event-driven, the simulation
  time advances as data arrives (:class:`rths.sites.loop.timescale.ContinuousTimeAdvance`).

The distributed sites (zenoh peers) use the same components; these functions exist to measure
the policies over links that the machine does not have (``bench/long_links.py``).  With a link
of zero delay and ``ratio = 1`` every policy reduces to the lockstep loop (:func:`rths.sites.loop.hybrid.run_hybrid`)
(tests check it to the last bit).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from rths.analysis.criteria import evaluate
from rths.analysis.stability import link_stats
from rths.bus.link_model import LinkChannel, WanProfile
from rths.sites.loop.hybrid import UNSTABLE_DISPLACEMENT
from rths.sites.loop.timescale import ContinuousTimeAdvance, DelayEstimator, JitterBuffer, RealTimeTargets, SmithPredictor

__all__ = ["LinkSimResult", "probe_round_trip", "simulate_realtime", "simulate_predicted", "simulate_continuous",
           "continuous_pace"]


@dataclass
class LinkSimResult:
    """One simulated distributed run (fast arrays per actuator period, slow per numerical step)."""

    policy: str
    dt: float
    step_s: float
    xd: np.ndarray
    xm: np.ndarray
    fm: np.ndarray
    x_hybrid: np.ndarray
    void: bool = False
    void_reason: str | None = None
    counters: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def steps(self) -> int:
        return len(self.x_hybrid)

    @property
    def sim_s(self) -> float:
        return max(0, self.steps - 1) * self.step_s

    @property
    def lab_s(self) -> float:
        """Time the experimental site ran (s): actuator periods times the period."""
        return len(self.xd) * self.dt

    @property
    def slowdown(self) -> float:
        """Lab time over simulated time (1: real time)."""
        return self.lab_s / self.sim_s if self.sim_s > 0 else math.nan

    def criteria(self, x_reference) -> dict:
        """J1-J9 (tracking at the actuator rate, response at the numerical steps)."""
        return evaluate(self.dt, self.xd, self.xm, self.x_hybrid, np.asarray(x_reference)[: self.steps])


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


def _unstable(xd) -> bool:
    return not abs(xd) < UNSTABLE_DISPLACEMENT


def _arrays(rec) -> dict:
    return {k: np.array(v, dtype=float) for k, v in rec.items()}


def simulate_realtime(numerical, setup, controller, up: WanProfile, down: WanProfile) -> LinkSimResult:
    """Plain real-time coupling over the link: each site uses the newest data it has.

    One actuator, numerical step = actuator period.  At ``t_k`` the numerical site sends target
    ``k`` and integrates step ``k + 1`` with the newest measured force that has arrived; the
    experimental site runs its controller on the newest target that has arrived (holding the
    last one otherwise) and sends its measurement at the end of the period.
    """
    return _simulate_clocked(numerical, setup, controller, up, down, predicted=None)


def simulate_predicted(numerical, setup, controller, up: WanProfile, down: WanProfile, model, *,
                       playout_s: float, extrapolate_s: float = 0.01, hold_s: float = 0.1,
                       order: int = 2) -> LinkSimResult:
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
    opts = {"model": model, "playout_s": playout_s, "extrapolate_s": extrapolate_s, "hold_s": hold_s, "order": order}
    return _simulate_clocked(numerical, setup, controller, up, down, predicted=opts)


def _simulate_clocked(numerical, setup, controller, up, down, predicted) -> LinkSimResult:
    dt = float(setup.dt)
    if abs(numerical.dt - dt) > 1e-12 * dt or numerical.n_actuators != 1:
        raise ValueError("the real-time policies run one actuator with the numerical step equal to the "
                         f"actuator period: numerical.dt = {numerical.dt:.6g} s, setup.dt = {dt:.6g} s")
    n = int(numerical.n_steps)
    ch_up, ch_dn = _channels(up, down)
    trial = numerical.reset()
    setup.reset()
    controller.reset()
    smith = buffer = targets = estimator = None
    lag = 0
    if predicted is not None:
        lag = int(math.ceil(predicted["playout_s"] / dt - 1e-9))
        buffer = JitterBuffer(lag * dt)
        targets = RealTimeTargets(dt, predicted["extrapolate_s"], predicted["hold_s"], predicted["order"])
        targets.reset(trial[0])
        smith = SmithPredictor(predicted["model"])
        estimator = DelayEstimator()
    xd_all = [trial[0]]
    xh = [numerical.response]
    to_lab: deque = deque()    # (arrival, k, x_d, sent)
    to_num: deque = deque()    # (arrival, k, f_m)
    lab_cmd = trial[0]
    xm = fm = 0.0              # the lab's latest measurement
    f_num = 0.0                # the newest force the numerical site has
    rec = {"xd": [], "xm": [], "fm": []}
    reason = None
    t0 = time.perf_counter()
    eps = 1e-6 * dt  # times are k * dt: compare them without round-off
    for g in range(n + lag):
        now = g * dt + eps
        # numerical site at t_g: take the measurements that arrived, send target g, integrate g + 1
        if g < n:
            while to_num and to_num[0][0] <= now:
                _, j, f = to_num.popleft()
                if smith is not None:
                    smith.measured(j, f)
                else:
                    f_num = f
            to_lab.append((ch_up.delivery(g * dt), g, xd_all[g], g * dt))
            if g + 1 < n:
                if smith is not None:
                    force = smith.force          # f_hat_{g-1} + (f_j - f_hat_j)
                    smith.predict(g, xd_all[g])  # the model's f_hat_g
                else:
                    force = f_num
                nxt = numerical.step(g + 1, force)
                xd_all.append(nxt[0])
                xh.append(numerical.response)
                if _unstable(nxt[0]):
                    reason = f"unstable: desired displacement {nxt[0]:.3g} m at step {g + 1}"
                    break
        # experimental site: the period of step k = g - lag
        k = g - lag
        if k < 0:
            continue
        if buffer is None:
            while to_lab and to_lab[0][0] <= now:
                _, j, x, _ = to_lab.popleft()
                lab_cmd = x
        else:
            while to_lab and to_lab[0][0] <= now:
                arr, j, x, sent = to_lab.popleft()
                buffer.push(j, x, sent, arr)
                estimator.add(arr - sent)
            released = buffer.pop(now)
            lab_cmd = targets.step(released) if k > 0 else trial[0]  # step 0: the rest position
            if targets.aborted:
                reason = f"aborted at step {k}: no target for {targets.monitor.worst_late_s * 1e3:.1f} ms"
                break
        u = controller.step(lab_cmd, xm, fm)
        rec["xd"].append(xd_all[k] if k < len(xd_all) else xd_all[-1])
        rec["xm"].append(xm)
        rec["fm"].append(fm)
        xm, fm = setup.step(u)
        to_num.append((ch_dn.delivery((g + 1) * dt), k, fm))
        if setup.void:
            reason = setup.void_reason
            break
    counters = {"round_trip_periods": lag}
    events = []
    if buffer is not None:
        counters.update(late=buffer.late, dropped=buffer.dropped, released=buffer.released,
                        extrapolated=targets.extrapolated, held=targets.held, playout_ms=lag * dt * 1e3,
                        smith_model_error=smith.model_error, one_way_mean_ms=estimator.mean_s * 1e3,
                        one_way_p99_ms=estimator.p99_s * 1e3, **targets.monitor.summary())
        events = [e.as_dict() for e in targets.monitor.events]
    arr = _arrays(rec)
    m = min(len(xh), len(arr["xd"]))
    return LinkSimResult("predicted" if predicted else "realtime", dt, dt, arr["xd"][:m], arr["xm"][:m], arr["fm"][:m],
                         np.array(xh[:m]), reason is not None, reason, counters, events, time.perf_counter() - t0)


def simulate_continuous(numerical, setup, controller, up: WanProfile, down: WanProfile, pace: int, *,
                        order: int = 2, extrapolation_limit: float = 0.6, max_hold_s: float = 10.0,
                        compute_s: float = 0.0, rate_forces: tuple[float, float] | None = None) -> LinkSimResult:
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
    dt = float(setup.dt)
    pace = int(pace)
    n = int(numerical.n_steps)
    ch_up, ch_dn = _channels(up, down)
    clock = ContinuousTimeAdvance(pace, dt, order, extrapolation_limit, max_hold_s, step_s=float(numerical.dt))
    trial = numerical.reset()
    setup.reset()
    controller.reset()
    clock.reset(trial[0])
    m_r, c_r = rate_forces if rate_forces is not None else (0.0, 0.0)
    xh = []
    rec = {"xd": [], "xm": [], "fm": []}
    xm = fm = 0.0
    cmd, reached, i = trial[0], True, 0
    pending = None  # (arrival at the lab, target)
    reason = None
    t0 = time.perf_counter()
    eps = 1e-6 * dt
    g = clock.generator
    j = 0
    while True:
        now = j * dt
        if j > 0:
            new = None
            if pending is not None and pending[0] <= now + eps:
                new, pending = pending[1], None
            cmd = clock.step(new)
            reached, i = clock.target_reached, g.step_index
            if clock.aborted:
                reason = f"aborted at step {i}: held {max_hold_s} s without a target"
                break
        if reached:
            xh.append(numerical.response)
            if i + 1 < n:
                at_num = ch_dn.delivery(now)
                nxt = numerical.step(i + 1, fm - (m_r * g.acceleration + c_r * g.velocity if rate_forces else 0.0))
                pending = (ch_up.delivery(at_num + compute_s), nxt[0])
        u = controller.step(cmd, xm, fm)
        rec["xd"].append(cmd)
        rec["xm"].append(xm)
        rec["fm"].append(fm)
        xm, fm = setup.step(u)
        if setup.void:
            reason = setup.void_reason
            break
        if _unstable(cmd):
            reason = f"unstable: desired displacement {cmd:.3g} m at step {i}"
            break
        if reached and i == n - 1:
            break
        j += 1
    arr = _arrays(rec)
    counters = {"pace": pace, "extrapolated": g.extrapolated_ticks, "held": g.held_ticks, **clock.monitor.summary()}
    return LinkSimResult("continuous", dt, float(numerical.dt), arr["xd"], arr["xm"], arr["fm"], np.array(xh),
                         reason is not None, reason, counters, [e.as_dict() for e in clock.monitor.events],
                         time.perf_counter() - t0)


def continuous_pace(round_trip_s: float, step_s: float, dt: float, extrapolation_limit: float = 0.6,
                    compute_s: float = 0.0) -> int:
    """Actuator periods per numerical step so that a target asked for at the end of one step
    arrives within the extrapolation limit of the next: ``ceil((rtt + compute) / (limit dt))``,
    and at least real time (``step_s / dt``)."""
    real_time = int(round(step_s / dt))
    if extrapolation_limit <= 0:
        return max(real_time, int(math.ceil((round_trip_s + compute_s) / dt)) + 1)
    return max(real_time, int(math.ceil((round_trip_s + compute_s) / (extrapolation_limit * dt))))
