"""Fault injection for dry runs: ``rths run --inject SCENARIO@SECONDS``.

A lab proves that a test stops safely by breaking it on purpose before the specimen is real.  Each
scenario acts on the real parts of a run (processes, the zenoh link, the CAN bus), never on the
emulator's physics:

==================  ===============================================================================
scenario            what is done, ``SECONDS`` after the test started running
==================  ===============================================================================
``kill:SITE``       SIGKILL to the process of ``SITE`` (``numerical``, ``experimental``, ``emulator``)
``stop:SITE``       SIGSTOP to it (continued after the run, so that it can be ended)
``kill:recorder``   the experimental site's recorder process gets SIGKILL
``stop:recorder``   the same process gets SIGSTOP (it writes nothing) until the site closes it
``cut:link``        the link between the numerical and the experimental site is cut for
                    :data:`CUT_S` (connections reset), then restored
``spike:link``      the link stalls for :data:`SPIKE_S` (data held, then delivered: a delay spike
                    beyond the step); ``spike:link@30/20ms`` (and ``cut:link@30/2s``) set how long
``can:drop``        the emulator host drops its TPDOs for :data:`DROP_S` (lost frames; SIGUSR1 to
                    the emulator process, :mod:`rths.emulator.host`)
``can:corrupt``     a participant on the bus sends frames on the nodes' TPDO identifiers with wrong
                    lengths and garbage, and frames on identifiers nobody uses
``can:flood``       the same participant floods the bus with :data:`FLOOD_FRAMES` high-priority frames
``can:reboot``      NMT *reset node* to the nodes: they reboot (boot-up message mid-test)
``can:silence``     the nodes' heartbeat producer (0x1017) set to 0 by SDO: a missing heartbeat
``diverge``         the experimental site's controller delays its command by :data:`DIVERGE_DELAY_S`
                    (on a stiffness specimen a delay is negative damping, Horiuchi et al. 1999): the
                    hybrid loop diverges and the energy indicator must stop it
==================  ===============================================================================

In a test with several labs each scenario but ``kill:numerical`` and ``stop:numerical`` names the
lab it strikes: ``kill:experimental.B``, ``stop:emulator.B``, ``cut:link:B`` (the link between the
numerical site and lab B), ``can:drop:B`` (lab B's bus), ``diverge:B``, ``kill:recorder:B``.

Each site's recorder is a child process of the site (:class:`rths.sites.recording.recorder.ProcessRecorder`):
``kill:recorder`` and ``stop:recorder`` signal it (a coordinator ``inject`` command the
experimental site carries out, since only the site knows its child).  Each site watches its recorder
(:class:`rths.sites.lab.safety.RecorderWatch`) and aborts the test when it died or stalled (a lab does
not go on with a test it cannot record); what it wrote before stays readable, and a killed site's
file is read back up to its last complete chunk (:func:`rths.analysis.recording.read_recording`).

References
----------
.. [1] M. Horiuchi, M. Inoue, T. Konno and Y. Namita, "Real-time hybrid experimental system with
   actuator delay compensation and its application to a piping system with energy absorber",
   Earthquake Eng. Struct. Dyn. 28(10), 1121-1141, 1999.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from rths.emulator.host import DROP_S
from rths.errors import UserError, did_you_mean

__all__ = ["Injection", "parse_injection", "SCENARIOS", "Injector", "DelayedCommand", "inject_at_site",
           "CanFaultInjector", "device_states"]

log = logging.getLogger(__name__)

SCENARIOS = ("kill:numerical", "kill:experimental", "kill:emulator", "kill:recorder", "stop:numerical",
             "stop:experimental", "stop:emulator", "stop:recorder", "cut:link", "spike:link", "can:drop",
                 "can:corrupt", "can:flood", "can:reboot",
             "can:silence", "diverge")
#: how long ``cut:link`` keeps the link cut (s)
CUT_S = 1.0
#: how long ``spike:link`` stalls the link (s)
SPIKE_S = 0.05
#: frames in a ``can:flood``
FLOOD_FRAMES = 2000
#: the command delay ``diverge`` adds (s): about the benchmark plant's own uncompensated delay
DIVERGE_DELAY_S = 0.025


@dataclass(frozen=True)
class Injection:
    """One scenario at a time after the start of the run (s), at one lab of a test with several."""

    scenario: str
    at_s: float
    duration_s: float | None = None   # cut:link, spike:link: how long (default CUT_S, SPIKE_S)
    lab: str | None = None            # the lab it strikes (experimental.<lab>, its emulator, link, bus)

    @property
    def kind(self) -> str:
        return self.scenario.partition(":")[0]

    @property
    def target(self) -> str:
        return self.scenario.partition(":")[2]

    @property
    def name(self) -> str:
        """The scenario as the user wrote it, with its lab (``kill:experimental.B``, ``can:drop:B``)."""
        if self.lab is None:
            return self.scenario
        return f"{self.scenario}.{self.lab}" if self.kind in ("kill", "stop") and self.target != "recorder" \
            else f"{self.scenario}:{self.lab}"


def _split_lab(scenario: str) -> tuple[str, str | None]:
    """``kill:experimental.B`` -> (``kill:experimental``, ``B``); ``can:drop:B`` -> (``can:drop``, ``B``)."""
    if scenario in SCENARIOS:
        return scenario, None
    for base in sorted(SCENARIOS, key=len, reverse=True):
        rest = scenario[len(base):]
        if scenario.startswith(base) and rest[:1] in (".", ":") and len(rest) > 1 and base != "kill:numerical" \
                and base != "stop:numerical":
            return base, rest[1:]
    return scenario, None


def parse_injection(text: str) -> Injection:
    """``SCENARIO[LAB]@SECONDS[/DURATION]`` (``kill:numerical@2.5``, ``spike:link@30/20ms``).

    ``DURATION`` (``ms`` or ``s``) applies to the link's faults, ``cut:link`` and ``spike:link``
    (defaults :data:`CUT_S`, :data:`SPIKE_S`).  In a test with several labs a scenario names the
    lab it strikes: ``kill:experimental.B``, ``stop:emulator.B``, ``cut:link:B``, ``can:drop:B``,
    ``diverge:B``, ``kill:recorder:B``.  A :class:`UserError` names what is wrong.
    """
    scenario, at, when = text.partition("@")
    scenario, lab = _split_lab(scenario.strip())
    if scenario not in SCENARIOS:
        raise UserError(f"--inject {text}: unknown scenario {scenario!r}{did_you_mean(scenario, SCENARIOS)}; "
                        f"choose one of: {', '.join(SCENARIOS)} "
                        "(with several labs add the lab: kill:experimental.B, can:drop:B)")
    if not at:
        raise UserError(f"--inject {text}: give the time too, SCENARIO@SECONDS (e.g. {scenario}@2)")
    seconds, slash, duration = when.partition("/")
    try:
        t = float(seconds)
    except ValueError:
        raise UserError(f"--inject {text}: {seconds!r} is not a number of seconds") from None
    if not (math.isfinite(t) and t >= 0):
        raise UserError(f"--inject {text}: give a time >= 0 seconds after the test starts running")
    if not slash:
        return Injection(scenario, t, lab=lab)
    if scenario not in ("cut:link", "spike:link"):
        raise UserError(f"--inject {text}: only cut:link and spike:link take a duration (/20ms); "
                        f"{scenario} has none")
    return Injection(scenario, t, _duration(text, duration), lab=lab)


def _duration(text: str, value: str) -> float:
    v = value.strip().lower()
    scale = 1e-3 if v.endswith("ms") else 1.0
    number = v[:-2] if v.endswith("ms") else v[:-1] if v.endswith("s") else v
    try:
        d = float(number) * scale
    except ValueError:
        d = math.nan
    if not (math.isfinite(d) and d > 0):
        raise UserError(f"--inject {text}: the duration {value!r} is not a positive time; write it as 20ms or 1.5s")
    return d


# ---------------------------------------------------------------------------------------------
# diverge: at the experimental site
# ---------------------------------------------------------------------------------------------
class DelayedCommand:
    """A controller whose commands leave ``steps`` samples late (a diverging loop made on purpose).

    The wrapped controller runs as before; its command of step ``k`` is applied at ``k + steps``
    (the first ``steps`` commands repeat the last command before the injection).
    """

    def __init__(self, inner, steps: int, last=0.0) -> None:
        self.inner = inner
        self.uses_trial_derivatives = inner.uses_trial_derivatives
        self.steps = int(steps)
        self._queue: deque = deque([last] * self.steps)

    def reset(self) -> None:
        self.inner.reset()

    def step(self, *args):
        self._queue.append(self.inner.step(*args))
        return self._queue.popleft()

    def __getattr__(self, name):   # internals, names, options: those of the wrapped controller
        return getattr(self.inner, name)


def inject_at_site(actor, body: dict, k: int) -> None:
    """The experimental site's part of a scenario (a coordinator ``inject`` command)."""
    scenario = body.get("scenario")
    if scenario in ("kill:recorder", "stop:recorder"):
        if actor.recorder is not None:
            log.warning("fault injection: %s at step %d", scenario, k)
            actor.recorder.inject_fault(scenario.partition(":")[0])
        return
    if scenario != "diverge":
        return
    local = actor.local.local   # the LocalSite behind the safety supervisor
    steps = max(1, int(round(DIVERGE_DELAY_S / actor.dt)))
    local.controller = DelayedCommand(local.controller, steps, local.command if local.command is not None else 0.0)
    log.warning("fault injection: the controller's command is delayed %d steps from step %d", steps, k)
    if actor.recorder is not None:
        actor.recorder.log_event("warning", f"fault injected: diverge (command delayed {steps} steps)", k=k,
                                 name="fault-injection")


# ---------------------------------------------------------------------------------------------
# CAN: a participant on the bus
# ---------------------------------------------------------------------------------------------
class CanFaultInjector:
    """A participant on the test's CAN bus that misbehaves on purpose (and reads device states).

    Parameters
    ----------
    url : str
        The test's bus URL (``udp:GROUP@PORT`` on an interface-local group, ``socketcan:...``).
    node_ids : list of int
    """

    def __init__(self, url: str, node_ids) -> None:
        from rths.bus.can import open_bus
        from rths.bus.canopen_master import CanMaster

        self.bus = open_bus(url)
        self.node_ids = list(node_ids)
        self.master = CanMaster(self.bus, self.node_ids, sdo_timeout=0.5)

    def close(self) -> None:
        try:
            self.master.close()
        finally:
            self.bus.shutdown()

    def _send(self, cob: int, data: bytes) -> None:
        import can

        self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))

    def corrupt(self) -> int:
        """Wrong lengths and garbage on the TPDO identifiers, and identifiers nobody uses."""
        from rths.bus.canopen_proto import EMCY_BASE, HEARTBEAT_BASE, TPDO_BASE

        sent = 0
        for nid in self.node_ids:
            for cob in (TPDO_BASE[0] + nid, TPDO_BASE[1] + nid):
                for data in (b"", b"\x01", b"\xff" * 3, b"\xa5" * 8):
                    self._send(cob, data)
                    sent += 1
            for cob, data in ((HEARTBEAT_BASE + nid, b"\x05\x05"), (EMCY_BASE + nid, b"\x00"), (0x7E5, b"\x13" * 8),
                              (0x6FF, b"garbage!")):
                self._send(cob, data)
                sent += 1
        return sent

    def flood(self, frames: int = FLOOD_FRAMES) -> int:
        """A burst of high-priority frames (identifier 0x001: no CANopen service uses it)."""
        for i in range(frames):
            self._send(0x001, bytes((i & 0xFF,)) * 8)
        return frames

    def reboot(self) -> None:
        """NMT reset node: every node reboots and sends its boot-up message."""
        from rths.bus.canopen_proto import NMT_ID, NmtCommand, encode_nmt

        for nid in self.node_ids:
            self._send(NMT_ID, encode_nmt(NmtCommand.RESET_NODE, nid))

    def silence(self) -> None:
        """Heartbeat producer time 0x1017 = 0 on every node (by SDO): the heartbeat stops."""
        from rths.bus.canopen_proto import Obj

        for nid in self.node_ids:
            self.master.sdo_write(nid, Obj.HEARTBEAT_TIME, 0)

    def states(self) -> dict[int, str]:
        """Each node's CiA 408 device state (status word 0x6041 by SDO), or why it is unknown."""
        return device_states(self.master)


def device_states(master) -> dict[int, str]:
    """``{node id: device state name}`` read by SDO through ``master`` (``"no answer"`` if silent)."""
    from rths.bus.canopen_proto import Obj, status_state

    out = {}
    for nid in master.node_ids:
        try:
            out[nid] = status_state(master.sdo_read(nid, Obj.STATUS_WORD)).name
        except Exception as exc:  # noqa: BLE001 - a dead node is a result here, not an error
            out[nid] = f"no answer ({type(exc).__name__})"
    return out


# ---------------------------------------------------------------------------------------------
# the injector of rths run
# ---------------------------------------------------------------------------------------------
@dataclass
class Injector:
    """Carries out one :class:`Injection` during a run (a thread of ``rths run``).

    Parameters
    ----------
    injection : Injection
    procs : dict
        ``{name: subprocess.Popen}`` of the run.
    coordinator : rths.sites.distributed.coordinator.Coordinator
        Its ``start`` event starts the clock; ``inject`` commands go through it.
    relay : rths.sites.distributed.wan.TcpRelay, optional
        The link between the numerical site and the lab the injection strikes (``cut:link``,
        ``spike:link``).
    bus_url, node_ids
        That lab's CAN bus (``can:*``).
    """

    injection: Injection
    procs: dict
    coordinator: object
    relay: object = None
    bus_url: str | None = None
    node_ids: list = field(default_factory=lambda: [1])
    injected_at: float | None = None      # coordinator clock (s since its start)
    injected_unix: float | None = None    # wall clock, to place the fault on the lab's clock
    detail: str | None = None
    error: str | None = None
    stopped: list = field(default_factory=list)

    def start(self) -> Injector:
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rths-inject", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop waiting; continue what was stopped (so the run can end it)."""
        self._done.set()
        self._thread.join(5.0)
        for proc in self.stopped:
            try:
                os.kill(proc.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass

    def _started_at(self) -> float | None:
        for t, site, state, _ in list(self.coordinator.outcome.events):
            if site == "coordinator" and state == "start":
                return t
        return None

    def _run(self) -> None:
        while (t0 := self._started_at()) is None:
            if self._done.wait(0.05):
                return
        wait = t0 + self.injection.at_s - self.coordinator.elapsed()
        if wait > 0 and self._done.wait(wait):
            return
        try:
            self.detail = self._act()
            self.injected_at = self.coordinator.elapsed()
            self.injected_unix = time.time()
            self.coordinator.note("injector", "injected", f"{self.injection.scenario}: {self.detail}",
                                  at=self.injected_at)
        except Exception as exc:  # noqa: BLE001 - reported in the summary, the run goes on
            self.error = f"{type(exc).__name__}: {exc}"
            log.warning("fault injection %s failed: %s", self.injection.scenario, self.error)

    def _act(self) -> str:
        inj = self.injection
        kind, target = inj.kind, inj.target
        site = "experimental" if inj.lab is None else f"experimental.{inj.lab}"
        if target == "recorder":
            self.coordinator.command("inject", scenario=inj.scenario, site=site)
            return f"the {site} site's recorder " + ("ends" if kind == "kill" else "stalls")
        if kind in ("kill", "stop"):
            if inj.lab is not None:
                target = f"{target}.{inj.lab}"
            proc = self.procs.get(target)
            if proc is None:
                raise UserError(f"--inject {inj.scenario}: this run has no {target} process "
                                f"(it has {', '.join(self.procs) or 'none'})")
            if kind == "kill":
                os.kill(proc.pid, signal.SIGKILL)
                return f"SIGKILL to pid {proc.pid}"
            os.kill(proc.pid, signal.SIGSTOP)
            self.stopped.append(proc)
            return f"SIGSTOP to pid {proc.pid}"
        if kind == "cut":
            d = inj.duration_s or CUT_S
            self.relay.cut("reset", duration_s=d)
            return f"link cut for {d:g} s, then restored"
        if kind == "spike":
            d = inj.duration_s or SPIKE_S
            self.relay.cut("stall", duration_s=d)
            return f"link stalled {d * 1e3:g} ms"
        if kind == "diverge":
            self.coordinator.command("inject", scenario="diverge", site=site)
            return f"the {site} site's command delayed {DIVERGE_DELAY_S * 1e3:g} ms"
        if target == "drop":
            proc = self.procs.get("emulator" if inj.lab is None else f"emulator.{inj.lab}")
            if proc is None:
                raise UserError("--inject can:drop: this run starts no emulator process (experimental.emulator)")
            os.kill(proc.pid, signal.SIGUSR1)
            return f"the emulator drops its TPDOs for {DROP_S * 1e3:g} ms"
        injector = CanFaultInjector(self.bus_url, self.node_ids)
        try:
            if target == "corrupt":
                return f"{injector.corrupt()} malformed and unknown frames"
            if target == "flood":
                return f"{injector.flood()} frames on 0x001"
            if target == "reboot":
                injector.reboot()
                return "NMT reset node"
            injector.silence()
            return "heartbeat producer 0x1017 = 0"
        finally:
            injector.close()


def wait_until(predicate, timeout: float, step: float = 0.05) -> bool:
    """Sleep-poll ``predicate`` until true or ``timeout`` (s); never spins."""
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            return False
        time.sleep(step)
    return True
