"""The experimental site's interlocks: what stands between a target and a hydraulic actuator.

A lab does not trust the numbers that arrive over a link, nor a hybrid loop to stay stable.  The
safety layers of a distributed test, from the wire to the device:

1. *Site level* (:class:`SafetySupervisor`): every target is checked before it reaches the
   controller (stroke, velocity, acceleration, increment per step:
   :class:`rths.sites.loop.hybrid.TargetLimits`), and every measurement after its step (the measured
   force against the force limit).  A rejected target stops the test with the reason; the
   actuator never sees it.
2. *Online stability* (the same supervisor): the energy the hybrid interface creates, from the
   measured force and displacement, every step (:class:`rths.analysis.energy.EnergyIndicator`,
   after Galmez & Fermandois 2020).  A diverging loop is stopped before any limit is reached.
3. *Controller level*: command saturation and rate limits of the outer-loop controllers
   (:mod:`rths.controllers`).
4. *Device level*: the CiA 408 node's own limits and its set-point watchdog, the RPDO1 event
   timer 0x1400.5 (CiA 301, 7.5.2.35), which :func:`arm_device_watchdog` sets for the test: if the
   experimental site dies or freezes, the node enters FAULT_HOLD by itself.

When a test ends for any reason the site makes a *soft stop* (:func:`soft_stop`): while the
actuators are still under closed-loop control (ACTIVE) their set-point is ramped from where it is
to the rest position at a bounded velocity, then they are put in HOLD (NMT pre-operational: the
node keeps closed-loop control on its hold set-point).  After a device fault (a limit tripped at
the node: FAULT_HOLD) nothing moves automatically: the actuators are held where they stopped,
and the lab inspects the specimen before anyone moves it.  If the experimental site itself is
dead, only the device watchdog acts: the node holds in FAULT_HOLD, and the lab must reset it at
the controller (or cut the hydraulic pressure) before the specimen may be touched.

References
----------
.. [1] C. Galmez and G. Fermandois, "Online stability analysis for real-time hybrid simulation
   testing", Frontiers in Built Environment 6:134, 2020.
.. [2] CiA 301, "CANopen application layer and communication profile", v4.2, 2011 (RPDO event
   timer); CiA 408, "Device profile fluid power technology", v2.0, 2015 (HOLD, FAULT_HOLD).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from rths.analysis.energy import EnergyIndicator
from rths.seams import NO_DEADLINE
from rths.sites.lab.can_setup import CanSetup
from rths.sites.loop.hybrid import TargetLimits

__all__ = ["SafetySupervisor", "soft_stop", "arm_device_watchdog", "device_watchdog_ms", "RestRamp",
           "RecorderWatch", "DEFAULT_REST_VELOCITY"]

#: velocity of the ramp to rest after a soft abort (m/s): 7 mm of stroke in 0.7 s
DEFAULT_REST_VELOCITY = 0.01
#: time at the rest set-point before HOLD (s), for the actuator to settle
SETTLE_S = 0.1


def device_watchdog_ms(period: float, realtime: bool, override_ms: float | None = None) -> int:
    """The RPDO1 event timer (ms) the experimental site arms for a test.

    Real time: 20 periods, at least 50 ms (this 2-core machine stalls a spinning process for up to
    7.5 ms, ``bench/vm_wakeup.py``; a watchdog that trips on a stall voids good tests).  Lockstep:
    1 s: a set-point comes when a step is ready, and the numerical step over the link takes
    milliseconds that a loaded machine stretches to hundreds; the site itself declares the link
    silent after ``sites.link_timeout_s``, the device a second after its site died.
    """
    if override_ms is not None:
        return int(round(override_ms))
    if realtime and period > 0:
        return int(math.ceil(max(20 * period, 0.05) * 1e3))
    return 1000


def arm_device_watchdog(setup, milliseconds: int) -> bool:
    """Set the RPDO1 event timer (0x1400.5) of every CAN node of ``setup``; False if it has none.

    The node arms it from the first set-point in ACTIVE and enters FAULT_HOLD (with EMCY 0x8250)
    when set-points stop for longer.  ``0`` disarms it.  A PDO parameter changes only outside
    OPERATIONAL (CiA 301), so the nodes are put in HOLD first (NMT pre-operational).

    Raises
    ------
    ProtocolError
        A node refused it (a lab does not start a test whose device watchdog is off).
    """
    if not isinstance(setup, CanSetup):   # an emulated setup: its physics lives and dies with this process
        return False
    master = setup.master
    from rths.bus.canopen_proto import Obj
    from rths.errors import ProtocolError

    master.halt()
    for nid in master.node_ids:
        try:
            master.sdo_write(nid, Obj.RPDO1_EVENT_TIMER, int(milliseconds))
        except Exception as exc:  # noqa: BLE001 - canopen's SDO errors are not ours: one line
            raise ProtocolError(f"node {nid} refused its set-point watchdog 0x1400.5 = {milliseconds} ms: {exc}") from None
    return True


class RecorderWatch:
    """Is the site's recorder still writing?  A lab does not go on with a test it cannot record.

    :meth:`check` is cheap (called every few hundred steps from the loop): the writer thread
    must be alive, and while messages wait it must have written some within ``stall_s``.
    """

    def __init__(self, recorder, stall_s: float = 1.0) -> None:
        self.recorder = recorder
        self.stall_s = float(stall_s)
        self._written = recorder.written
        self._since = time.monotonic()
        self._checked = False

    def check(self, k: int) -> str | None:
        """None while the recorder works, else why the test must stop.

        A stall counts from the first check that finds messages waiting, not from when the
        watch was made: a lab that accepted a test may wait minutes for the other labs to accept
        it (their identification), with nothing to write.
        """
        rec = self.recorder
        if not rec.alive:
            return f"the {rec.site} site's recorder stopped at step {k} (its writer is gone)"
        now = time.monotonic()
        if rec.written != self._written or not rec.waiting or not self._checked:
            self._written, self._since, self._checked = rec.written, now, True
            return None
        if now - self._since > self.stall_s:
            return (f"the {rec.site} site's recorder wrote nothing for {now - self._since:.1f} s at step {k} "
                    f"({rec.waiting} messages waiting)")
        return None


class SafetySupervisor:
    """Site-level interlocks and the online stability indicator in front of a ``LocalSite``.

    An :class:`~rths.seams.ExperimentalSite` itself: :class:`~rths.sites.distributed.actor.ActorSite`
    serves it in place of the ``LocalSite`` it wraps.  Once it has tripped, no further target
    reaches the controller and no further step is executed (``get_daq`` returns the last
    measurement); ``void`` is True and :attr:`trip_reason` says why.

    Parameters
    ----------
    local : rths.sites.loop.local.LocalSite
    limits : TargetLimits
        The lab's bounds on targets (and, ``force``, on the measured force).
    energy : EnergyIndicator, optional
        Fed every step with the trial and the measurement at the start of the step (the hybrid
        loop's convention, :mod:`rths.sites.loop.hybrid`); None: not monitored.
    watchdog_ms : int
        The device watchdog armed at every :meth:`reset` (0: left off).
    """

    def __init__(self, local, limits: TargetLimits, energy: EnergyIndicator | None = None, *,
                 watchdog_ms: int = 0) -> None:
        self.local = local
        self.limits = limits
        self.energy = energy
        self.watchdog_ms = int(watchdog_ms)
        self.n_actuators = local.n_actuators
        self.watchdog_armed = False
        self._constructed = False
        self.reset()
        self._constructed = True

    # ------------------------------------------------------------------ delegation
    @property
    def setup(self):
        return self.local.setup

    @property
    def controller(self):
        return self.local.controller

    @property
    def command(self):
        return self.local.command

    @property
    def auxiliary(self):
        """The auxiliary command in force at the last executed step (the supervised site's)."""
        return self.local.auxiliary

    @property
    def late(self) -> bool:
        return self.local.late

    @property
    def latency(self) -> float:
        return self.local.latency

    def truth(self):
        return self.local.truth()

    @property
    def void(self) -> bool:
        return self.tripped or bool(self.local.void)

    @property
    def void_reason(self) -> str | None:
        return self.trip_reason if self.tripped else self.local.void_reason

    def close(self) -> None:
        self.local.close()

    def bridge(self, targets) -> None:
        """:meth:`rths.sites.loop.local.LocalSite.bridge` (nothing once tripped)."""
        if not self.tripped:
            self.local.bridge(targets)

    # ------------------------------------------------------------------ the step
    def reset(self, period: float = 0.0) -> None:
        """Reset the site, the indicator and the trip; arm the device watchdog for the test."""
        constructing = not self._constructed
        if self.watchdog_ms and not constructing:   # for the test, before the nodes start again
            self.watchdog_armed = arm_device_watchdog(self.local.setup, self.watchdog_ms)
        if not constructing:   # on construction the LocalSite has just reset itself
            self.local.reset(period)
        if self.energy is not None:
            self.energy.reset()
        self.tripped = False
        self.trip_reason: str | None = None
        self.trip_kind: str | None = None
        self.trip_step: int | None = None
        self._trials: dict[int, object] = {}
        self._previous = None
        zero = 0.0 if self.n_actuators == 1 else np.zeros(self.n_actuators)
        self._xm = self._fm = zero

    def set_trial(self, k: int, xd, vd=None, ad=None, aux=None) -> None:
        if self.tripped:
            return
        reason = self.limits.check(k, xd, vd, ad, self._previous)
        if reason is not None:
            self._trip("target", k, f"experimental site: {reason}")
            return
        self._previous = xd
        self._trials[k] = xd
        self.local.set_trial(k, xd, vd, ad, aux)

    def get_daq(self, k: int, deadline: float = NO_DEADLINE):
        if self.tripped:
            return self._xm, self._fm       # nothing more is executed
        xd = self._trials.pop(k)
        xm_start, fm_start = self._xm, self._fm
        xm, fm = self.local.get_daq(k, deadline)
        self._xm, self._fm = xm, fm
        if self.local.void:
            return xm, fm
        reason = self.limits.check_force(k, fm)
        if reason is not None:
            self._trip("force", k, f"experimental site: {reason}")
        elif self.energy is not None and self.energy.update(k, xd, xm_start, fm_start).fired:
            self._trip("energy", k, f"experimental site: {self.energy.reason}")
        return xm, fm

    def _trip(self, kind: str, k: int, reason: str) -> None:
        self.tripped = True
        self.trip_kind, self.trip_step, self.trip_reason = kind, k, reason


# ---------------------------------------------------------------------------------------------
# the soft stop: a ramp to rest, then HOLD
# ---------------------------------------------------------------------------------------------
@dataclass
class RestRamp:
    """What the ramp to rest did."""

    ramped: bool
    start_m: list
    final_m: list
    steps: int
    velocity_mps: float
    why_not: str | None = None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _active(setup) -> bool:
    """The actuators are still under closed-loop control on the bus set-point (no device fault)."""
    if setup.void:
        return False
    if not isinstance(setup, CanSetup):
        return True
    master = setup.master
    from rths.bus.canopen_proto import DeviceState, Obj, status_state

    return all(status_state(master.sdo_read(nid, Obj.STATUS_WORD)) == DeviceState.ACTIVE for nid in master.node_ids)


def _ramp(setup, start, velocity: float, dt: float, n_act: int) -> tuple[int, object]:
    """Set-points from ``start`` to 0, at most ``velocity * dt`` apart, one per period, paced by
    the wall clock (the real actuator moves in real time whatever the test's mode)."""
    start = np.atleast_1d(np.asarray(start, dtype=float))
    n = int(math.ceil(float(np.max(np.abs(start))) / (velocity * dt))) if np.any(start) else 0
    xm = start
    t_next = time.monotonic()
    for i in range(1, n + 1):
        cmd = start * (1.0 - i / n)
        xm, _ = setup.step(float(cmd[0]) if n_act == 1 else cmd)
        if setup.void:
            return i, xm
        t_next += dt
        pause = t_next - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    if n:   # at rest while the actuator settles (the benchmark plant lags about 25 ms)
        for _ in range(int(math.ceil(SETTLE_S / dt))):
            xm, _ = setup.step(0.0 if n_act == 1 else np.zeros(n_act))
            t_next += dt
            pause = t_next - time.monotonic()
            if pause > 0:
                time.sleep(pause)
    return n, xm


def soft_stop(site, *, velocity: float = DEFAULT_REST_VELOCITY, dt: float) -> tuple[str, RestRamp]:
    """End of a test: ramp the actuators to rest (if still ACTIVE), then HOLD.

    Parameters
    ----------
    site : SafetySupervisor or LocalSite
        Its ``setup`` and last ``command``.
    velocity : float
        Largest set-point velocity of the ramp (m/s).
    dt : float
        The lab's period (s): one set-point per period.

    Returns
    -------
    (str, RestRamp)
        The device state the actuators reached (``"HOLD"``, or ``"unknown (...)"`` when the
        devices do not answer) and what the ramp did.
    """
    setup = site.setup
    n_act = site.n_actuators
    start = site.command if site.command is not None else 0.0
    start_l = np.atleast_1d(np.asarray(start, dtype=float)).tolist()
    ramp = RestRamp(False, start_l, start_l, 0, velocity)
    try:
        if not _active(setup):
            ramp.why_not = ("a device fault (FAULT_HOLD): held where it stopped; inspect the specimen, then reset "
                            "the node and move it to rest by hand" if setup.void
                            else "the actuators were not ACTIVE")
        else:
            steps, xm = _ramp(setup, start, velocity, dt, n_act)
            ramp.ramped, ramp.steps = True, steps
            ramp.final_m = np.atleast_1d(np.asarray(xm, dtype=float)).tolist()
    except Exception as exc:  # noqa: BLE001 - a dead node raises canopen's own errors: the stop must go on
        ramp.why_not = f"the ramp failed: {exc}"
    try:
        state = setup.hold()
    except Exception as exc:  # noqa: BLE001 - likewise: report the state as unknown, never crash
        state = f"unknown ({type(exc).__name__}: {exc})"
    if not state.startswith("unknown"):
        try:
            arm_device_watchdog(setup, 0)
        except Exception:  # noqa: BLE001 - disarming is housekeeping after the test
            pass
    return state, ramp
