"""An emulated CiA 408 servo-hydraulic actuator controller: one CANopen node.

The node is the device side of the CAN wire (CANopen CiA 301 and the fluid-power profile CiA 408):
an object dictionary typed by the
shipped EDS (``bus/data/rths_actuator.eds``), NMT slave, SDO server, heartbeat producer,
RPDO set-points, TPDO sensor values on SYNC, EMCY on every fault, the CiA 408 device state
machine and the device-level watchdogs and limits.  It keeps no socket: it consumes frames and
returns the frames to send, as ``(cob_id, data)`` tuples, so that one
:class:`~rths.emulator.host.EmulatorHost` can run several nodes on one bus around one coupled
physics model.

Control (CiA 408 control modes, 0x6043)
---------------------------------------
- *axis position* (9): the node closes the inner displacement loop (the RTHS servo-controller);
  the RPDO1 set-point 0x2000 is the displacement command.
- *closed-loop spool* (2): the host closes the loop and sends the servo-valve command 0x2001
  (RPDO2) directly; the node's servo-controller is bypassed.

Spool objects (CiA 408 0x6300, 0x6301)
--------------------------------------
0x6300.1 *spool position set-point* (rw) and 0x6301.1 *spool position actual value* (ro) are
INTEGER16 and PDO-mappable, scaled as CiA 408 scales spool positions: 16384 counts = 100 % of
the rated spool stroke (:data:`~rths.bus.canopen_proto.SPOOL_FULL_SCALE`).

- *Set-point*: 100 % is the D/A full-scale valve command of the benchmark, 3.8 V x 7.89 mm/V =
  29.982 mm of valve input (:data:`VALVE_FULL_SCALE`), so one count is 1.830 um, eight LSBs of
  the 18-bit D/A (0.229 um).  16 bits cannot carry the converter's 18-bit resolution, which is
  why the rths master commands the vendor object 0x2001 (INT32, nm); 0x6300 is the profile
  object a generic CiA 408 master writes.  In closed-loop spool mode the node takes the valve
  command from either: a write to one (SDO or RPDO) updates the other in its own units
  (``0x2001 = round(counts x 1829.96 nm)``; 0x6300 saturates at the INT16 range, +/-200 %), so
  the last one written wins and an SDO read of either returns the command.  Spool mode is open
  loop (the host closes the loop): on the benchmark specimen one count moves the actuator
  statically by ``a1b0 / (b2 a3 ke)`` x 1.83 um = 99 um.
- *Actual value*: with the physical plant (``plant = "physical"``,
  :class:`~rths.emulator.transfer_system.PhysicalTransferSystem`) the model's spool position
  over its rated opening ``x_v,max`` (the host sets :attr:`CanNode.spool_feedback`); the
  benchmark plant's servo-valve is a transfer function without a spool state, so there the node
  reports the valve input it applied (metres of error, below) over the same 29.982 mm as the
  set-point.  The two scales differ on the physical plant: its spool is fully open at a valve
  input of ``current_limit / kp`` (7.95 mm, 4343 counts of 0x6300, for the default actuator).

The transfer system of the benchmark (Silva et al., MSSP 2020) has its servo-controller folded in:
valve input ``a1b0 (g u - x)``.  The node realises a servo-valve input ``v`` (metres of error) by
commanding ``u = (v + x) / g`` with the true displacement ``x`` at the start of the sample, so
that with ``kp = 1, ki = 0`` axis-position mode commands exactly ``u = x_sp`` (the benchmark
plant untouched), other gains give ``v = kp e + ki sum(e dt)``, and spool mode and the fail-safe
(``v = 0``, DISABLED) follow to first order in the sample period.

References
----------
CiA 301 v4.2.0 (CANopen application layer); CiA 408 v2.0 (device profile fluid power technology
proportional valves and hydrostatic transmissions), CAN in Automation.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

from rths.bus.canopen_proto import (
    ABORT,
    ACCELERATION_UNIT,
    CW_D,
    CW_H,
    CW_M,
    CW_R,
    EMCY_BASE,
    FORCE_UNIT,
    HEARTBEAT_BASE,
    POSITION_UNIT,
    SDO_RX_BASE,
    SDO_TX_BASE,
    SPOOL_FULL_SCALE,
    STATE_SHIFT,
    ControlMode,
    DeviceState,
    Emcy,
    NmtCommand,
    NmtState,
    Obj,
    ObjectStore,
    PdoCodec,
    SdoAbort,
    SdoServer,
    eds_path,
    pdo_mapping,
)

from .sensors import DISPLACEMENT_M_PER_V, FULL_SCALE_V

__all__ = ["CanNode", "PdoDevice", "Frame", "VALVE_FULL_SCALE", "spool_counts"]

Frame = tuple[int, bytes]
_HOLD_STATES = (DeviceState.HOLD, DeviceState.FAULT_HOLD)
_OFF_STATES = (DeviceState.NOT_READY, DeviceState.INIT, DeviceState.DISABLED,
               DeviceState.FAULT_DISABLED, DeviceState.FAULT_REACTION)
_INT32 = (-(2 ** 31), 2 ** 31 - 1)
_INT16 = (-(2 ** 15), 2 ** 15 - 1)
#: 100 % of the CiA 408 spool set-point (m of valve input): the benchmark's D/A full scale,
#: 3.8 V x 7.89 mm/V = 29.982 mm.
VALVE_FULL_SCALE = FULL_SCALE_V * DISPLACEMENT_M_PER_V
#: 0x2001 units (nm) per 0x6300 count: 1829.96.
_NM_PER_COUNT = VALVE_FULL_SCALE / SPOOL_FULL_SCALE / POSITION_UNIT


def _scaled(value: float, unit: float) -> int:
    """``value / unit`` rounded and saturated to INT32."""
    if not math.isfinite(value):
        return 0
    return min(max(round(value / unit), _INT32[0]), _INT32[1])


def spool_counts(fraction: float) -> int:
    """A fraction of 100 % as CiA 408 INTEGER16 counts (16384 = 100 %), rounded and saturated.

    Infinities saturate; NaN (a diverged physics) reads 0.
    """
    counts = fraction * SPOOL_FULL_SCALE
    if counts != counts:
        return 0
    return round(min(max(counts, float(_INT16[0])), float(_INT16[1])))


#: RPDO1 communication parameter, event timer (ms): the set-point watchdog (CiA 301, 7.5.2.35)
RPDO1_EVENT_TIMER = (0x1400, 5)


class PdoDevice:
    """What every emulated CANopen device of rths shares: PDO mapping checks on SDO writes, the
    PDOs compiled at NMT start, the heartbeat period (0x1017) and the outbox of frames.

    A subclass has ``store`` (an :class:`~rths.bus.canopen_proto.ObjectStore`), ``nmt`` and
    ``_outbox``; ``n_rpdo``/``n_tpdo`` say how many PDOs its object dictionary defines and
    :meth:`_rpdo_entry` what an RPDO entry holds.
    """

    n_rpdo = 2
    n_tpdo = 4

    def _pdo_write(self, index: int, sub: int):
        def hook(value) -> None:
            if self.nmt == NmtState.OPERATIONAL:
                raise SdoAbort(ABORT["state"], "change PDO parameters in PRE-OPERATIONAL")
            if index >= 0x1600 and index & 0xFF < 0x10 and sub == 0 and value:
                lookup = dict(self.store.values)
                lookup[(index, 0)] = value
                PdoCodec(self.store.od, pdo_mapping(lookup.__getitem__, index))
        return hook

    def _rpdo_entry(self, codec: PdoCodec):
        return codec

    def _compile_pdos(self) -> None:
        values = self.store.values
        self._rpdo = {}
        for k in range(self.n_rpdo):
            cob = values[(0x1400 + k, 1)]
            if not cob & 0x80000000 and values[(0x1600 + k, 0)]:
                codec = PdoCodec(self.store.od, pdo_mapping(values.__getitem__, 0x1600 + k))
                self._rpdo[cob & 0x7FF] = self._rpdo_entry(codec)
        self._tpdo = []
        for k in range(self.n_tpdo):
            cob = values[(0x1800 + k, 1)]
            if not cob & 0x80000000 and values[(0x1A00 + k, 0)]:
                self._tpdo.append((cob & 0x7FF, PdoCodec(self.store.od, pdo_mapping(values.__getitem__, 0x1A00 + k))))

    def _heartbeat_period(self) -> float:
        return self.store.values[(0x1017, 0)] * 1e-3

    def _drain(self) -> list[Frame]:
        frames, self._outbox = self._outbox, []
        return frames

    def tick(self, now: float) -> list[Frame]:
        """Time-driven duties: heartbeat producer (0x1017) and the set-point watchdog (0x1400.5).

        The watchdog (the subclass's ``_watchdog``) is armed from the first RPDO1 (``_armed``); a
        gap longer than the event timer is a set-point timeout (EMCY 0x8250).
        """
        period = self._heartbeat_period()
        if period > 0 and self._next_heartbeat > now + period:  # 0x1017 was shortened
            self._next_heartbeat = now + period
        if period > 0 and now >= self._next_heartbeat:
            self._outbox.append((HEARTBEAT_BASE + self.node_id, bytes((self.nmt,))))
            self._next_heartbeat = max(self._next_heartbeat + period, now)
        self._watchdog(now)
        return self._drain()

    def next_deadline(self) -> float:
        """When :meth:`tick` next has something to do (``inf`` if never)."""
        deadline = self._next_heartbeat if self._heartbeat_period() > 0 else math.inf
        timer = self.store.values[RPDO1_EVENT_TIMER]
        if timer and self._armed():
            deadline = min(deadline, self._last_rpdo + timer * 1e-3)
        return deadline


class CanNode(PdoDevice):
    """One emulated CiA 408 actuator controller.

    Parameters
    ----------
    node_id : int
        CANopen node id, 1-127.
    dt : float
        The physics sample period (s); the SYNC period is ``samples_per_sync * dt``.
    gain : float
        The command gain ``g`` of the transfer system (the benchmark's 1.0261).
    settings : dict, optional
        Initial object values, ``{(index, sub): value}`` (from the emulator configuration).
    eds : path, optional
        The EDS; defaults to the shipped one.

    Attributes
    ----------
    state : DeviceState
        The CiA 408 device state.
    nmt : NmtState
        The NMT state.
    on_physics_change : callable or None
        Called with the node when noise settings change or 0x2050.3 asks for a physics reset.
    spool_feedback : callable or None
        Returns the plant's spool position as a fraction of its rated opening, for 0x6301 (the
        host sets it for the physical plant); None: 0x6301 reports the valve input the node
        applied, as a fraction of :data:`VALVE_FULL_SCALE`.
    """

    def __init__(self, node_id: int, dt: float, gain: float = 1.0, settings: dict | None = None,
                 eds=None) -> None:
        self._eds = eds or eds_path()
        self._settings = dict(settings or {})
        self.store = ObjectStore(self._eds, node_id)
        self.node_id = node_id
        self.dt = float(dt)
        self.gain = float(gain)
        self.sdo = SdoServer(self.store)
        self.on_physics_change: Callable[[CanNode], None] | None = None
        self.spool_feedback: Callable[[], float] | None = None
        self._valve_input = 0.0  # m of error, the last valve input commanded (0x6301)
        self._load_settings()
        self.state = DeviceState.NOT_READY
        self.nmt = NmtState.BOOTUP
        self.cycle = 0
        self.faults: list[Emcy] = []
        self.fault_detail = ""
        self._integral = 0.0
        self._last_rpdo = None
        self._next_heartbeat = 0.0
        self._rpdo: dict[int, tuple[PdoCodec, Callable[[], None] | None]] = {}
        self._tpdo: list[tuple[int, PdoCodec]] = []
        self._outbox: list[Frame] = []

    # ------------------------------------------------------------------ life cycle
    def boot(self, now: float) -> list[Frame]:
        """Power on: INIT, then DISABLED in NMT PRE-OPERATIONAL; returns the boot-up message."""
        self.state = DeviceState.INIT
        self.cycle = 0
        self._integral = 0.0
        self.state = DeviceState.DISABLED
        self.nmt = NmtState.PRE_OPERATIONAL
        self._update_status()
        self._next_heartbeat = now + self._heartbeat_period()
        return [(HEARTBEAT_BASE + self.node_id, bytes((NmtState.BOOTUP,)))]

    def shutdown(self) -> list[Frame]:
        """Final frames on a clean shutdown: EMCY 0xFF10 with the state, heartbeat STOPPED."""
        self._enter(DeviceState.DISABLED)
        self.nmt = NmtState.STOPPED
        frames = [self._emcy_frame(0xFF10)]
        frames.append((HEARTBEAT_BASE + self.node_id, bytes((NmtState.STOPPED,))))
        return frames

    # ------------------------------------------------------------------ frame intake
    def handle(self, cob_id: int, data: bytes, now: float) -> list[Frame]:
        """Consume one frame addressed to this node (NMT, RPDO, SDO); return frames to send."""
        nid = self.node_id
        if cob_id == 0:
            if len(data) >= 2 and data[1] in (0, nid):
                self._nmt(data[0], now)
        elif cob_id == SDO_RX_BASE + nid:
            response = self.sdo.handle(bytes(data))
            if response is not None:
                self._outbox.append((SDO_TX_BASE + nid, response))
        elif cob_id in self._rpdo and self.nmt == NmtState.OPERATIONAL:
            codec, mirror = self._rpdo[cob_id]
            try:
                values = codec.unpack(data)
            except struct.error:
                return self._drain()
            for key, value in zip(codec.keys, values):
                self.store[key] = value
            if mirror is not None:  # a mapped 0x2001 or 0x6300: the other follows
                mirror()
            self._last_rpdo = now
        return self._drain()

    def _nmt(self, command: int, now: float) -> None:
        if command == NmtCommand.START:
            try:
                self._compile_pdos()
            except SdoAbort as exc:  # a bad mapping: stay pre-operational, tell the master
                self._fault(0x6100, DeviceState.FAULT_DISABLED, str(exc))
                return
            self.nmt = NmtState.OPERATIONAL
            self.cycle = 0
            self._last_rpdo = None
        elif command in (NmtCommand.STOP, NmtCommand.PRE_OPERATIONAL):
            if self.state == DeviceState.ACTIVE:
                self._enter(DeviceState.HOLD)  # a soft abort commands HOLD
            self.nmt = NmtState.STOPPED if command == NmtCommand.STOP else NmtState.PRE_OPERATIONAL
        elif command in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            if command == NmtCommand.RESET_NODE:
                self.store = ObjectStore(self._eds, self.node_id)
                self.sdo = SdoServer(self.store)
                self._load_settings()
                if self.on_physics_change is not None:
                    self.on_physics_change(self)
            self._outbox.extend(self.boot(now))

    # ------------------------------------------------------------------ cyclic path
    def command(self, x: float) -> float:
        """The transfer-system command for the next physics sample (``x``: true displacement)."""
        state = self.state
        g = self.gain
        if state == DeviceState.ACTIVE:
            if self.store.values[Obj.CONTROL_MODE] == ControlMode.CLOSED_LOOP_SPOOL:
                self._valve_input = v = self.store.values[Obj.VALVE_COMMAND] * POSITION_UNIT
                return (v + x) / g
            setpoint = self.store.values[Obj.POSITION_SETPOINT] * POSITION_UNIT
        elif state in _HOLD_STATES:
            setpoint = self.store.values[Obj.HOLD_SETPOINT] * POSITION_UNIT
        else:
            self._valve_input = 0.0
            return x / g  # hydraulic fail-safe: valve centred
        kp = self.store.values[Obj.KP]
        ki = self.store.values[Obj.KI]
        error = g * setpoint - x
        if kp == 1.0 and ki == 0.0:
            self._valve_input = error
            return setpoint  # exactly the benchmark plant's command
        self._integral += error * self.dt
        self._valve_input = v = kp * error + ki * self._integral
        return (v + x) / g

    def publish(self, xm: float, fm: float, am: float, true: tuple[float, float, float],
                now: float) -> list[Frame]:
        """After the physics of one SYNC: limits, watchdog, then the TPDOs (and EMCYs).

        ``xm, fm, am`` are the measured displacement, force and acceleration; ``true`` the
        noise-free ``(x, v, f)`` the limits are checked on (as :class:`EmulatedSetup` does).
        """
        values = self.store.values
        values[Obj.POSITION_ACTUAL] = _scaled(xm, POSITION_UNIT)
        values[Obj.POSITION_TRUE] = _scaled(true[0], POSITION_UNIT)
        values[Obj.FORCE_ACTUAL] = _scaled(fm, FORCE_UNIT)
        values[Obj.ACCELERATION_ACTUAL] = _scaled(am, ACCELERATION_UNIT)
        feedback = self.spool_feedback
        values[Obj.SPOOL_ACTUAL] = spool_counts(feedback() if feedback is not None
                                                else self._valve_input / VALVE_FULL_SCALE)
        if self.nmt != NmtState.OPERATIONAL:
            return self._drain()
        self.cycle = (self.cycle + 1) & 0xFFFF
        values[Obj.CYCLE_COUNTER] = self.cycle
        self._check(*true, now)
        frames = self._outbox
        for cob_id, codec in self._tpdo:
            frames.append((cob_id, codec.pack(*[values[k] for k in codec.keys])))
        return self._drain()

    def _armed(self) -> bool:
        """The set-point watchdog runs: ACTIVE, once the first RPDO1 came."""
        return self.state == DeviceState.ACTIVE and self._last_rpdo is not None

    # ------------------------------------------------------------------ faults
    def _check(self, x: float, v: float, f: float, now: float) -> None:
        """Device limits on the true values, reached at ``|value| >= limit`` (as rths.emulator.Limits)."""
        if self.state in (DeviceState.FAULT_HOLD, DeviceState.FAULT_DISABLED):
            return
        values = self.store.values
        if not abs(x) < values[Obj.STROKE_LIMIT]:
            self._fault(0xFF01, DeviceState.FAULT_HOLD, f"stroke |x| = {abs(x) * 1e3:.3f} mm")
        elif not abs(v) < values[Obj.VELOCITY_LIMIT]:
            self._fault(0xFF02, DeviceState.FAULT_HOLD, f"velocity |v| = {abs(v) * 1e3:.1f} mm/s")
        elif not abs(f) < values[Obj.FORCE_LIMIT]:
            self._fault(0xFF03, DeviceState.FAULT_HOLD, f"force |f| = {abs(f):.1f} N")
        else:
            self._watchdog(now)

    def _watchdog(self, now: float) -> None:
        timer = self.store.values[Obj.RPDO1_EVENT_TIMER]
        if (timer and self.state == DeviceState.ACTIVE and self.nmt == NmtState.OPERATIONAL
                and self._last_rpdo is not None and now - self._last_rpdo > timer * 1e-3):
            self._fault(0x8250, DeviceState.FAULT_HOLD, f"no RPDO1 for {timer} ms")

    def _fault(self, code: int, target: DeviceState, detail: str = "") -> None:
        """FAULT_REACTION: send an EMCY, then enter FAULT_HOLD or FAULT_DISABLED."""
        self.state = DeviceState.FAULT_REACTION
        self.store[Obj.LAST_FAULT] = code
        self.store[Obj.ERROR_REGISTER] = 0x81 if code >= 0xFF00 else 0x11 if code >> 12 == 8 else 0x01
        self._enter(target)
        self._outbox.append(self._emcy_frame(code))
        self.fault_detail = detail

    def _emcy_frame(self, code: int) -> Frame:
        """EMCY with vendor bytes: device state, cycle counter (u16), 2 zero bytes."""
        register = self.store.values[Obj.ERROR_REGISTER]
        emcy = Emcy(code, register, struct.pack("<BH2x", self.state, self.cycle))
        self.faults.append(emcy)
        return (EMCY_BASE + self.node_id, emcy.encode())

    # ------------------------------------------------------------------ state machine
    def _enter(self, state: DeviceState) -> None:
        if state in _HOLD_STATES and self.state not in _HOLD_STATES and self.store.values[Obj.LATCH_HOLD]:
            self.store[Obj.HOLD_SETPOINT] = self.store.values[Obj.POSITION_ACTUAL]
        if state == DeviceState.ACTIVE:
            self._integral = 0.0
            self._last_rpdo = None  # the event timer runs from the first RPDO (CiA 301 7.5.2.35)
        self.state = state
        self._update_status()

    def _update_status(self) -> None:
        bits = {DeviceState.DISABLED: 0, DeviceState.HOLD: CW_D | CW_H,
                DeviceState.ACTIVE: CW_D | CW_H | CW_M, DeviceState.FAULT_HOLD: CW_D | CW_H | CW_R,
                DeviceState.FAULT_DISABLED: CW_R, DeviceState.FAULT_REACTION: CW_R}.get(self.state, 0)
        self.store[Obj.STATUS_WORD] = bits | int(self.state) << STATE_SHIFT

    def _control_word(self, word: int) -> None:
        state = self.state
        if state in (DeviceState.FAULT_HOLD, DeviceState.FAULT_DISABLED):
            if not word & CW_R:
                raise SdoAbort(ABORT["state"], "a fault is present: set R (bit 3) to reset it")
            self.store[Obj.ERROR_REGISTER] = 0
            self._outbox.append(self._emcy_frame(0x0000))
            self._enter(DeviceState.HOLD if state == DeviceState.FAULT_HOLD and word & CW_D else DeviceState.DISABLED)
            return
        if not word & CW_D:
            target = DeviceState.DISABLED
        elif not word & CW_H:
            target = DeviceState.DISABLED
        elif word & CW_M:
            target = DeviceState.ACTIVE
        else:
            target = DeviceState.HOLD
        if target == DeviceState.ACTIVE and state == DeviceState.DISABLED:
            self._enter(DeviceState.HOLD)  # DISABLED -> HOLD -> ACTIVE
        if target != self.state:
            self._enter(target)

    # ------------------------------------------------------------------ SDO hooks
    def _load_settings(self) -> None:
        """Object values from the configuration over the EDS defaults, then the SDO hooks."""
        self.store[Obj.SAMPLE_RATE] = round(1.0 / self.dt)
        for key, value in self._settings.items():
            self.store.variable(*key)
            self.store[key] = value
        self._install_hooks()

    def _install_hooks(self) -> None:
        store = self.store
        store.on_write(*Obj.CONTROL_WORD, self._control_word)
        store.on_write(*Obj.CONTROL_MODE, self._set_control_mode)
        store.on_write(*Obj.VALVE_COMMAND, self._valve_command_written)
        store.on_write(*Obj.SPOOL_SETPOINT, self._spool_setpoint_written)
        for key in (Obj.STROKE_LIMIT, Obj.VELOCITY_LIMIT, Obj.FORCE_LIMIT):
            store.on_write(*key, _positive(key))
        for key in (Obj.NOISE_DISPLACEMENT, Obj.NOISE_FORCE, Obj.NOISE_SEED, Obj.NOISE_ENABLED):
            store.on_write(*key, self._physics_write(key))
        store.on_write(*Obj.RESET_PHYSICS, self._reset_physics)
        for base in (0x1400, 0x1401, 0x1600, 0x1601, 0x1800, 0x1801, 0x1802, 0x1A00, 0x1A01, 0x1A02):
            for sub in range(0, 9):
                if (base, sub) in store.values:
                    store.on_write(base, sub, self._pdo_write(base, sub))

    def _set_control_mode(self, mode: int) -> None:
        if mode not in (ControlMode.AXIS_POSITION, ControlMode.CLOSED_LOOP_SPOOL):
            raise SdoAbort(ABORT["range"], "control mode: 9 axis position or 2 closed-loop spool")
        if self.state == DeviceState.ACTIVE:
            raise SdoAbort(ABORT["state"], "change the control mode in HOLD or DISABLED")

    def _valve_command_written(self, nm: int) -> None:
        """0x2001 written (nm of valve input): 0x6300 follows in CiA 408 counts."""
        self.store[Obj.SPOOL_SETPOINT] = spool_counts(nm * POSITION_UNIT / VALVE_FULL_SCALE)

    def _spool_setpoint_written(self, counts: int) -> None:
        """0x6300 written (CiA 408 counts): 0x2001, which the spool mode applies, follows in nm."""
        self.store[Obj.VALVE_COMMAND] = round(counts * _NM_PER_COUNT)

    def _mirror_for(self, codec: PdoCodec) -> Callable[[], None] | None:
        """After an RPDO: copy the valve command mapped last (0x2001 or 0x6300) into the other."""
        spool = [key for key in codec.keys if key in (Obj.VALVE_COMMAND, Obj.SPOOL_SETPOINT)]
        if not spool:
            return None
        key = spool[-1]
        hook = self._valve_command_written if key == Obj.VALVE_COMMAND else self._spool_setpoint_written
        return lambda: hook(self.store.values[key])

    def _physics_write(self, key):
        def hook(value) -> None:
            if self.state == DeviceState.ACTIVE:
                raise SdoAbort(ABORT["state"], "change noise settings outside ACTIVE")
            if key in (Obj.NOISE_DISPLACEMENT, Obj.NOISE_FORCE) and not value >= 0:
                raise SdoAbort(ABORT["range"])
            self.store[key] = value
            if self.on_physics_change is not None:
                self.on_physics_change(self)
        return hook

    def _reset_physics(self, value: int) -> None:
        if self.state == DeviceState.ACTIVE:
            raise SdoAbort(ABORT["state"], "reset the physics outside ACTIVE")
        if value and self.on_physics_change is not None:
            self.store[Obj.RESET_PHYSICS] = value
            self.on_physics_change(self)
            self.store[Obj.RESET_PHYSICS] = 0
        self._integral = 0.0

    def _rpdo_entry(self, codec: PdoCodec):
        return codec, self._mirror_for(codec)


def _positive(key):
    def hook(value) -> None:
        if not (math.isfinite(value) and value > 0):
            raise SdoAbort(ABORT["range"], f"0x{key[0]:04X}.{key[1]} must be positive")
    return hook
