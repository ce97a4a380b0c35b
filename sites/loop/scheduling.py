"""Real-time scheduling of a site's loop thread: SCHED_FIFO, locked memory, a CPU plan, a watchdog.

What real-time control stacks do (ros2_control, EtherLab, OROCOS): the loop runs on a thread of
its own at a fixed real-time priority; the rest of the process (zenoh's I/O runtime, the
recorder's feeder, callbacks) stays at normal priority; memory is locked and the loop's buffers
are allocated and touched before the first step; the CPUs are kept out of deep idle states while
the test runs.  :class:`LoopScheduling` does all of it for the calling thread, for as long as a
``with`` block lasts, and says what it got (:class:`Grant`).

- **Policy**: ``SCHED_FIFO | SCHED_RESET_ON_FORK`` at the site's priority.  A new thread inherits
  its creator's policy on Linux; with ``SCHED_RESET_ON_FORK`` every thread or process the loop
  thread starts (a zenoh runtime thread spawned lazily, a recorder process) begins at normal
  priority instead, so only the loop itself is real time (checked with ``chrt -p TID`` in the
  tests).  The order (``DEFAULT_PRIORITIES``): the emulator's CAN nodes and the lab's loop highest
  (the actuator's clock), then the numerical site; zenoh's and the recorders' threads normal.
- **Not allowed** (not root, no ``CAP_SYS_NICE``, ``RLIMIT_RTPRIO`` 0): one line says so and how
  to allow it (:func:`how_to_allow`); the loop runs at normal priority (``mode = "auto"``), or the
  test is refused before it starts (``mode = "fifo"``).
- **Memory**: ``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)``: what is resident stays
  resident, and what is touched later is locked as it is touched (``MCL_ONFAULT``, Linux 4.4: the
  8 MiB stacks of zenoh's threads are not populated whole); the loops allocate their per-step
  buffers and touch them before the first step (:class:`rths.sites.loop.hybrid.StepSeries`).
- **Idle states**: ``/dev/cpu_dma_latency`` held at 0 while the test runs (a 4-byte 0 written,
  the file kept open): a waking CPU needs no exit from a deep C-state.
- **CPUs** (:func:`cpu_plan`): on 2 cores the lab's loop and the emulator's nodes share CPU 1
  (they take turns within a cycle: SYNC, physics, TPDOs) and the numerical site's loop has CPU 0;
  with more cores each loop has its own and CPU 0 is left to everything else.  Only the loop
  thread is pinned; the other threads of the process may run anywhere.
- **Watchdog**: this kernel has no real-time throttling (``sched_rt_runtime_us`` equals the
  period), so a SCHED_FIFO thread that never blocks owns its core for good.  A watchdog thread at
  the top priority samples the loop thread's CPU time; a loop that ran more than ``busy_limit`` of
  a core over ``window_s`` is put back to normal priority, and the grant says when and why.

References
----------
.. [1] Linux ``sched(7)``, ``mlockall(2)``, PM QoS ``/dev/cpu_dma_latency``
   (Documentation/power/pm_qos_interface.rst).
.. [2] ros2_control, "realtime_tools" (``configure_sched_fifo``, ``lock_memory``); the EtherLab
   and OROCOS RTT guidelines for a real-time thread.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import logging
import os
import resource
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Literal

__all__ = ["Grant", "LoopScheduling", "SchedulingPlan", "scheduling_plan", "cpu_plan", "fifo_allowed", "how_to_allow",
           "thread_policy", "set_threads_policy", "DEFAULT_PRIORITIES", "WATCHDOG_PRIORITY"]

log = logging.getLogger(__name__)

Mode = Literal["auto", "fifo", "off"]

#: SCHED_FIFO priority of each site's loop thread (1..99): the actuator's side first
DEFAULT_PRIORITIES: dict[str, int] = {"emulator": 82, "experimental": 80, "numerical": 70}
#: the watchdog that demotes a loop thread which stops blocking: above every loop
WATCHDOG_PRIORITY = 90

_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4


@dataclass(frozen=True)
class SchedulingPlan:
    """What a site asks for its loop thread (the test's ``[realtime]`` section, for one site).

    Parameters
    ----------
    mode : {"auto", "fifo", "off"}
        ``auto``: SCHED_FIFO where allowed, else normal priority with one line saying why;
        ``fifo``: SCHED_FIFO or an error; ``off``: normal priority.
    priority : int
        SCHED_FIFO priority, 1..99.
    cpus : tuple of int or None
        CPUs the loop thread is pinned to (None: not pinned).
    mlock : bool
        Lock the process's memory.
    dma_latency : bool
        Hold ``/dev/cpu_dma_latency`` at 0 while the loop runs.
    busy_limit, window_s : float
        The watchdog's bound: a FIFO loop thread that ran more than ``busy_limit`` of a core over
        ``window_s`` seconds is demoted to normal priority.
    helper_priority : int
        SCHED_FIFO priority of the process's helper threads while the loop runs: zenoh's runtime
        threads (found by name) and those :class:`LoopScheduling` is given (a recorder's feeder);
        0 leaves them at normal priority.  Below the loop's: they carry its messages, and at
        normal priority a machine's other work delays them (and the interpreter lock one of
        them holds).
    off_reason : str
        What the grant says when ``mode`` is ``off``.
    """

    mode: Mode = "auto"
    priority: int = 70
    cpus: tuple[int, ...] | None = None
    mlock: bool = True
    dma_latency: bool = True
    busy_limit: float = 0.9
    window_s: float = 2.0
    helper_priority: int = 0
    off_reason: str = 'real-time scheduling off (realtime.mode = "off")'

    def __post_init__(self) -> None:
        if self.mode not in ("auto", "fifo", "off"):
            raise ValueError(f"realtime.mode must be auto, fifo or off, got {self.mode!r}")
        if not 1 <= int(self.priority) <= 99:
            raise ValueError(f"realtime priority must be 1..99 (SCHED_FIFO), got {self.priority!r}")
        if not 0 <= int(self.helper_priority) < int(self.priority):
            raise ValueError(f"realtime.helper_priority must be 0 (normal) or below the loop's {self.priority}, "
                             f"got {self.helper_priority!r}")
        if not 0 < self.busy_limit <= 1:
            raise ValueError(f"realtime.busy_limit must be a share of a core in (0, 1], got {self.busy_limit!r}")
        if not self.window_s > 0:
            raise ValueError(f"realtime.watchdog_s must be positive seconds, got {self.window_s!r}")

    @property
    def wants_fifo(self) -> bool:
        return self.mode != "off"


@dataclass
class Grant:
    """What a site's loop thread got: the summary's ``"realtime": {site: ...}``."""

    policy: str = "SCHED_OTHER"
    priority: int = 0
    cpus: list[int] | None = None
    mlock: bool = False
    dma_latency: bool = False
    why: str = "real-time scheduling off (realtime.mode = \"off\")"
    demoted: str | None = None       # the watchdog's verdict, when it demoted the loop
    thread: int | None = None        # the loop thread's id (``chrt -p`` it)
    helpers: dict | None = None      # {"threads": n, "priority": p}: helper threads made SCHED_FIFO

    def as_dict(self) -> dict:
        out = {"policy": self.policy, "priority": self.priority, "cpus": self.cpus, "mlock": self.mlock,
               "dma_latency": self.dma_latency, "why": self.why}
        if self.helpers:
            out["helpers"] = self.helpers
        if self.demoted:
            out["demoted"] = self.demoted
        return out


# ---------------------------------------------------------------------------------------------
# what the system allows
# ---------------------------------------------------------------------------------------------
def _cap_sys_nice() -> bool:
    """CAP_SYS_NICE in the effective set (bit 23 of CapEff)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> 23 & 1)
    except OSError:
        pass
    return False


def fifo_allowed(priority: int = 1) -> tuple[bool, str]:
    """Whether this process may use SCHED_FIFO at ``priority``, and why (not)."""
    if not hasattr(os, "SCHED_FIFO"):
        return False, f"SCHED_FIFO does not exist on {sys.platform}"
    if _cap_sys_nice():
        return True, "root" if os.geteuid() == 0 else "CAP_SYS_NICE"
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    if soft == resource.RLIM_INFINITY or soft >= priority:
        return True, f"RLIMIT_RTPRIO {soft}"
    who = "no CAP_SYS_NICE" if os.geteuid() == 0 else "not root, no CAP_SYS_NICE"
    return False, f"{who}, RLIMIT_RTPRIO {soft} < {priority}"


def how_to_allow(priority: int) -> str:
    """One line: how a user allows SCHED_FIFO for rths."""
    exe = os.path.realpath(sys.executable)
    return (f"allow it with `ulimit -r {priority}` in the shell that runs rths (raise the hard limit in "
            f"/etc/security/limits.conf: `{os.environ.get('USER', 'USER')} - rtprio {priority}`), "
            f"or `sudo setcap cap_sys_nice+ep {exe}`")


def thread_policy(tid: int = 0) -> tuple[str, int]:
    """``(policy name, priority)`` of thread ``tid`` (0: the calling thread)."""
    pol = os.sched_getscheduler(tid) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    names = {os.SCHED_OTHER: "SCHED_OTHER", getattr(os, "SCHED_FIFO", -1): "SCHED_FIFO",
             getattr(os, "SCHED_RR", -2): "SCHED_RR", getattr(os, "SCHED_BATCH", -3): "SCHED_BATCH",
             getattr(os, "SCHED_IDLE", -4): "SCHED_IDLE"}
    return names.get(pol, str(pol)), os.sched_getparam(tid).sched_priority


def set_threads_policy(prefixes: tuple[str, ...], priority: int) -> list[int]:
    """SCHED_FIFO at ``priority`` (0: SCHED_OTHER) for this process's threads whose name starts
    with one of ``prefixes`` (zenoh's runtime threads: ``rx-``, ``tx-``, ``net-``, ``app-``,
    ``acc-``); returns their thread ids."""
    done = []
    for name in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{name}/comm") as fh:
                comm = fh.read().strip()
        except OSError:
            continue
        if comm.startswith(prefixes):
            tid = int(name)
            if priority > 0:
                os.sched_setscheduler(tid, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
            else:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            done.append(tid)
    return done


def cpu_plan(site: str, n_cpus: int | None = None) -> tuple[int, ...] | None:
    """The CPUs ``site``'s loop thread is pinned to on a machine with ``n_cpus`` cores.

    - 1 core: nothing pinned.
    - 2 cores: the lab's loop and the emulator's nodes on CPU 1 (within a cycle they take turns:
      the SYNC goes out, the nodes step their physics and answer, the lab reads the TPDOs), the
      numerical site's loop on CPU 0, with whatever else runs (it works while the lab waits for
      its next tick).
    - 3 cores: numerical 1, lab and emulator 2, CPU 0 for the rest (zenoh, recorders).
    - 4 or more: numerical 1, lab 2, emulator 3, CPU 0 for the rest.
    """
    n = (os.cpu_count() or 1) if n_cpus is None else int(n_cpus)
    if n < 2:
        return None
    table = ({"numerical": 0, "experimental": 1, "emulator": 1} if n == 2 else
             {"numerical": 1, "experimental": 2, "emulator": 2} if n == 3 else
             {"numerical": 1, "experimental": 2, "emulator": 3})
    cpu = table.get(site)
    return None if cpu is None else (cpu,)


def scheduling_plan(section, site: str, realtime: bool = True) -> SchedulingPlan:
    """The plan of ``site``'s loop thread from a test's ``[realtime]`` section
    (:class:`rths.config.definition.RealtimeSection`); ``realtime`` False: a lockstep test keeps no
    clock, and its loops run at normal priority."""
    cpus = (cpu_plan(site) if section.cpus == "auto" else None if section.cpus == "none"
            else tuple(section.cpus.get(site, ())) or None)
    priority = int(section.priority[site])
    return SchedulingPlan(mode=section.mode if realtime else "off", priority=priority, cpus=cpus,
                          mlock=section.mlock, dma_latency=section.dma_latency, busy_limit=section.busy_limit,
                          window_s=section.watchdog_s, helper_priority=min(section.helper_priority, priority - 1),
                          off_reason=('real-time scheduling off (realtime.mode = "off")' if realtime else
                                      "lockstep: normal priority (the loop keeps no clock)"))


def _libc():
    name = ctypes.util.find_library("c") or "libc.so.6"
    return ctypes.CDLL(name, use_errno=True)


def _mlockall() -> tuple[bool, str]:
    try:
        libc = _libc()
    except OSError as exc:
        return False, f"no libc: {exc}"
    for flags, what in ((_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT, "current and future pages, on fault"),
                        (_MCL_CURRENT | _MCL_FUTURE, "current and future pages")):
        if libc.mlockall(flags) == 0:
            return True, what
        err = ctypes.get_errno()
        if err != errno.EINVAL:   # EINVAL: a kernel without MCL_ONFAULT; anything else is final
            return False, f"mlockall: {os.strerror(err)}"
    return False, "mlockall: not supported"


def _munlockall() -> None:
    try:
        _libc().munlockall()
    except OSError:
        pass


def _hold_dma_latency():
    """``/dev/cpu_dma_latency`` held at 0 while the returned file is open; (file or None, why)."""
    try:
        fh = open("/dev/cpu_dma_latency", "wb", buffering=0)
    except OSError as exc:
        return None, f"/dev/cpu_dma_latency: {exc.strerror}"
    try:
        fh.write(struct.pack("i", 0))
    except OSError as exc:
        fh.close()
        return None, f"/dev/cpu_dma_latency: {exc.strerror}"
    return fh, ""


# ---------------------------------------------------------------------------------------------
# the watchdog
# ---------------------------------------------------------------------------------------------
class _Watchdog:
    """Demotes a SCHED_FIFO loop thread that ran more than ``busy_limit`` of a core over ``window_s``.

    It runs at :data:`WATCHDOG_PRIORITY` (above every loop, so it runs when a loop owns its core)
    and samples the loop thread's CPU clock four times per window.
    """

    def __init__(self, tid: int, ident: int, busy_limit: float, window_s: float, grant: Grant) -> None:
        self.tid, self.busy_limit, self.window_s, self.grant = tid, busy_limit, window_s, grant
        self._clock = time.pthread_getcpuclockid(ident)
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="rths-rt-watchdog", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(WATCHDOG_PRIORITY))
        except OSError:
            pass   # the loop got FIFO, so this is allowed too; if not, it still watches from below
        samples: list[tuple[float, float]] = []
        step = self.window_s / 4
        while not self._stop.wait(step):
            try:
                cpu = time.clock_gettime(self._clock)
            except OSError:   # the loop thread is gone
                return
            now = time.monotonic()
            samples.append((now, cpu))
            while samples and now - samples[0][0] > self.window_s + 1e-6:
                samples.pop(0)
            if len(samples) < 2 or now - samples[0][0] < self.window_s - step:
                continue
            share = (cpu - samples[0][1]) / (now - samples[0][0])
            if share > self.busy_limit:
                self._demote(share, now)
                return

    def _demote(self, share: float, now: float) -> None:
        try:
            os.sched_setscheduler(self.tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError as exc:
            self.grant.demoted = f"the watchdog could not demote the loop: {exc}"
            return
        self.grant.demoted = (f"demoted to SCHED_OTHER {now - self._t0:.1f} s into the loop: it ran "
                              f"{100 * share:.0f} % of a core over {self.window_s:g} s (limit "
                              f"{100 * self.busy_limit:.0f} %; this kernel has no real-time throttling)")
        self.grant.policy, self.grant.priority = "SCHED_OTHER", 0
        log.warning("real-time watchdog: %s", self.grant.demoted)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2 * self.window_s)


# ---------------------------------------------------------------------------------------------
# the loop's scheduling
# ---------------------------------------------------------------------------------------------
class LoopScheduling:
    """Real-time scheduling for the calling thread while a ``with`` block runs.

    ``with LoopScheduling("numerical", plan) as grant: run_hybrid(...)``: on entry the calling
    thread gets SCHED_FIFO (and its CPUs), the memory is locked, ``/dev/cpu_dma_latency`` is held
    at 0 and the watchdog starts; on exit everything is put back (normal priority, every CPU,
    memory unlocked, the latency request released).  Where the system refuses SCHED_FIFO,
    ``mode = "auto"`` carries on at normal priority and ``grant.why`` says why and how to allow
    it; ``mode = "fifo"`` raises :class:`rths.errors.UserError`.

    Enter it after the site's zenoh session and recorder are open: their threads then stay at
    normal priority (``SCHED_RESET_ON_FORK`` covers the threads started later).
    """

    #: zenoh's runtime threads, by name prefix
    ZENOH_THREADS = ("app-", "acc-", "net-", "rx-", "tx-")

    def __init__(self, site: str, plan: SchedulingPlan, helper_tids: tuple[int, ...] = ()) -> None:
        self.site = site
        self.plan = plan
        self.helper_tids = tuple(int(t) for t in helper_tids if t)
        self.grant = Grant()
        self._helpers: list[int] = []
        self._affinity: set[int] | None = None
        self._dma = None
        self._watchdog: _Watchdog | None = None
        self._fifo = False
        self._locked = False

    def __enter__(self) -> Grant:
        plan, grant = self.plan, self.grant
        grant.thread = threading.get_native_id()
        if not plan.wants_fifo:
            grant.why = plan.off_reason
            return grant
        notes = []
        ok, why = fifo_allowed(plan.priority)
        if ok:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(plan.priority))
                self._fifo = True
            except PermissionError as exc:
                ok, why = False, f"sched_setscheduler: {exc.strerror}"
        if not ok:
            from rths.errors import UserError

            line = f"{self.site}: SCHED_FIFO not allowed ({why}); {how_to_allow(plan.priority)}"
            if plan.mode == "fifo":
                raise UserError(f"realtime.mode = \"fifo\": {line}")
            grant.why = line + "; the loop runs at normal priority"
            log.warning("%s", grant.why)
            return grant
        grant.policy, grant.priority = "SCHED_FIFO", plan.priority
        notes.append(f"SCHED_FIFO {plan.priority} ({why})")
        if plan.cpus:
            try:
                self._affinity = os.sched_getaffinity(0)
                os.sched_setaffinity(0, set(plan.cpus))
                grant.cpus = sorted(plan.cpus)
                notes.append(f"pinned to CPU {','.join(map(str, grant.cpus))}")
            except (OSError, ValueError) as exc:
                self._affinity = None
                notes.append(f"not pinned ({exc})")
        if plan.mlock:
            self._locked, what = _mlockall()
            grant.mlock = self._locked
            notes.append(f"memory locked ({what})" if self._locked else f"memory not locked ({what})")
        if plan.dma_latency:
            self._dma, why_not = _hold_dma_latency()
            grant.dma_latency = self._dma is not None
            notes.append("cpu_dma_latency held at 0" if self._dma is not None else why_not)
        if plan.helper_priority:
            self._helpers = set_threads_policy(self.ZENOH_THREADS, plan.helper_priority)
            for tid in self.helper_tids:
                try:
                    os.sched_setscheduler(tid, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                                          os.sched_param(plan.helper_priority))
                    self._helpers.append(tid)
                except OSError:
                    pass
            grant.helpers = {"threads": len(self._helpers), "priority": plan.helper_priority}
            notes.append(f"{len(self._helpers)} helper threads (zenoh's, the recorder's) SCHED_FIFO "
                         f"{plan.helper_priority}")
        grant.why = "; ".join(notes)
        self._watchdog = _Watchdog(grant.thread, threading.get_ident(), plan.busy_limit, plan.window_s, grant)
        return grant

    def __exit__(self, *exc) -> None:
        if self._watchdog is not None:
            self._watchdog.stop()
            self._watchdog = None
        for tid in self._helpers:
            try:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            except OSError:   # a thread that ended
                pass
        self._helpers = []
        if self._fifo:
            try:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
            self._fifo = False
        if self._affinity is not None:
            try:
                os.sched_setaffinity(0, self._affinity)
            except OSError:
                pass
            self._affinity = None
        if self._locked:
            _munlockall()
            self._locked = False
        if self._dma is not None:
            self._dma.close()
            self._dma = None
