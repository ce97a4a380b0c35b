"""The experimental setup whose transfer system sits behind the CAN wire: ``CanSetup``.

A :class:`CanSetup` is to :class:`~rths.sites.loop.local.LocalSite` what an
:class:`~rths.emulator.setup.EmulatedSetup` is: the setup layer of OpenFresco's vocabulary (the
command goes out, the sensors come back).  Here the command is an RPDO set-point of the CiA 408
nodes (:class:`~rths.bus.canopen_master.CanMaster`), the step is a SYNC, and the measurements are
the TPDOs of that cycle.  :func:`open_can_setup` opens one on a bus URL and, on request, starts
the emulator host behind it (a thread for ``virtual:``, a separate ``rths emulator`` process
otherwise); everything it opened is closed by :meth:`CanSetup.close` in reverse order.

A setup may drive one device besides the actuators: an MR damper's current driver
(:class:`~rths.bus.current_driver.CurrentDriverClient`), whose set-point is the trial's auxiliary
command (:meth:`CanSetup.auxiliary`) and whose actual current is :attr:`CanSetup.current`.
"""

from __future__ import annotations

import logging
import subprocess
import time
from collections.abc import Sequence
from contextlib import ExitStack

import numpy as np

from rths.bus.can import open_bus, parse_bus_url
from rths.bus.canopen_master import CanMaster
from rths.bus.canopen_proto import DeviceState, Emcy, Obj, status_state

__all__ = ["CanSetup", "open_can_setup"]

log = logging.getLogger(__name__)


class CanSetup:
    """An experimental setup whose nodes sit behind the CAN wire.

    The step interface of :class:`~rths.emulator.setup.EmulatedSetup` (``reset()``,
    ``xm, fm = step(ctrl)``, ``void``, ``void_reason``; floats for one node, arrays for several),
    split in its two halves for real time: :meth:`command` (RPDO set-points of the coming cycle)
    and :meth:`measure` (SYNC, then the cycle's TPDOs until a deadline).  ``void`` is set by an
    EMCY fault or a fault state in the status word.  Build it with :func:`open_can_setup`.

    Parameters
    ----------
    master : CanMaster
        The master, nodes booted and checked.
    resources : ExitStack
        What was opened for this setup (bus, emulator thread or process); closed last.
    sensor_replica : EmulatedSetup, optional
        The measurement chain of an emulator this setup started (for :meth:`ideal_sensor_error`).
    emulator_process : subprocess.Popen, optional
        The ``rths emulator`` process this setup started.
    driver : CurrentDriverClient, optional
        An MR damper's current driver on the same bus: :meth:`auxiliary` sends its set-point.
    """

    #: command (RPDO) and measurement (SYNC, TPDOs) are two halves of a step on the wire
    split_step = True
    #: in real time, poll the bus for the TPDOs (a blocked process wakes late on a VM); False
    #: blocks on it instead (a shared machine)
    poll_tpdos = True

    def __init__(self, master: CanMaster, *, resources: ExitStack | None = None, sensor_replica=None,
                 emulator_process: subprocess.Popen | None = None, emulator_host=None, truth: bool = False,
                 driver=None) -> None:
        self.master = master
        self.driver = driver
        self.n_actuators = len(master.node_ids)
        self._resources = resources or ExitStack()
        self._sensor_replica = sensor_replica
        self.emulator_process = emulator_process
        self.emulator_host = emulator_host
        self.void = False
        self.void_reason: str | None = None
        self.k = 0
        self.period = 0.0
        self.late = False
        self._poll = False
        self._closed = False
        self._truth = bool(truth)

    # ------------------------------------------------------------------ life cycle
    def reset(self, period: float = 0.0) -> None:
        """Soft abort, reset the physics (and the noise sequences), then NMT start and ACTIVE.

        ``period`` is the real-time SYNC period the setup will be driven at (declared to the
        nodes in 0x1006, and the TPDOs polled for); 0 for lockstep.
        """
        m = self.master
        m.halt()
        if self.driver is not None:   # zero current (its fail-safe) before the physics is reset
            self.driver.halt()
        first = m.node_ids[0]
        m.sdo_write(first, Obj.RESET_PHYSICS, 1)  # one host-wide physics
        for nid in m.node_ids:
            m.sdo_write(nid, Obj.HOLD_SETPOINT, 0)
        if period != self.period:
            m.declare_period(period)
            self.period = period
        if self._truth and m.true_x is None:
            m.enable_truth()
        self._poll = period > 0 and self.poll_tpdos
        m.start()
        if self.driver is not None:
            self.driver.start()
        self.void, self.void_reason, self.k, self.late = False, None, 0, False
        m.x = [0.0] * self.n_actuators
        m.f = [0.0] * self.n_actuators

    def hold(self) -> str:
        """Soft abort: every node to HOLD (NMT pre-operational); the device state they report."""
        m = self.master
        m.halt()
        if self.driver is not None:
            self.driver.halt()
        states = {status_state(m.sdo_read(nid, Obj.STATUS_WORD)).name for nid in m.node_ids}
        return states.pop() if len(states) == 1 else ",".join(sorted(states))

    def close(self) -> None:
        """Halt the nodes (HOLD), back to lockstep, stop what this setup started, close the bus."""
        if self._closed:
            return
        self._closed = True
        try:
            self.master.halt()
            if self.driver is not None:
                self.driver.halt()
            if self.period:
                self.master.declare_period(0.0)
        except Exception as exc:  # noqa: BLE001 - closing after a failure must not raise again
            log.debug("halting the nodes on close failed: %s", exc)
        self.master.close()
        self._resources.close()

    def __enter__(self) -> CanSetup:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ the step, in two halves
    def command(self, ctrl) -> None:
        """The command (m) of the coming step: RPDO set-points, applied at the next SYNC."""
        self.master.send_commands((ctrl,) if self.n_actuators == 1 else ctrl)

    def measure(self, deadline: float | None = None):
        """SYNC, then this cycle's measurements ``(xm, fm)``.

        ``deadline`` (``time.monotonic()``): in real time, the TPDOs are polled for until then and,
        if they are not all in, the newest values are returned with :attr:`late` set; None
        (lockstep): wait up to the master's ``tpdo_timeout`` and raise ``TimeoutError`` after it.
        """
        m = self.master
        if deadline is None:
            if not m.sync(time.monotonic() + m.tpdo_timeout):
                raise TimeoutError(m.missing_tpdos_message() + self._driver_hint())
            self.late = False
        else:
            self.late = not m.sync(deadline, poll=self._poll)
        self.k += 1
        if not (self.void or self.late):  # a late cycle's status word is the previous one's
            self._check(m.status)
        if self.n_actuators == 1:
            return m.x[0], m.f[0]
        return np.array(m.x), np.array(m.f)

    def step(self, ctrl):
        """Lockstep: command ``ctrl`` (m) for one sample; return the measured ``(xm, fm)``."""
        self.command(ctrl)
        return self.measure()

    def auxiliary(self, aux) -> None:
        """The auxiliary command of the coming step: the MR damper's current set-point ``aux[0]``
        (A), an RPDO to the current driver applied at the next SYNC with the actuator's."""
        values = np.asarray(aux, dtype=float).reshape(-1)
        if self.driver is None:
            raise ValueError(f"this CAN setup drives the actuator nodes {self.master.node_ids} only: the auxiliary "
                             f"command {values.tolist()} has no device; give the emulator a damper "
                             '(plant = "mr_damper") or open_can_setup(driver_node=ID) for a current driver on the bus')
        if values.size != 1:
            raise ValueError(f"the current driver takes one auxiliary command (the current in A), got {values.size}")
        self.driver.send(float(values[0]))

    @property
    def current(self) -> float | None:
        """The damper's actual coil current (A) its driver reported for the last cycle; None without one."""
        return None if self.driver is None else self.driver.actual

    def _driver_hint(self) -> str:
        d = self.driver
        if d is None or d.cycle == self.master.k & 0xFFFF:
            return ""
        return f"; the current driver node {d.node_id} sent no TPDO of it (its last is of cycle {d.cycle})"

    @property
    def latency(self) -> float:
        """Seconds from the last SYNC to its last TPDO (nan if they did not all arrive)."""
        return self.master.latency

    def _check(self, status: list[int]) -> None:
        m = self.master
        if m.fault is not None:
            self.void, self.void_reason = True, f"void at step {self.k}: {m.fault}"
            return
        for nid, word in zip(m.node_ids, status):
            state = status_state(word)
            if state != DeviceState.ACTIVE:
                self.void, self.void_reason = True, f"void at step {self.k}: node {nid} in {state.name}"
                return
        problem = self.driver.problem() if self.driver is not None else None
        if problem is not None:
            self.void, self.void_reason = True, f"void at step {self.k}: {problem}"

    # ------------------------------------------------------------------ what the setup knows
    def truth(self):
        """The emulator's noise-free position from its diagnostic TPDO4, where this setup knows the
        nodes are emulated (it started them, or was told so), with the measured force (the true
        force stays behind the wire); None for real devices."""
        m = self.master
        if m.true_x is None:
            return None
        if self.n_actuators == 1:
            return m.true_x[0], m.f[0]
        return np.array(m.true_x), np.array(m.f)

    def ideal_sensor_error(self, xd) -> np.ndarray | None:
        """The sensor error of an ideal actuator for ``J2_floor``, or None if unknown.

        Known when this setup started the emulator itself with a fixed noise seed: its
        measurement chain (same seed, converters and noise RMS) is rebuilt here
        (:meth:`rths.emulator.setup.EmulatedSetup.ideal_sensor_error`).  Unknown for nodes
        started elsewhere or real devices: their sensor noise is not ours to replay.
        """
        if self._sensor_replica is None:
            return None
        return self._sensor_replica.ideal_sensor_error(xd)

    @property
    def emcy(self) -> list[tuple[int, Emcy, float]]:
        """EMCY messages received: (node id, Emcy, monotonic time)."""
        return self.master.emcy


def open_can_setup(url: str, *, config=None, node_ids: Sequence[int] | None = None,
                   spawn_emulator: bool = True, in_process: bool | None = None,
                   params=None, dt: float | None = None, seed: int | None = None,
                   noise: bool | None = None, quantize: bool | None = None,
                   heartbeat_timeout: float = 0.5, tpdo_timeout: float = 2.0,
                   boot_timeout: float = 30.0, spin: float | None = None,
                   emulator_stderr=None, replica: bool | None = None,
                   driver_node: int | None = None) -> CanSetup:
    """Open a :class:`CanSetup` on the bus ``url``, optionally with its own emulator.

    Parameters
    ----------
    url : str
        Bus URL (:func:`rths.bus.can.open_bus`).
    config : HostConfig, dict, path or None
        Emulator configuration (default: one benchmark node, id 1).
    node_ids : sequence of int, optional
        The nodes to drive (default: those of ``config``).
    spawn_emulator : bool
        Start an emulator host: in a thread of this process for ``virtual:``, as a separate
        ``rths emulator`` process for ``udp:`` and ``socketcan:``.  False: nodes must already
        be on the bus (an emulator started elsewhere, or real devices).
    in_process : bool, optional
        Where a spawned emulator runs: None (default) a thread for ``virtual:`` and a separate
        process otherwise; True a thread on its own bus instance on any transport (the frames
        still cross the real bus); False a separate process (not possible for ``virtual:``).
    params : ServoHydraulicParams or sequence of them, optional
        The emulated plant of every node (one set, or one per node): overrides the configuration.
    dt : float, optional
        Physics sample period (s): ``sample_rate = 1 / dt``.
    seed, noise, quantize : optional
        Override the configuration's noise seed, noise and quantisation switches (as in
        :func:`rths.emulator.setup.benchmark_setup`).
    heartbeat_timeout, tpdo_timeout, boot_timeout : float
        Seconds.
    spin : float, optional
        The spawned emulator's polling lead before an expected SYNC in real-time operation
        (s; default :data:`rths.emulator.host.DEFAULT_SPIN`).
    emulator_stderr : file, optional
        Where a spawned emulator process writes its log (default: this process's stderr).
    replica : bool, optional
        The nodes are the emulator ``config`` describes: rebuild their measurement chain for
        ``J2_floor`` (:meth:`CanSetup.ideal_sensor_error`) and read their true position from the
        diagnostic TPDO4 (:meth:`CanSetup.truth`, for ``J2_true``); default: only for an emulator
        this call starts.  True for nodes started elsewhere from the same configuration
        (``rths run`` starts the emulator as a process of its own).
    driver_node : int, optional
        The node id of an MR damper's current driver on the bus (default: the ``damper`` of
        ``config``, if it has one): the setup NMT-starts it, watches its heartbeat and EMCY, and
        sends its set-point as the auxiliary command of every step.
    """
    from rths.emulator.host import DEFAULT_SPIN, EmulatorHost, host_config
    from rths.emulator.host import spawn_emulator as spawn

    parsed = parse_bus_url(url)
    if in_process is False and parsed.interface == "virtual":
        raise ValueError(f"in_process=False: a virtual bus ({url}) exists only inside this process")
    cfg = _configured(host_config(config), params=params, dt=dt, seed=seed, noise=noise, quantize=quantize)
    ids = list(node_ids) if node_ids is not None else [n.node_id for n in cfg.nodes]
    if driver_node is None and cfg.damper is not None:
        driver_node = cfg.damper.node_id
    with ExitStack() as stack:
        bus = stack.enter_context(open_bus(url))
        master = CanMaster(bus, ids, heartbeat_timeout=heartbeat_timeout, tpdo_timeout=tpdo_timeout)
        # a refusal or a failed start stops the master's notifier before its bus closes (its
        # reader thread would otherwise die on the closed socket)
        stack.callback(master.close)
        driver = None
        if driver_node is not None:
            from rths.bus.current_driver import CurrentDriverClient

            driver = CurrentDriverClient(master, driver_node)
        master.set_phase("service")  # heartbeats are heard from the start
        proc = host = None
        if spawn_emulator:
            _refuse_if_taken(master, url)
            if in_process or (in_process is None and parsed.interface == "virtual"):
                host_bus = stack.enter_context(open_bus(url))
                host = EmulatorHost(host_bus, cfg, spin=DEFAULT_SPIN if spin is None else spin).start_thread()
                stack.callback(host.stop)
            else:
                proc, path = spawn(url, cfg, spin, stderr=emulator_stderr)
                if path is not None:
                    stack.callback(path.unlink, missing_ok=True)
                stack.callback(_stop, proc)
        master.wait_for_nodes(boot_timeout)
        master.check_devices()
        if driver is not None:
            driver.check_device()
        known = spawn_emulator if replica is None else replica   # the nodes are the emulator of cfg
        setup = CanSetup(master, resources=stack.pop_all(), sensor_replica=_sensor_replica(cfg) if known else None,
                         emulator_process=proc, emulator_host=host, truth=known, driver=driver)
    try:
        setup.reset()
    except BaseException:
        setup.close()
        raise
    return setup


def _refuse_if_taken(master: CanMaster, url: str, listen: float = 0.35) -> None:
    """Before an emulator is started: nodes with its ids must not answer already (another
    emulator, or a real device, on the same bus would answer every request twice)."""
    from rths.errors import UserError

    end = time.monotonic() + listen
    while time.monotonic() < end:
        taken = sorted(n for n in master.all_ids if n in master.last_heartbeat)
        if taken:
            raise UserError(f"CAN nodes {taken} already answer on {url} (another emulator, or real devices): stop "
                            "them, use another bus (udp:GROUP@PORT), or drive them without starting an emulator")
        time.sleep(0.02)


def _stop(proc: subprocess.Popen) -> None:
    from rths.emulator.host import stop_process

    stop_process(proc)


def _configured(cfg, *, params, dt, seed, noise, quantize):
    """``cfg`` with the overrides of :func:`open_can_setup` applied (validated again)."""
    overrides = {k: v for k, v in (("seed", seed), ("noise", noise), ("quantize", quantize)) if v is not None}
    if dt is not None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive sample period in seconds, got {dt!r}")
        overrides["sample_rate"] = 1.0 / dt
    if params is not None:
        overrides["nodes"] = [n.model_dump() for n in _with_params(cfg.nodes, params)]
    if not overrides:
        return cfg
    return type(cfg).model_validate({**cfg.model_dump(), **overrides})


def _sensor_replica(cfg):
    """The measurement chain of the emulator ``cfg`` describes, for :meth:`CanSetup.ideal_sensor_error`.

    The emulator host builds its chain with :func:`rths.emulator.setup.benchmark_setup`; so does
    this, for one node at one physics sample per SYNC (one lockstep step per sample) with the
    default noise RMS and a fixed seed.  None otherwise.
    """
    from rths.emulator.sensors import NOISE_RMS_X
    from rths.emulator.setup import benchmark_setup

    node = cfg.nodes[0]
    if len(cfg.nodes) != 1 or cfg.samples_per_sync != 1 or cfg.seed is None or node.noise_displacement != NOISE_RMS_X:
        return None
    return benchmark_setup(dt=1.0 / cfg.sample_rate, seed=cfg.seed, noise=cfg.noise, quantize=cfg.quantize)


def _with_params(nodes, params) -> list:
    """Node configurations with the plant ``params`` (one set for all, or one per node)."""
    from dataclasses import asdict, is_dataclass

    plants = [params] * len(nodes) if is_dataclass(params) else list(params)
    if len(plants) != len(nodes):
        raise ValueError(f"params: {len(plants)} plant parameter sets for {len(nodes)} nodes; give one or one per node")
    return [n.model_copy(update={"params": asdict(p)}) for n, p in zip(nodes, plants)]
