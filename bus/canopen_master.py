"""The experimental site's CANopen master for rths CiA 408 actuator nodes.

:class:`CanMaster` drives CiA 408 actuator controllers (emulated by
:mod:`rths.emulator.host`, or real ones with the same object dictionary): NMT, SDO
configuration (the ``canopen`` package's SDO client on its ``Network``), a SYNC producer, RPDO
set-points and TPDO intake with counter checks (hand-written ``struct`` codecs compiled from the
shipped EDS, :class:`~rths.bus.canopen_proto.PdoCodec`), heartbeat consumption (a silent node
raises :class:`~rths.errors.LinkSilentError`) and EMCY handling.

Two phases (:meth:`CanMaster.set_phase`): *service* (SDO and NMT; the ``canopen`` notifier thread
reads the bus and dispatches heartbeats and EMCYs) and *cyclic* (the loop's own thread reads the
bus: no second thread competes for the frames of a cycle).  A cycle is
:meth:`CanMaster.send_commands` (RPDO set-points of the coming cycle) and
:meth:`CanMaster.sync` (SYNC, then the TPDOs of that cycle until a deadline); in lockstep the
deadline is a generous timeout, in real time the next tick (the hybrid loop's ``Periodic`` clock
in :mod:`rths.sites.loop.hybrid`).

References
----------
CiA 301 v4.2.0 (CANopen application layer); CiA 408 v2.0 (fluid power technology), CAN in
Automation.
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Sequence
from typing import Any, Literal

import can
import canopen

from rths.bus.canopen_proto import (
    ACCELERATION_UNIT,
    CW_D,
    CW_H,
    CW_M,
    CW_R,
    DEVICE_PROFILE,
    EMCY_BASE,
    EMCY_CODES,
    FORCE_UNIT,
    HEARTBEAT_BASE,
    POSITION_UNIT,
    RPDO_BASE,
    SYNC_ID,
    TPDO_BASE,
    DeviceState,
    Emcy,
    NmtState,
    Obj,
    PdoCodec,
    check_node_id,
    eds_path,
    encode_sync,
    status_state,
)
from rths.bus.sequence import AHEAD, CURRENT, SequenceChecker
from rths.errors import LinkSilentError, ProtocolError

__all__ = ["CanMaster", "status_state_for"]

log = logging.getLogger(__name__)

Phase = Literal["service", "cyclic"]


class CanMaster:
    """CANopen master for rths CiA 408 actuator nodes.

    Parameters
    ----------
    bus : can.BusABC
        The bus (from :func:`rths.bus.can.open_bus`); the master does not close it.
    node_ids : sequence of int
        The nodes, in actuator order.
    eds : path, optional
        The nodes' EDS (default: the shipped one).
    heartbeat_timeout : float
        A node whose heartbeat is older than this (s) is silent: :class:`~rths.errors.LinkSilentError`.
    tpdo_timeout : float
        Longest wait (s) for a cycle's TPDOs in lockstep.
    sdo_timeout : float
        SDO response timeout (s).
    """

    def __init__(self, bus: can.BusABC, node_ids: Sequence[int] = (1,), *, eds=None,
                 heartbeat_timeout: float = 0.5, tpdo_timeout: float = 2.0,
                 sdo_timeout: float = 1.0) -> None:
        self.bus = bus
        self.node_ids = [check_node_id(n) for n in node_ids]
        if len(set(self.node_ids)) != len(self.node_ids):
            raise ValueError(f"node_ids must be unique, got {list(node_ids)}")
        self.eds = str(eds or eds_path())
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.tpdo_timeout = float(tpdo_timeout)
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.02
        self.nodes = {}
        for nid in self.node_ids:
            node = canopen.RemoteNode(nid, self.eds)
            node.sdo.RESPONSE_TIMEOUT = sdo_timeout
            self.network.add_node(node)
            self.nodes[nid] = node
        od = self.nodes[self.node_ids[0]].object_dictionary
        self.rpdo1 = PdoCodec.from_od(od, 0x1600)
        self.rpdo2 = PdoCodec.from_od(od, 0x1601)
        self.tpdo1 = PdoCodec.from_od(od, 0x1A00)
        self.tpdo2 = PdoCodec.from_od(od, 0x1A01)
        self.tpdo3 = PdoCodec.from_od(od, 0x1A02)
        self.tpdo4 = PdoCodec.from_od(od, 0x1A03)
        self._check_layout()
        self.last_heartbeat: dict[int, float] = {}
        self.heartbeat_state: dict[int, int] = {}
        self.emcy: list[tuple[int, Emcy, float]] = []
        #: heartbeat and EMCY frames of the wrong length, counted and ignored
        self.malformed_frames = 0
        self.fault: str | None = None
        self.k = 0
        self._index = {nid: i for i, nid in enumerate(self.node_ids)}
        self._sync_msg = can.Message(arbitration_id=SYNC_ID, data=encode_sync(), is_extended_id=False)
        self._rpdo_msgs = [can.Message(arbitration_id=RPDO_BASE[0] + nid, data=bytes(len(self.rpdo1)),
                                       is_extended_id=False) for nid in self.node_ids]
        self._tpdo1_ids = {TPDO_BASE[0] + nid: i for i, nid in enumerate(self.node_ids)}
        self._tpdo2_ids = {TPDO_BASE[1] + nid: i for i, nid in enumerate(self.node_ids)}
        self._tpdo3_ids: dict[int, int] = {}
        self._tpdo4_ids: dict[int, int] = {}
        self._opt: dict = {}
        #: the emulator's true positions (m) from its diagnostic TPDO4, when enabled (else None)
        self.true_x: list[float] | None = None
        self._valve_msgs = [can.Message(arbitration_id=RPDO_BASE[1] + nid, data=bytes(len(self.rpdo2)),
                                        is_extended_id=False) for nid in self.node_ids]
        self.x = [0.0] * len(self.node_ids)
        self.a = [0.0] * len(self.node_ids)
        self.f = [0.0] * len(self.node_ids)
        self.status = [0] * len(self.node_ids)
        self._phase: Phase = "cyclic"
        self._stale: tuple[int, int] | None = None
        self.counters = SequenceChecker(bits=16)
        #: ``hook(direction, cob_id, data, k)`` for every frame of the cyclic path (a recorder's
        #: raw CAN channel); None costs nothing
        self.frame_hook = None
        #: perf_counter time of the last SYNC and the seconds from it to the cycle's last TPDO
        self.sync_time = 0.0
        self.latency = float("nan")
        #: devices besides the actuators (a damper's current driver) whose heartbeat and EMCY
        #: this master watches like the actuators' (:meth:`watch`)
        self.watched: list[int] = []
        #: ``cob -> handler(data, counter) -> bool`` for those devices' TPDOs of every cycle:
        #: :meth:`sync` waits for them too; the handler says whether the frame is the cycle's
        self.cyclic_tpdos: dict[int, Any] = {}

    def watch(self, node_id: int) -> None:
        """Watch one more device's heartbeat and EMCY (a current driver beside the actuators).

        Its heartbeat is waited for by :meth:`wait_for_nodes` and checked during the cycles like
        the actuators'; its EMCY faults land in :attr:`fault`.
        """
        nid = check_node_id(node_id)
        if nid in self.node_ids or nid in self.watched:
            raise ValueError(f"node {nid} is already one of this master's nodes")
        self.watched.append(nid)
        if self._phase == "service":
            self.network.subscribe(HEARTBEAT_BASE + nid, self._on_heartbeat)
            self.network.subscribe(EMCY_BASE + nid, self._on_emcy)

    @property
    def all_ids(self) -> list[int]:
        """The actuator nodes, then the watched devices."""
        return self.node_ids + self.watched

    def _check_layout(self) -> None:
        expect = {"rpdo1": (Obj.POSITION_SETPOINT, Obj.SETPOINT_COUNTER),
                  "rpdo2": (Obj.VALVE_COMMAND, Obj.SETPOINT_COUNTER),
                  "tpdo1": (Obj.POSITION_ACTUAL, Obj.CYCLE_COUNTER, Obj.STATUS_WORD),
                  "tpdo2": (Obj.FORCE_ACTUAL, Obj.CYCLE_COUNTER),
                  "tpdo3": (Obj.ACCELERATION_ACTUAL, Obj.CYCLE_COUNTER),
                  "tpdo4": (Obj.POSITION_TRUE, Obj.CYCLE_COUNTER)}
        for name, keys in expect.items():
            if getattr(self, name).keys != keys:
                raise ProtocolError(f"EDS {self.eds}: {name} mapping {getattr(self, name).keys} is not the rths layout {keys}")

    # ------------------------------------------------------------------ phases
    @property
    def phase(self) -> Phase:
        """``"service"`` (SDO/NMT, notifier thread on) or ``"cyclic"`` (the loop reads the bus)."""
        return self._phase

    def set_phase(self, phase: Phase) -> None:
        """Switch between the service phase (SDO, NMT, heartbeats and EMCYs read by the canopen
        notifier thread) and the cyclic phase (set-points, SYNC and TPDOs read by the caller's
        thread).  SDO and NMT calls switch to service themselves; the cyclic calls to cyclic."""
        if phase not in ("service", "cyclic"):
            raise ValueError(f"phase must be 'service' or 'cyclic', got {phase!r}")
        on = phase == "service"
        if on and self._phase != "service":
            self.network.notifier = can.Notifier(self.bus, self.network.listeners, 0.02)
            for nid in self.all_ids:
                self.network.subscribe(HEARTBEAT_BASE + nid, self._on_heartbeat)
                self.network.subscribe(EMCY_BASE + nid, self._on_emcy)
        elif not on and self._phase == "service":
            self.network.notifier.stop(2.0)
            self.network.notifier = None
            for nid in self.all_ids:
                self.network.unsubscribe(HEARTBEAT_BASE + nid, self._on_heartbeat)
                self.network.unsubscribe(EMCY_BASE + nid, self._on_emcy)
        self._phase = phase

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:  # noqa: ARG002 - the interface's signature
        nid = can_id - HEARTBEAT_BASE
        if len(data) != 1:  # not a heartbeat: it must not keep a silent node alive, nor crash us
            self._malformed(can_id, data)
            return
        self.last_heartbeat[nid] = time.monotonic()
        self.heartbeat_state[nid] = data[0] & 0x7F

    def _on_emcy(self, can_id: int, data: bytearray, timestamp: float) -> None:  # noqa: ARG002 - the interface's signature
        nid = can_id - EMCY_BASE
        try:
            emcy = Emcy.decode(bytes(data))
        except ValueError:
            self._malformed(can_id, data)
            return
        self.emcy.append((nid, emcy, time.monotonic()))
        if emcy.code not in (0x0000, 0xFF10) and self.fault is None:
            self.fault = f"node {nid}: EMCY 0x{emcy.code:04X} {EMCY_CODES.get(emcy.code, 'device fault')}"
            log.warning("CAN %s", self.fault)

    # ------------------------------------------------------------------ set-up
    def wait_for_nodes(self, timeout: float = 10.0) -> None:
        """Wait until every node has sent a heartbeat (or boot-up); LinkSilentError if not."""
        self.set_phase("service")
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(n in self.last_heartbeat for n in self.all_ids):
                return
            time.sleep(0.005)
        missing = [n for n in self.all_ids if n not in self.last_heartbeat]
        raise LinkSilentError(f"CAN nodes {missing} sent no heartbeat within {timeout:.1f} s on {self.bus.channel_info}")

    def sdo_read(self, node_id: int, key: tuple[int, int]):
        """Read one object by SDO (the canopen package's client)."""
        self.set_phase("service")
        return self._sdo_var(node_id, key).raw

    def sdo_write(self, node_id: int, key: tuple[int, int], value) -> None:
        """Write one object by SDO."""
        self.set_phase("service")
        self._sdo_var(node_id, key).raw = value

    def _sdo_var(self, node_id: int, key: tuple[int, int]):
        index, sub = key
        sdo = self.nodes[node_id].sdo
        obj = sdo[index]
        return obj if isinstance(obj, canopen.sdo.Variable) else obj[sub]

    def configure(self, settings: dict[int, dict[tuple[int, int], Any]]) -> None:
        """SDO-write ``{node_id: {(index, sub): value}}``."""
        for nid, objects in settings.items():
            for key, value in objects.items():
                self.sdo_write(nid, key, value)

    def check_devices(self) -> None:
        """Every node must be a CiA 408 device (0x1000 low word = 408)."""
        for nid in self.node_ids:
            device_type = self.sdo_read(nid, Obj.DEVICE_TYPE)
            if device_type & 0xFFFF != DEVICE_PROFILE:
                raise ProtocolError(f"node {nid}: device type 0x{device_type:08X} is not CiA 408")

    @property
    def sends_acceleration(self) -> bool:
        """Some node sends its table acceleration (TPDO3, a shake-table node), since :meth:`start`."""
        return bool(self._tpdo3_ids)

    def start(self, control_word: int = CW_D | CW_H | CW_M) -> None:
        """NMT start every node and enable it (default: ACTIVE); counters restart."""
        self.set_phase("service")
        self._tpdo3_ids, self._tpdo4_ids = {}, {}
        for i, nid in enumerate(self.node_ids):
            cob = self.sdo_read(nid, (0x1802, 1))   # TPDO3 (acceleration) on shake tables only
            if not cob & 0x80000000:
                self._tpdo3_ids[cob & 0x7FF] = i
            cob = self.sdo_read(nid, (0x1803, 1))   # TPDO4 (an emulator's truth) when enabled
            if not cob & 0x80000000:
                self._tpdo4_ids[cob & 0x7FF] = i
        self.true_x = [0.0] * len(self.node_ids) if len(self._tpdo4_ids) == len(self.node_ids) else None
        self._opt = self._optional_tpdos()
        for nid in self.node_ids:
            self.nodes[nid].nmt.send_command(0x01)
        for nid in self.node_ids:
            self.sdo_write(nid, Obj.CONTROL_WORD, control_word)
        want = status_state_for(control_word)
        for nid in self.node_ids:
            state = status_state(self.sdo_read(nid, Obj.STATUS_WORD))
            if state != want:
                raise ProtocolError(f"node {nid}: in {state.name} after control word 0x{control_word:04X}, expected {want.name}")
        self.k = 0
        self.fault = None

    def halt(self) -> None:
        """Soft abort: NMT pre-operational (an ACTIVE node goes to HOLD), then reset faults."""
        self.set_phase("service")
        for nid in self.node_ids:
            self.nodes[nid].nmt.send_command(0x80)
        for nid in self.node_ids:
            if status_state(self.sdo_read(nid, Obj.STATUS_WORD)) in (DeviceState.FAULT_HOLD, DeviceState.FAULT_DISABLED):
                self.sdo_write(nid, Obj.CONTROL_WORD, CW_D | CW_H | CW_R)

    def close(self) -> None:
        """Stop the notifier thread (the bus stays open)."""
        self.set_phase("cyclic")

    def enable_truth(self, on: bool = True) -> None:
        """Switch the nodes' diagnostic TPDO4 (an emulator's noise-free position) on or off.

        Only an emulated node has the object behind it (0x2014): real devices abort the SDO
        write, and their truth stays unknown.  Takes effect at the next :meth:`start`.
        """
        for nid in self.node_ids:
            cob = self.sdo_read(nid, (0x1803, 1))
            self.sdo_write(nid, (0x1803, 1), (cob & ~0x80000000) if on else (cob | 0x80000000))

    def declare_period(self, period: float) -> None:
        """Communication cycle period (0x1006, CiA 301 §7.5.2.6) on every node: the SYNC period of
        a real-time run, so that an emulator host polls for the SYNC it expects; 0 for lockstep."""
        for nid in self.node_ids:
            self.sdo_write(nid, Obj.CYCLE_PERIOD, int(round(period * 1e6)))

    # ------------------------------------------------------------------ cyclic path
    def send_setpoints(self, setpoints: Sequence[float], k: int) -> None:
        """RPDO1 with the position set-points (m) and the step counter ``k``."""
        pack, send, hook = self.rpdo1.pack, self.bus.send, self.frame_hook
        counter = k & 0xFFFF
        for msg, sp in zip(self._rpdo_msgs, setpoints):
            msg.data = bytearray(pack(_nm(sp), counter))
            send(msg)
            if hook is not None:
                hook("tx", msg.arbitration_id, msg.data, k)

    def send_valve_commands(self, commands: Sequence[float], k: int) -> None:
        """RPDO2 with the servo-valve commands (closed-loop spool mode; m of error) and ``k``."""
        pack, send, hook = self.rpdo2.pack, self.bus.send, self.frame_hook
        counter = k & 0xFFFF
        for msg, v in zip(self._valve_msgs, commands):
            msg.data = bytearray(pack(_nm(v), counter))
            send(msg)
            if hook is not None:
                hook("tx", msg.arbitration_id, msg.data, k)

    def send_commands(self, values: Sequence[float], *, valve: bool = False) -> None:
        """The RPDO set-points (or, ``valve=True``, servo-valve commands) of the coming cycle."""
        if self._phase != "cyclic":
            self.set_phase("cyclic")
        (self.send_valve_commands if valve else self.send_setpoints)(values, self.k + 1)

    def sync(self, deadline: float, *, poll: bool = False) -> bool:
        """SYNC, then receive this cycle's TPDOs from every node until ``deadline``.

        Parameters
        ----------
        deadline : float
            ``time.monotonic()`` seconds.
        poll : bool
            Never block on the bus (real time: a blocked process wakes up late on a virtual
            machine: bench/vm_wakeup.py), spinning on non-blocking reads instead.

        Returns
        -------
        bool
            True when every TPDO of the cycle arrived; ``x``, ``f``, ``status`` (and ``a`` on
            shake tables) hold the newest values, partly of the previous cycle when False.
        """
        if self._phase != "cyclic":
            self.set_phase("cyclic")
        k = self.k = self.k + 1
        self.sync_time = t0 = time.monotonic()
        self.bus.send(self._sync_msg)
        if self.frame_hook is not None:
            self.frame_hook("tx", SYNC_ID, b"", k)
        self._stale = None
        complete = self._intake(k, deadline, poll)
        self.latency = time.monotonic() - t0 if complete else float("nan")
        return complete

    def cycle(self, setpoints: Sequence[float], *, valve: bool = False) -> tuple[list[float], list[float], list[int]]:
        """Lockstep: set-points, SYNC, then wait (``tpdo_timeout``) for this cycle's TPDOs.

        Parameters
        ----------
        setpoints : sequence of float
            Position set-points (m), one per node; with ``valve=True`` servo-valve commands
            (RPDO2, for nodes in closed-loop spool mode, where the host closes the loop).

        Returns
        -------
        x, f, status : lists (one entry per node)
            Measured displacement (m), force (N) and status word.
        """
        self.send_commands(setpoints, valve=valve)
        if not self.sync(time.monotonic() + self.tpdo_timeout):
            raise TimeoutError(self.missing_tpdos_message())
        return self.x, self.f, self.status

    def missing_tpdos_message(self) -> str:
        """Why the last cycle's TPDOs did not all arrive (for the error a lockstep run raises)."""
        hint = ""
        if self._stale is not None:
            cob, counter = self._stale
            hint = f"; TPDO 0x{cob:03X} still counts {counter}: the node missed a SYNC"
        return f"no TPDOs of cycle {self.k} within {self.tpdo_timeout:.3f} s on {self.bus.channel_info}{hint}"

    def _intake(self, k: int, deadline: float, poll: bool = False) -> bool:
        """Receive until every node's TPDO1 and TPDO2 (and TPDO3, TPDO4 where on) of cycle ``k`` are in."""
        want = k & 0xFFFF
        n = len(self.node_ids)
        got1, got2 = [False] * n, [False] * n
        opt = self._opt   # TPDO3 (acceleration), TPDO4 (an emulator's truth), where sent
        got_opt: set[int] = set()
        extra = self.cyclic_tpdos
        got_extra: set[int] = set()
        need = 2 * n + len(opt) + len(extra)
        recv, clock = self.bus.recv, time.monotonic
        t1, t2 = self._tpdo1_ids, self._tpdo2_ids
        u1, u2 = _strict(self.tpdo1), _strict(self.tpdo2)
        while need:
            now = clock()
            if now >= deadline:
                self._check_heartbeats(now)
                return False
            msg = recv(0.0 if poll else min(deadline - now, 0.05))
            if msg is None:
                # heartbeats are judged with the bus read up to now: after a pause of the loop
                # (the predicted policy waits seconds for its agreed start) the socket holds
                # the heartbeats that came meanwhile, behind the frames sent before the pause
                self._check_heartbeats(clock())
                continue
            cob = msg.arbitration_id
            if self.frame_hook is not None:
                self.frame_hook("rx", cob, msg.data, k)
            i = t1.get(cob)
            if i is not None:
                pos, counter, status = u1(msg.data)
                if self._counter_ok(counter, want, cob) and not got1[i]:
                    self.x[i], self.status[i] = pos * POSITION_UNIT, status
                    got1[i] = True
                    need -= 1
                continue
            i = t2.get(cob)
            if i is not None:
                force, counter = u2(msg.data)
                if self._counter_ok(counter, want, cob) and not got2[i]:
                    self.f[i] = force * FORCE_UNIT
                    got2[i] = True
                    need -= 1
                continue
            o = opt.get(cob)
            if o is not None:
                i, unpack, values, unit = o
                value, counter = unpack(msg.data)
                if self._counter_ok(counter, want, cob) and cob not in got_opt:
                    values[i] = value * unit
                    got_opt.add(cob)
                    need -= 1
                continue
            handler = extra.get(cob)
            if handler is not None:
                if handler(msg.data, want) and cob not in got_extra:
                    got_extra.add(cob)
                    need -= 1
                continue
            self._other(cob, msg.data)
        self._check_heartbeats(clock())   # every frame queued before this cycle's TPDOs is read
        return True

    def _optional_tpdos(self) -> dict:
        """cob -> (node index, unpack, the list it fills, unit) of the TPDOs only some nodes send."""
        opt = {cob: (i, _strict(self.tpdo3), self.a, ACCELERATION_UNIT) for cob, i in self._tpdo3_ids.items()}
        if self.true_x is not None:   # every node sends it, or the truth stays unknown
            opt.update({cob: (i, _strict(self.tpdo4), self.true_x, POSITION_UNIT) for cob, i in self._tpdo4_ids.items()})
        return opt

    def _counter_ok(self, counter: int, want: int, cob: int) -> bool:
        kind = self.counters.classify(counter, want)
        if kind == CURRENT:
            return True
        if kind == AHEAD:
            raise ProtocolError(f"TPDO 0x{cob:03X}: cycle counter {counter}, expected {want}: "
                                "the node skipped or repeated a SYNC")
        self._stale = (cob, counter)
        return False  # a stale TPDO of an earlier cycle (a late one after a missed deadline)

    def _malformed(self, cob: int, data) -> None:
        """Count and log a frame that breaks its protocol's layout (it is otherwise ignored)."""
        self.malformed_frames += 1
        log.warning("CAN 0x%03X: malformed frame of %d bytes ignored (%s)", cob, len(data), bytes(data).hex())

    def _other(self, cob: int, data) -> None:
        if HEARTBEAT_BASE < cob <= HEARTBEAT_BASE + 127:
            self._on_heartbeat(cob, data, 0.0)
            if len(data) != 1:
                return
            state = data[0] & 0x7F
            if state in (NmtState.BOOTUP, NmtState.STOPPED) and self.k:
                raise LinkSilentError(f"node {cob - HEARTBEAT_BASE} left OPERATIONAL (heartbeat state "
                                      f"{NmtState(state).name}): it rebooted or shut down")
        elif EMCY_BASE < cob <= EMCY_BASE + 127:
            self._on_emcy(cob, data, 0.0)

    def _check_heartbeats(self, now: float) -> None:
        limit = self.heartbeat_timeout
        for nid in self.all_ids:
            last = self.last_heartbeat.get(nid)
            if last is not None and now - last > limit:
                raise LinkSilentError(
                    f"node {nid} is silent: no heartbeat for {now - last:.3f} s (timeout {limit:.3f} s); test aborted")


def _strict(codec: PdoCodec):
    """``codec.unpack`` that answers a TPDO of the wrong length with a ProtocolError (the node's
    mapping is not the one configured), not a struct.error out of the cyclic loop."""
    unpack, size = codec.unpack, len(codec)

    def strict(data):
        try:
            return unpack(data)
        except struct.error:
            raise ProtocolError(f"TPDO of {len(data)} bytes where the mapping {codec.keys} has {size}: "
                                "the node's PDO mapping is not the configured one") from None

    return strict


def status_state_for(control_word: int) -> DeviceState:
    """The device state a control word asks for."""
    if not (control_word & CW_D and control_word & CW_H):
        return DeviceState.DISABLED
    return DeviceState.ACTIVE if control_word & CW_M else DeviceState.HOLD


def _nm(value: float) -> int:
    v = round(value / POSITION_UNIT)
    return min(max(v, -(2 ** 31)), 2 ** 31 - 1)


