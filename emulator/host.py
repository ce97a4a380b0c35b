"""The emulator host process: several CiA 408 nodes on one bus around one coupled physics model.

This is what ``rths emulator`` runs (the lab's actuator controllers, emulated); the physics it
wraps is :mod:`rths.emulator`, which does no I/O.

One :class:`EmulatorHost` owns one :class:`~rths.emulator.setup.EmulatedSetup` (D/A, transfer
system, sensor noise, A/D) with one actuator per node, so that actuators coupled through one
specimen (e.g. three actuators on a three-storey frame: an ``n x n`` specimen M, C, K) are
simulated together.  On every SYNC each node gives its command, the setup advances
``samples_per_sync`` samples, and each node sends its TPDOs.

Configuration is a :class:`HostConfig` (pydantic), from a JSON or TOML file
(:func:`load_host_config`) or a dict; without one: one node, id 1, the benchmark plant
(Silva et al. 2020) in axis-position mode at 4096 Hz, one sample per SYNC.

The plant (``plant``): ``"benchmark"`` is the linear benchmark plant
(:class:`~rths.emulator.transfer_system.LinearTransferSystem`); ``"physical"`` the nonlinear
:class:`~rths.emulator.transfer_system.PhysicalTransferSystem` (flow saturation at the no-load
velocity, force bounded by the supply pressure, oil compressibility, leakage) with one actuator
per node, coupled through the specimen like the linear plant.  Each node's physical actuator is
``ServoHydraulicActuator.matched_to(params, **physical)``: its linearisation about rest is the
node's benchmark parameter set (``params``), and ``physical`` overrides the free choices
(supply pressure, piston area, bulk modulus, spool stroke, rated current, no-load velocity).
``"mr_damper"`` is the large actuator pushing a 200 kN MR damper
(:class:`~rths.emulator.damper_transfer_system.MRDamperTransferSystem`) behind one actuator node,
with the damper's current driver as a second node of its own
(:class:`~rths.emulator.current_driver_node.CurrentDriverNode`, :class:`DamperConfig`): on every
SYNC the driver applies its set-point, the actuator node its command, the coupled physics
advances, and both send their TPDOs; the actuator node's load cell reads the damper force.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path
from typing import Any, Literal

import can
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from rths.bus.canopen_proto import (
    NMT_ID,
    SDO_RX_BASE,
    SYNC_ID,
    ControlMode,
    Obj,
    check_node_id,
)
from rths.bus.current_driver_proto import DriverObj
from rths.emulator.can_node import CanNode, Frame
from rths.emulator.current_driver_node import CurrentDriverNode
from rths.emulator.limits import Limits
from rths.emulator.sensors import NOISE_RMS_F, NOISE_RMS_X, BandLimitedNoise
from rths.emulator.servo import ServoHydraulicActuator
from rths.emulator.setup import benchmark_setup
from rths.emulator.specimen import Specimen
from rths.emulator.transfer_system import (
    BENCHMARK_PARAMS,
    LinearTransferSystem,
    PhysicalTransferSystem,
    ServoHydraulicParams,
    TransferSystem,
)
from rths.errors import UserError

#: Default polling lead before an expected SYNC (s); see :class:`EmulatorHost`.
DEFAULT_SPIN = 400e-6
#: how long a SIGUSR1 makes the host drop its TPDOs (s; ``rths run --inject can:drop``)
DROP_S = 0.2

__all__ = ["DEFAULT_SPIN", "DROP_S", "NodeConfig", "SpecimenConfig", "DamperConfig", "HostConfig", "EmulatorHost",
           "load_host_config",
           "host_config", "serve_emulator", "spawn_emulator", "stop_process", "die_with_parent", "node_ids"]

_MODES = {"axis_position": ControlMode.AXIS_POSITION, "closed_loop_spool": ControlMode.CLOSED_LOOP_SPOOL}
#: The free physical choices of ServoHydraulicActuator.matched_to (keyword-only), for ``physical``.
_PHYSICAL_KEYS = tuple(name for name, par in inspect.signature(ServoHydraulicActuator.matched_to).parameters.items()
                       if par.kind is inspect.Parameter.KEYWORD_ONLY)


class NodeConfig(BaseModel):
    """One emulated actuator controller (SI units; the node converts to its object units)."""

    model_config = ConfigDict(extra="forbid")

    node_id: int = Field(1, ge=1, le=127)
    control_mode: Literal["axis_position", "closed_loop_spool"] = "axis_position"
    kp: float = 1.0
    ki: float = 0.0
    stroke: float = Field(7e-3, gt=0)
    velocity: float = Field(0.3, gt=0)
    force: float = Field(8900.0, gt=0)
    noise_displacement: float = Field(NOISE_RMS_X, ge=0)
    noise_force: float = Field(NOISE_RMS_F, ge=0)
    heartbeat_ms: int = Field(100, ge=0, le=65535)
    rpdo_timeout_ms: int = Field(0, ge=0, le=65535)
    shake_table: bool = False
    params: dict[str, float] = Field(default_factory=dict)
    physical: dict[str, float] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _params_known(self) -> NodeConfig:
        known = set(ServoHydraulicParams.__dataclass_fields__)
        unknown = set(self.params) - known
        if unknown:
            raise ValueError(f"params: unknown {sorted(unknown)}; known: {sorted(known)}")
        unknown = set(self.physical) - set(_PHYSICAL_KEYS)
        if unknown:
            raise ValueError(f"physical: unknown {sorted(unknown)}; known: {sorted(_PHYSICAL_KEYS)}")
        if self.physical:
            try:  # a bad value (e.g. a negative supply pressure) fails here, not in the host
                self.physical_actuator()
            except ValueError as exc:
                raise ValueError(f"physical: {exc}") from None
        return self

    def servo_params(self) -> ServoHydraulicParams:
        """The benchmark plant with this node's overrides."""
        from dataclasses import replace

        return replace(BENCHMARK_PARAMS, **self.params)

    def physical_actuator(self) -> ServoHydraulicActuator:
        """The physical actuator whose linearisation is :meth:`servo_params` (``physical`` overrides)."""
        return ServoHydraulicActuator.matched_to(self.servo_params(), **self.physical)

    def settings(self) -> dict[tuple[int, int], Any]:
        """Initial object dictionary values of the node."""
        out = {
            Obj.CONTROL_MODE: int(_MODES[self.control_mode]),
            Obj.KP: self.kp, Obj.KI: self.ki,
            Obj.STROKE_LIMIT: self.stroke, Obj.VELOCITY_LIMIT: self.velocity,
            Obj.FORCE_LIMIT: self.force,
            Obj.NOISE_DISPLACEMENT: self.noise_displacement, Obj.NOISE_FORCE: self.noise_force,
            Obj.HEARTBEAT_TIME: self.heartbeat_ms, Obj.RPDO1_EVENT_TIMER: self.rpdo_timeout_ms,
        }
        if self.shake_table:
            out[(0x1802, 1)] = 0x380 + self.node_id
        return out


class SpecimenConfig(BaseModel):
    """A coupled specimen at the actuator DOFs: ``n x n`` matrices (kg, N s/m, N/m)."""

    model_config = ConfigDict(extra="forbid")
    M: list[list[float]]
    C: list[list[float]]
    K: list[list[float]]


class DamperConfig(BaseModel):
    """The MR damper specimen of ``plant = "mr_damper"`` and its current driver node.

    ``params`` names the damper model (the 200 kN class fit,
    :data:`~rths.emulator.mr_damper.LARGE_SCALE_DAMPER`); ``time_constant``, ``rated_current`` and
    ``setpoint_range`` are the driver's (:class:`~rths.emulator.mr_damper.CurrentDriver`, its
    0x2120 objects); ``node_id`` the driver's CANopen node, beside the actuator node.
    """

    model_config = ConfigDict(extra="forbid")

    node_id: int = Field(2, ge=1, le=127)
    params: Literal["large-scale"] = "large-scale"
    time_constant: float = Field(0.025, gt=0)
    rated_current: float = Field(2.5, gt=0)
    setpoint_range: float = Field(5.0, gt=0)
    heartbeat_ms: int = Field(100, ge=0, le=65535)
    rpdo_timeout_ms: int = Field(0, ge=0, le=65535)

    @model_validator(mode="after")
    def _range(self) -> DamperConfig:
        if self.setpoint_range < self.rated_current:
            raise ValueError(f"setpoint_range {self.setpoint_range} A must cover rated_current {self.rated_current} A")
        return self

    def driver(self):
        """The :class:`~rths.emulator.mr_damper.CurrentDriver` of this configuration."""
        from rths.emulator.mr_damper import CurrentDriver

        return CurrentDriver(self.time_constant, self.rated_current, self.setpoint_range)

    def settings(self) -> dict[tuple[int, int], Any]:
        """Initial object values of the driver node."""
        return {DriverObj.HEARTBEAT_TIME: self.heartbeat_ms, DriverObj.RPDO1_EVENT_TIMER: self.rpdo_timeout_ms,
                DriverObj.TIME_CONSTANT: self.time_constant, DriverObj.RATED_CURRENT: self.rated_current,
                DriverObj.SETPOINT_RANGE: self.setpoint_range}


#: What an actuator node of ``plant = "mr_damper"`` defaults to where its configuration says
#: nothing: the large actuator's limits and the large-scale setup's sensor noise (the values of
#: :func:`rths.emulator.damper_transfer_system.damper_setup`).
_DAMPER_NODE_DEFAULTS = {"stroke": 0.15, "velocity": 0.8, "force": 2.5e5,
                         "noise_displacement": 5e-5, "noise_force": 150.0}


class HostConfig(BaseModel):
    """The emulator host: plant, physics rate, SYNC sub-steps, noise seed, nodes, specimen.

    ``seed``, ``noise``, ``quantize`` and ``literal_force_range`` are those of
    :func:`rths.emulator.setup.benchmark_setup`, so the same seed gives the same noise sequences.
    ``plant`` chooses the linear benchmark plant or the nonlinear physical one (module notes);
    ``substeps`` is the physical plant's RK4 sub-steps per sample (its default, 8).
    """

    model_config = ConfigDict(extra="forbid")

    plant: Literal["benchmark", "physical", "mr_damper"] = "benchmark"
    substeps: int = Field(8, ge=1, le=64)
    sample_rate: float = Field(4096.0, gt=0)
    samples_per_sync: int = Field(1, ge=1, le=255)
    seed: int | None = Field(0, ge=0, le=2 ** 32 - 1)
    noise: bool = True
    quantize: bool = True
    literal_force_range: bool = False
    nodes: list[NodeConfig] = Field(default_factory=lambda: [NodeConfig()])
    specimen: SpecimenConfig | None = None
    damper: DamperConfig | None = None

    @model_validator(mode="after")
    def _consistent(self) -> HostConfig:
        ids = [n.node_id for n in self.nodes]
        if not ids:
            raise ValueError("nodes: give at least one node")
        if len(set(ids)) != len(ids):
            raise ValueError(f"nodes: node ids must be unique, got {ids}")
        if self.plant == "mr_damper":
            self._damper_plant(ids)
        elif self.damper is not None:
            raise ValueError('damper: only plant = "mr_damper" has an MR damper; set plant = "mr_damper" or drop it')
        if self.plant != "physical":
            for i, node in enumerate(self.nodes):
                if node.physical:
                    raise ValueError(f"nodes.{i}.physical: only the physical plant uses it; "
                                     'set plant = "physical" or drop it')
        if self.specimen is not None:
            for name in ("M", "C", "K"):
                mat = np.asarray(getattr(self.specimen, name))
                if mat.shape != (len(ids), len(ids)):
                    raise ValueError(
                        f"specimen.{name}: shape {mat.shape}, need ({len(ids)}, {len(ids)}): one row "
                        "and column per node, in node order"
                    )
        return self

    def _damper_plant(self, ids: list[int]) -> None:
        """``plant = "mr_damper"``: one actuator node, no linear specimen, the driver on its own id."""
        if len(ids) != 1:
            raise ValueError(f"nodes: the MR damper plant has one actuator node, got {len(ids)}")
        if self.specimen is not None:
            raise ValueError('specimen: the MR damper is the specimen of plant = "mr_damper"; drop [specimen]')
        node = self.nodes[0]
        if node.params or node.physical or node.shake_table:
            raise ValueError("nodes.0: the MR damper plant's actuator is the large-scale one; drop params, "
                             "physical and shake_table")
        if self.damper is None:
            self.damper = DamperConfig(node_id=2 if ids[0] != 2 else 3)
        if self.damper.node_id in ids:
            raise ValueError(f"damper.node_id {self.damper.node_id} is the actuator node's; give the driver "
                             "an id of its own")
        unset = {k: v for k, v in _DAMPER_NODE_DEFAULTS.items() if k not in node.model_fields_set}
        if unset:
            self.nodes[0] = node.model_copy(update=unset)
            self.nodes[0].model_fields_set.update(unset)

    def device_ids(self) -> list[int]:
        """Every node id on the bus: the actuator nodes, then the damper's current driver."""
        return [n.node_id for n in self.nodes] + ([self.damper.node_id] if self.damper is not None else [])


def host_config(config: HostConfig | dict | str | Path | None) -> HostConfig:
    """A :class:`HostConfig` from a config object, a dict, a JSON/TOML file path, or None."""
    if config is None:
        return HostConfig()
    if isinstance(config, HostConfig):
        return config
    if isinstance(config, (str, Path)):
        return load_host_config(config)
    try:
        return HostConfig.model_validate(config)
    except ValidationError as exc:
        raise UserError(f"emulator configuration: {_first_error(exc)}") from None


def load_host_config(path: str | Path) -> HostConfig:
    """Read a host configuration from JSON (``.json``) or TOML (any other suffix)."""
    path = Path(path)
    text = path.read_text()
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'}: {exc}") from None
    try:
        return HostConfig.model_validate(data)
    except ValidationError as exc:
        raise UserError(f"{path}: {_first_error(exc)}") from None


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "config"
    return f"{where}: {err['msg']}"


class _ChannelNoise(BandLimitedNoise):
    """Band-limited noise with one RMS per channel (unit-RMS draws scaled per channel)."""

    def __init__(self, rms: np.ndarray, seed) -> None:
        self._scale = np.asarray(rms, dtype=float)
        super().__init__(1.0, seed, channels=len(self._scale))

    def _refill(self) -> None:
        super()._refill()
        self._buf = [row * self._scale for row in self._buf]


class EmulatorHost:
    """Several emulated CiA 408 nodes on one bus, simulated together.

    Parameters
    ----------
    bus : can.BusABC
        The bus (from :func:`rths.bus.can.open_bus`).
    config : HostConfig, dict, path or None
        See :class:`HostConfig`.
    clock : callable
        Monotonic clock in seconds (heartbeats, watchdogs).
    spin : float
        Seconds before the expected SYNC from which the host polls the bus instead of blocking
        on it, while a master declares a SYNC period (0x1006, real-time operation).  A process
        blocked in ``select`` wakes up 0.1-2 ms late on a virtual machine (its idle CPU halts),
        which is the whole latency budget of a 1 kHz cycle; polling keeps the CPU awake.  0:
        always block; ``inf``: poll all the time while 0x1006 is set.  In lockstep (0x1006 = 0)
        the host always blocks.

    Examples
    --------
    >>> with open_bus("virtual:lab") as bus:                       # doctest: +SKIP
    ...     host = EmulatorHost(bus).start_thread()
    ...     ...  # a master on virtual:lab talks to node 1
    ...     host.stop()
    """

    def __init__(self, bus: can.BusABC, config=None, *, clock=time.monotonic,
                 spin: float = DEFAULT_SPIN) -> None:
        self.bus = bus
        self.spin = spin
        self._last_sync = -math.inf
        self.config = host_config(config)
        self.clock = clock
        cfg = self.config
        self.dt = 1.0 / cfg.sample_rate
        self.params = [n.servo_params() for n in cfg.nodes]
        if cfg.plant == "mr_damper":   # the large actuator: command gain 1
            from rths.emulator.damper_transfer_system import LARGE_SCALE_ACTUATOR_PARAMS

            self.params = [LARGE_SCALE_ACTUATOR_PARAMS]
        self.nodes = [CanNode(n.node_id, self.dt, p.gain, n.settings())
                      for n, p in zip(cfg.nodes, self.params)]
        #: the MR damper's current driver node (``plant = "mr_damper"``), else None
        self.driver: CurrentDriverNode | None = None
        for node in self.nodes:
            node.store[Obj.SAMPLES_PER_SYNC] = cfg.samples_per_sync
            node.store[Obj.NOISE_SEED] = cfg.seed or 0
            node.store[Obj.NOISE_ENABLED] = int(cfg.noise)
            node.on_physics_change = self._physics_changed
        self.syncs = 0
        #: fault injection (``rths run --inject can:drop``): TPDOs are not sent before this
        #: clock time, and counted in :attr:`dropped_frames`
        self.drop_until = -math.inf
        self.dropped_frames = 0
        #: nodes powered off by fault injection (:meth:`power_off`): they send nothing
        self.powered_off: set[int] = set()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rebuild()
        #: every device on the bus: the actuator nodes, then the current driver
        self.devices = self.nodes + ([self.driver] if self.driver is not None else [])
        self.by_id = {node.node_id: node for node in self.devices}
        self._route: dict[int, CanNode | CurrentDriverNode] = {}

    # ------------------------------------------------------------------ physics
    def _rebuild(self) -> None:
        cfg = self.config
        n = len(self.nodes)
        ts = self._plant()
        seed = self.nodes[0].store[Obj.NOISE_SEED] if cfg.seed is not None else None
        on = [bool(node.store[Obj.NOISE_ENABLED]) for node in self.nodes]
        inf = math.inf
        # the nodes check their own limits (0x2030), so the setup's never void the run
        if cfg.plant == "mr_damper":
            # the large-scale setup's chain, exactly as the in-process MR damper experiments build it
            from rths.emulator.damper_transfer_system import damper_setup

            self.setup = setup = damper_setup(self.dt, seed, noise=any(on), quantize=cfg.quantize,
                                              limits=Limits(inf, inf, inf))
            setup.transfer_system = ts
        else:
            # the benchmark's measurement chain, exactly as rths.emulator.benchmark_setup builds it
            self.setup = setup = benchmark_setup(
                dt=self.dt, seed=seed, noise=any(on), quantize=cfg.quantize, transfer_system=ts,
                limits=Limits(inf, inf, inf), literal_force_range=cfg.literal_force_range)
        rx = np.array([node.store[Obj.NOISE_DISPLACEMENT] * e for node, e in zip(self.nodes, on)])
        rf = np.array([node.store[Obj.NOISE_FORCE] * e for node, e in zip(self.nodes, on)])
        if not (np.all(rx == setup.noise_x.rms) and np.all(rf == setup.noise_f.rms)):
            sx, sf = setup.noise_x.seed, setup.noise_f.seed
            if np.all(rx == rx[0]) and np.all(rf == rf[0]):
                setup.noise_x = BandLimitedNoise(float(rx[0]), sx, channels=n)
                setup.noise_f = BandLimitedNoise(float(rf[0]), sf, channels=n)
            else:
                setup.noise_x, setup.noise_f = _ChannelNoise(rx, sx), _ChannelNoise(rf, sf)
            setup.reset()
        self.transfer_system = ts

    def _plant(self) -> TransferSystem:
        """The configured transfer system, one actuator per node; wires each node's 0x6301 source."""
        cfg = self.config
        n = len(self.nodes)
        specimen = None
        if cfg.specimen is not None:
            specimen = Specimen(cfg.specimen.M, cfg.specimen.C, cfg.specimen.K)
        if cfg.plant == "benchmark":
            for node in self.nodes:
                node.spool_feedback = None  # no spool state: 0x6301 is the valve input
            return LinearTransferSystem(self.params if n > 1 else self.params[0], self.dt, specimen)
        if cfg.plant == "mr_damper":
            return self._damper_plant()
        if specimen is None:  # as the linear plant: each node's own spring-mass, uncoupled
            p = self.params
            specimen = Specimen.diagonal([q.me for q in p], [q.ce for q in p], [q.ke for q in p])
        actuators = [nc.physical_actuator() for nc in cfg.nodes]
        ts = PhysicalTransferSystem(actuators, self.dt, specimen, substeps=cfg.substeps)
        for i, (node, act) in enumerate(zip(self.nodes, actuators)):
            node.spool_feedback = _spool_fraction(ts, i, act.valve.spool_limit)
        return ts

    def _damper_plant(self) -> TransferSystem:
        """The actuator pushing the MR damper, and its current driver node wired to the damper.

        A rebuilt plant (new noise settings, a node reset) keeps the driver node and its object
        dictionary: the driver parameters it holds (0x2120) go to the new damper.
        """
        from rths.emulator.damper_transfer_system import LARGE_SCALE_ACTUATOR, MRDamperTransferSystem
        from rths.emulator.mr_damper import LARGE_SCALE_DAMPER

        cfg = self.config
        dcfg = cfg.damper
        ts = MRDamperTransferSystem(LARGE_SCALE_ACTUATOR, LARGE_SCALE_DAMPER, dcfg.driver(), self.dt,
                                    substeps=cfg.substeps)
        self.nodes[0].spool_feedback = _spool_fraction(ts, 0, LARGE_SCALE_ACTUATOR.valve.spool_limit)
        if self.driver is None:
            self.driver = CurrentDriverNode(dcfg.node_id, self.dt, ts, dcfg.settings())
        else:
            self.driver.attach(ts)
        return ts

    def power_off(self, node_id: int) -> None:
        """Fault injection: the device ``node_id`` loses power (a driver's supply, a cut cable).

        It sends nothing from now on, not even a heartbeat; a current driver's coil current
        decays to zero (the damper falls back to passive-off, as without power).
        """
        if node_id not in self.by_id:
            raise ValueError(f"node {node_id}: not on this host (nodes {sorted(self.by_id)})")
        self.powered_off.add(node_id)
        if self.driver is not None and node_id == self.driver.node_id:
            self.driver.damper.set_current_command(0.0)

    def _physics_changed(self, node: CanNode) -> None:
        if node.store[Obj.RESET_PHYSICS]:
            self.setup.reset()
            return
        seed = node.store[Obj.NOISE_SEED]
        for other in self.nodes:  # one noise seed for the host
            other.store[Obj.NOISE_SEED] = seed
        self._rebuild()

    # ------------------------------------------------------------------ life cycle
    def boot(self) -> None:
        """Power on every node (boot-up messages)."""
        now = self.clock()
        for node in self.devices:
            self._send(node.boot(now), node)
        self._reroute()

    def poll(self, timeout: float = 0.01) -> None:
        """Receive and handle at most one frame, then the time-driven duties."""
        now = self.clock()
        deadline = min(node.next_deadline() for node in self.devices)
        msg = self.bus.recv(max(0.0, min(timeout, deadline - now)))
        now = self.clock()
        if msg is not None and not msg.is_error_frame and not msg.is_remote_frame:
            self.handle(msg.arbitration_id, msg.data, now)
        for node in self.devices:
            frames = node.tick(now)
            if frames:
                self._send(frames, node)

    def handle(self, cob_id: int, data: bytes, now: float) -> None:
        """Handle one received frame."""
        if cob_id == SYNC_ID:
            self._sync(now)
        elif cob_id == NMT_ID:
            for node in self.devices:
                self._send(node.handle(cob_id, data, now), node)
            self._reroute()
        else:
            node = self._route.get(cob_id)
            if node is not None:
                self._send(node.handle(cob_id, data, now), node)

    def run(self, stop: threading.Event | None = None) -> None:
        """Boot, then serve until ``stop`` is set; then send the final EMCY/heartbeat."""
        stop = stop or self._stop
        self.boot()
        try:
            while not stop.is_set():
                self.poll(self._wait())
        finally:
            self.shutdown()

    def _wait(self) -> float:
        """How long the next :meth:`poll` may block: 0 inside the polling window of a SYNC.

        The window is ``spin`` either side of the SYNC expected one declared period (0x1006)
        after the last one.  A SYNC later than that (the master stalled, stopped, or went to
        lockstep) is waited for blocking: polling on would only take CPU from the master.
        """
        period = self.nodes[0].store.values[Obj.CYCLE_PERIOD] * 1e-6
        if period <= 0 or self.spin <= 0:
            return 0.02
        early = period - self.spin - (self.clock() - self._last_sync)
        if early < -2 * self.spin:
            return min(0.02, period)
        return max(0.0, min(0.02, early))

    def shutdown(self) -> None:
        """Send every node's final frames (EMCY 0xFF10, heartbeat STOPPED)."""
        for node in self.devices:
            self._send(node.shutdown(), node)

    def start_thread(self) -> EmulatorHost:
        """Serve in a daemon thread (for ``virtual:`` buses in one process); stop with :meth:`stop`."""
        self._stop.clear()
        self._thread = threading.Thread(target=self.run, args=(self._stop,), daemon=True,
                                        name="rths-emulator-host")
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the serving thread (final frames are sent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    # ------------------------------------------------------------------ cyclic
    def _sync(self, now: float) -> None:
        self._last_sync = now
        setup, ts, nodes, driver = self.setup, self.transfer_system, self.nodes, self.driver
        single = len(nodes) == 1
        if driver is not None and driver.node_id not in self.powered_off:
            driver.sync(now)   # the set-point received before this SYNC, for the samples it starts
        for _ in range(self.config.samples_per_sync):
            if single:
                xm, fm = setup.step(nodes[0].command(ts.displacement))
            else:
                x = ts.displacement
                xm, fm = setup.step(np.array([nd.command(float(x[i])) for i, nd in enumerate(nodes)]))
        self.syncs += 1
        x, v, f, a = setup.true_x, ts.velocity, setup.true_f, ts.acceleration
        if driver is not None:
            self._send(driver.publish(now), driver)
        if single:
            self._send(nodes[0].publish(xm, fm, a, (x, v, f), now), nodes[0])
            return
        for i, node in enumerate(nodes):
            self._send(node.publish(float(xm[i]), float(fm[i]), float(a[i]),
                                    (float(x[i]), float(v[i]), float(f[i])), now), node)

    def _reroute(self) -> None:
        route = {}
        for node in self.devices:
            route[SDO_RX_BASE + node.node_id] = node
            for k in range(2):
                route[node.store[(0x1400 + k, 1)] & 0x7FF] = node
        self._route = route

    def _send(self, frames: list[Frame], node=None) -> None:
        if node is not None and node.node_id in self.powered_off:
            return
        if self.drop_until > -math.inf and self.clock() < self.drop_until:
            kept = [f for f in frames if not 0x180 < f[0] < 0x500]   # TPDO1..4 lost on the wire
            self.dropped_frames += len(frames) - len(kept)
            frames = kept
        for cob_id, data in frames:
            self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))


def _spool_fraction(ts: PhysicalTransferSystem, i: int, rated: float):
    """0x6301 source of actuator ``i``: its spool position over the rated opening."""
    if ts.n_actuators == 1:
        return lambda: ts.spool_position / rated
    return lambda: float(ts.spool_position[i]) / rated


def node_ids(config) -> list[int]:
    """The node ids a configuration defines."""
    return [check_node_id(n.node_id) for n in host_config(config).nodes]


# ----------------------------------------------------------------------------------------
# the host as a separate process
# ----------------------------------------------------------------------------------------
def serve_emulator(url: str, config=None, *, spin: float = DEFAULT_SPIN, stop: threading.Event) -> None:
    """Serve the nodes of ``config`` on the bus ``url`` until ``stop`` is set (``rths emulator``)."""
    import gc

    from rths.bus.can import open_bus

    config = host_config(config)
    with open_bus(url) as bus:
        host = EmulatorHost(bus, config, spin=spin)
        # the imports (numpy, scipy, pydantic, canopen) leave a heap whose full collection
        # pauses for tens of milliseconds; frozen, a collection only scans what serving allocates
        gc.collect()
        gc.freeze()
        ids = config.device_ids()
        if threading.current_thread() is threading.main_thread():   # rths run --inject can:drop
            def drop(*_):
                host.drop_until = host.clock() + DROP_S
            signal.signal(signal.SIGUSR1, drop)
            if host.driver is not None:   # fault injection: the current driver loses power
                signal.signal(signal.SIGUSR2, lambda *_: host.power_off(host.driver.node_id))
        print(f"rths emulator: nodes {ids} on {url}; stop with Ctrl-C", file=sys.stderr, flush=True)
        host.run(stop)
    print("rths emulator: stopped", file=sys.stderr, flush=True)



def die_with_parent() -> None:
    """In a child process (``preexec_fn``): get SIGTERM when the parent dies (Linux
    ``PR_SET_PDEATHSIG``), so that a killed ``rths run`` leaves no site or emulator behind."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the parent stops its children itself
        pass


def spawn_emulator(url: str, config=None, spin: float | None = None, *,
                   stderr=None) -> tuple[subprocess.Popen, Path | None]:
    """Start ``rths emulator --bus URL [--config FILE] [--spin-us US]`` as a separate process.

    Returns the process and the temporary configuration file written for it (None without a
    configuration); the caller removes the file when the process is done.
    """
    path = None
    cmd = [sys.executable, "-m", "rths", "emulator", "--bus", url]
    if spin is not None:
        cmd += ["--spin-us", repr(spin * 1e6)]
    if config is not None:
        cfg = host_config(config)
        fd, name = tempfile.mkstemp(prefix="rths-emulator-", suffix=".json")
        with os.fdopen(fd, "w") as fh:
            fh.write(cfg.model_dump_json())
        path = Path(name)
        cmd += ["--config", str(path)]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stderr=stderr, preexec_fn=die_with_parent)
    return proc, path


def stop_process(proc: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """SIGTERM, then SIGKILL after ``timeout``; returns the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)
    return proc.returncode
