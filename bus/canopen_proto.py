"""CANopen (CiA 301) framing for rths: the device side and the fast cyclic codecs.

What lives here
---------------
- COB-ID helpers and the NMT, SYNC, EMCY and heartbeat frame codecs (CiA 301 §7.2).
- :class:`ObjectStore`: a device's object dictionary values, typed by an EDS file (CiA 306)
  parsed with the ``canopen`` package.
- :class:`SdoServer`: the server side of SDO, expedited and segmented, upload and download
  (CiA 301 §7.2.4).  The client side is the ``canopen`` package's.
- :class:`PdoCodec`: hand-written ``struct`` codecs for PDOs compiled from a PDO mapping
  (CiA 301 §7.4.4; struct takes about 0.1 us where cantools takes 1.5 us, measured here).

References
----------
CiA 301 v4.2.0, "CANopen application layer and communication profile", CAN in Automation, 2011.
CiA 306, "Electronic data sheet specification for CANopen".
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any

from canopen import objectdictionary as od_mod
from canopen.objectdictionary import ODVariable

from rths.errors import UserError

__all__ = [
    "NMT_ID", "SYNC_ID", "EMCY_BASE", "HEARTBEAT_BASE", "SDO_TX_BASE", "SDO_RX_BASE",
    "TPDO_BASE", "RPDO_BASE", "NmtCommand", "NmtState", "Emcy", "SdoAbort", "ObjectStore",
    "SdoServer", "PdoCodec", "check_node_id", "encode_nmt", "decode_nmt", "encode_sync",
    "encode_heartbeat", "decode_heartbeat", "pdo_mapping", "ABORT", "eds_path",
    "POSITION_UNIT", "FORCE_UNIT", "ACCELERATION_UNIT", "DEVICE_PROFILE", "SPOOL_FULL_SCALE", "Obj",
    "DeviceState", "ControlMode", "CW_D", "CW_H", "CW_M", "CW_R", "STATE_SHIFT", "EMCY_CODES",
    "status_state",
]

NMT_ID = 0x000
SYNC_ID = 0x080
EMCY_BASE = 0x080
TPDO_BASE = (0x180, 0x280, 0x380, 0x480)
RPDO_BASE = (0x200, 0x300, 0x400, 0x500)
SDO_TX_BASE = 0x580  # server -> client
SDO_RX_BASE = 0x600  # client -> server
HEARTBEAT_BASE = 0x700

#: SDO abort codes used here (CiA 301 Table 22).
ABORT = {
    "toggle": 0x05030000,
    "command": 0x05040001,
    "unsupported": 0x06010000,
    "write_only": 0x06010001,
    "read_only": 0x06010002,
    "no_object": 0x06020000,
    "no_map": 0x06040041,
    "length": 0x06070010,
    "no_sub": 0x06090011,
    "range": 0x06090030,
    "general": 0x08000000,
    "state": 0x08000022,
}


def check_node_id(node_id: int) -> int:
    """Return ``node_id`` if it is a valid CANopen node id (1-127), else raise ValueError."""
    if not isinstance(node_id, int) or not 1 <= node_id <= 127:
        raise ValueError(f"node_id {node_id!r}: a CANopen node id is an integer 1..127")
    return node_id


class NmtCommand(IntEnum):
    """NMT command specifiers (CiA 301 §7.2.8.3.1)."""

    START = 0x01
    STOP = 0x02
    PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(IntEnum):
    """NMT states as a heartbeat reports them (CiA 301 §7.2.8.3.2.1)."""

    BOOTUP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


def encode_nmt(command: NmtCommand, node_id: int = 0) -> bytes:
    """NMT frame data: command specifier, node id (0 addresses every node)."""
    return bytes((int(command), node_id))


def decode_nmt(data: bytes) -> tuple[NmtCommand, int]:
    """Inverse of :func:`encode_nmt`; ValueError for a frame that is not an NMT command."""
    if len(data) != 2:
        raise ValueError(f"NMT frame of {len(data)} bytes: an NMT command has 2 (command, node id)")
    try:
        return NmtCommand(data[0]), data[1]
    except ValueError:
        raise ValueError(f"NMT command specifier 0x{data[0]:02X} is not a CiA 301 command") from None


def encode_sync(counter: int | None = None) -> bytes:
    """SYNC frame data: empty, or the 1-byte SYNC counter (1..240)."""
    return b"" if counter is None else bytes((counter,))


def encode_heartbeat(state: NmtState) -> bytes:
    """Heartbeat (0x700 + node) data: the NMT state."""
    return bytes((int(state),))


def decode_heartbeat(data: bytes) -> NmtState:
    """Inverse of :func:`encode_heartbeat` (the toggle bit, bit 7, is ignored).

    Raises ValueError for a frame that is not a heartbeat (not 1 byte, or an unknown state).
    """
    if len(data) != 1:
        raise ValueError(f"heartbeat frame of {len(data)} bytes: a heartbeat has 1 (the NMT state)")
    try:
        return NmtState(data[0] & 0x7F)
    except ValueError:
        raise ValueError(f"heartbeat state 0x{data[0] & 0x7F:02X} is not a CiA 301 NMT state") from None


_EMCY = struct.Struct("<HB5s")


@dataclass(frozen=True)
class Emcy:
    """An emergency object (CiA 301 §7.2.7): error code, error register, 5 vendor bytes."""

    code: int
    register: int = 0
    vendor: bytes = b"\x00" * 5

    def encode(self) -> bytes:
        return _EMCY.pack(self.code, self.register, self.vendor.ljust(5, b"\x00")[:5])

    @classmethod
    def decode(cls, data: bytes) -> Emcy:
        """An EMCY from its frame data (a short frame is padded with zeros; ValueError past 8 bytes)."""
        if len(data) > 8:
            raise ValueError(f"EMCY frame of {len(data)} bytes: a CAN frame carries at most 8")
        code, register, vendor = _EMCY.unpack(bytes(data).ljust(8, b"\x00"))
        return cls(code, register, vendor)


class SdoAbort(Exception):
    """An SDO transfer aborted with a CiA 301 abort code."""

    def __init__(self, code: int, message: str = "") -> None:
        super().__init__(f"SDO abort 0x{code:08X} {message}".strip())
        self.code = code


# ----------------------------------------------------------------------------------------
# object dictionary values
# ----------------------------------------------------------------------------------------

WriteHook = Callable[[Any], None]


class ObjectStore:
    """The values of a device's object dictionary, typed by an EDS file.

    Parameters
    ----------
    eds : str or Path
        The EDS file (parsed with ``canopen.import_od``; ``$NODEID`` resolved).
    node_id : int
        The node id, 1-127.
    """

    def __init__(self, eds: str | Path, node_id: int) -> None:
        self.node_id = check_node_id(node_id)
        self._vars: dict[tuple[int, int], ODVariable] = {}
        self.values: dict[tuple[int, int], Any] = {}
        self._hooks: dict[tuple[int, int], WriteHook] = {}
        try:
            self.od = od_mod.import_od(str(eds), node_id)
            for index in self.od:
                obj = self.od[index]
                members = [obj] if isinstance(obj, ODVariable) else [obj[s] for s in obj]
                for var in members:
                    self._vars[(var.index, var.subindex)] = var
                    self.values[(var.index, var.subindex)] = _initial(var)
        except UserError as exc:
            raise UserError(f"EDS {eds}: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - configparser and canopen raise many kinds
            raise UserError(f"EDS {eds}: not a valid CiA 306 object dictionary "
                            f"({type(exc).__name__}: {exc}); check the file or use the shipped one") from None

    def variable(self, index: int, sub: int = 0) -> ODVariable:
        """The EDS entry of (index, sub), or :class:`SdoAbort` if there is none."""
        try:
            return self._vars[(index, sub)]
        except KeyError:
            code = ABORT["no_sub"] if any(k[0] == index for k in self._vars) else ABORT["no_object"]
            raise SdoAbort(code, f"0x{index:04X}.{sub}") from None

    def __getitem__(self, key: tuple[int, int]) -> Any:
        return self.values[key]

    def __setitem__(self, key: tuple[int, int], value: Any) -> None:
        """Set a value from the device side (no access check, no hook)."""
        self.values[key] = value

    def on_write(self, index: int, sub: int, hook: WriteHook) -> None:
        """Call ``hook(value)`` before a bus write to (index, sub) is stored; it may raise SdoAbort."""
        self._hooks[(index, sub)] = hook

    def read_bytes(self, index: int, sub: int) -> bytes:
        """Encode (index, sub) for an SDO upload."""
        var = self.variable(index, sub)
        if not var.readable:
            raise SdoAbort(ABORT["write_only"])
        return var.encode_raw(self.values[(index, sub)])

    def write_bytes(self, index: int, sub: int, data: bytes) -> None:
        """Decode and store an SDO download (access, length and hook checked)."""
        var = self.variable(index, sub)
        if not var.writable:
            raise SdoAbort(ABORT["read_only"])
        if var.fixed_size and len(data) != len(var) // 8:
            raise SdoAbort(ABORT["length"])
        value = var.decode_raw(bytes(data))
        hook = self._hooks.get((index, sub))
        if hook is not None:
            hook(value)
        self.values[(index, sub)] = value


def _initial(var: ODVariable) -> Any:
    raw = getattr(var, "default_raw", None)
    if var.value is None and var.default is None and raw not in (None, ""):
        # canopen drops a default it cannot parse; a device must not start from a silent 0
        raise UserError(f"EDS object 0x{var.index:04X}.{var.subindex} ({var.name}): DefaultValue {raw!r} "
                        f"is not a valid value of its data type 0x{var.data_type:04X}")
    if var.value is not None:
        return var.value
    if var.default is not None:
        return var.default
    return b"" if not var.fixed_size else 0


# ----------------------------------------------------------------------------------------
# SDO server
# ----------------------------------------------------------------------------------------


class SdoServer:
    """SDO server: expedited and segmented upload and download (CiA 301 §7.2.4.3).

    ``handle(data)`` takes one request frame (COB-ID 0x600 + node) and returns the response
    (for 0x580 + node), or ``None`` after a client abort.  Block transfer is answered with an
    abort (command specifier not valid).  A frame that is not 8 bytes long (CiA 301 §7.2.4.3)
    is not an SDO request: it is counted in ``ignored`` and gets no answer.
    """

    def __init__(self, store: ObjectStore) -> None:
        self.store = store
        self.ignored = 0
        self._upload: tuple[int, int, bytes, int] | None = None  # index, sub, data, offset
        self._download: tuple[int, int, bytearray] | None = None
        self._toggle = 0

    def handle(self, data: bytes) -> bytes | None:
        if len(data) != 8:
            self.ignored += 1
            return None
        ccs = data[0] >> 5
        index, sub = struct.unpack_from("<HB", data, 1)
        try:
            if ccs == 4:  # abort from the client
                self._upload = self._download = None
                return None
            handler = {1: self._initiate_download, 0: self._download_segment,
                       2: self._initiate_upload, 3: self._upload_segment}.get(ccs)
            if handler is None:
                raise SdoAbort(ABORT["command"])
            return handler(data, index, sub)
        except SdoAbort as exc:
            return self._abort(exc.code, index, sub)
        except (ValueError, struct.error):
            return self._abort(ABORT["range"], index, sub)

    def _abort(self, code: int, index: int, sub: int) -> bytes:
        if self._upload is not None:
            index, sub = self._upload[:2]
        elif self._download is not None:
            index, sub = self._download[:2]
        self._upload = self._download = None
        return struct.pack("<BHBI", 0x80, index, sub, code)

    def _initiate_download(self, data: bytes, index: int, sub: int) -> bytes:
        self._upload = self._download = None
        expedited, sized = data[0] & 0x02, data[0] & 0x01
        if expedited:
            n = (data[0] >> 2) & 0x03 if sized else 0
            self.store.write_bytes(index, sub, data[4:8 - n])
        else:
            self.store.variable(index, sub)
            self._download = (index, sub, bytearray())
            self._toggle = 0
        return struct.pack("<BHB4x", 0x60, index, sub)

    def _download_segment(self, data: bytes, index: int, sub: int) -> bytes:
        if self._download is None:
            raise SdoAbort(ABORT["command"])
        toggle = (data[0] >> 4) & 1
        if toggle != self._toggle:
            raise SdoAbort(ABORT["toggle"])
        n, last = (data[0] >> 1) & 0x07, data[0] & 0x01
        self._download[2].extend(data[1:8 - n])
        response = bytes((0x20 | toggle << 4,)) + b"\x00" * 7
        self._toggle ^= 1
        if last:
            index, sub, payload = self._download
            self._download = None
            self.store.write_bytes(index, sub, bytes(payload))
        return response

    def _initiate_upload(self, data: bytes, index: int, sub: int) -> bytes:  # noqa: ARG002 - the interface's signature
        self._upload = self._download = None
        payload = self.store.read_bytes(index, sub)
        if len(payload) <= 4:
            n = 4 - len(payload)
            return struct.pack("<BHB", 0x43 | n << 2, index, sub) + payload + b"\x00" * n
        self._upload = (index, sub, payload, 0)
        self._toggle = 0
        return struct.pack("<BHBI", 0x41, index, sub, len(payload))

    def _upload_segment(self, data: bytes, index: int, sub: int) -> bytes:
        if self._upload is None:
            raise SdoAbort(ABORT["command"])
        toggle = (data[0] >> 4) & 1
        if toggle != self._toggle:
            raise SdoAbort(ABORT["toggle"])
        index, sub, payload, offset = self._upload
        chunk = payload[offset:offset + 7]
        last = offset + 7 >= len(payload)
        n = 7 - len(chunk)
        self._upload = None if last else (index, sub, payload, offset + 7)
        self._toggle ^= 1
        return bytes((toggle << 4 | n << 1 | int(last),)) + chunk + b"\x00" * n


# ----------------------------------------------------------------------------------------
# PDO codecs
# ----------------------------------------------------------------------------------------

_STRUCT_CODE = {
    od_mod.BOOLEAN: "?", od_mod.INTEGER8: "b", od_mod.INTEGER16: "h", od_mod.INTEGER32: "i",
    od_mod.UNSIGNED8: "B", od_mod.UNSIGNED16: "H", od_mod.UNSIGNED32: "I",
    od_mod.REAL32: "f", od_mod.INTEGER64: "q", od_mod.UNSIGNED64: "Q", od_mod.REAL64: "d",
}


def pdo_mapping(values: Callable[[tuple[int, int]], Any], map_index: int) -> list[tuple[int, int, int]]:
    """The mapped (index, sub, bit length) entries of a PDO mapping object (0x1600.., 0x1A00..).

    ``values`` looks up an object dictionary value by (index, sub), e.g. ``store.__getitem__``
    or a lookup of EDS defaults.

    Raises
    ------
    SdoAbort
        (``no_map``) if the count in sub 0 exceeds the mapping entries the object has.
    """
    count = int(values((map_index, 0)))
    entries = []
    for sub in range(1, count + 1):
        try:
            word = int(values((map_index, sub)))
        except KeyError:
            raise SdoAbort(ABORT["no_map"], f"0x{map_index:04X} maps {count} objects but has no "
                                            f"sub-index {sub}") from None
        entries.append((word >> 16, (word >> 8) & 0xFF, word & 0xFF))
    return entries


class PdoCodec:
    """A PDO's payload compiled into one :class:`struct.Struct` (little-endian, byte-aligned).

    Parameters
    ----------
    od : canopen ObjectDictionary
        Gives the data type of each mapped object.
    entries : sequence of (index, sub, bits)
        The mapping, as :func:`pdo_mapping` returns it.

    Raises
    ------
    SdoAbort
        (``no_map``) if an entry is not a byte-aligned scalar of the stated length.
    """

    def __init__(self, od: Any, entries: Sequence[tuple[int, int, int]]) -> None:
        codes = []
        for index, sub, bits in entries:
            try:
                obj = od[index]
                var = obj if isinstance(obj, ODVariable) else obj[sub]
            except KeyError:
                raise SdoAbort(ABORT["no_object"], f"0x{index:04X}.{sub} is not in the dictionary") from None
            code = _STRUCT_CODE.get(var.data_type)
            if code is None or struct.calcsize("<" + code) * 8 != bits:
                raise SdoAbort(ABORT["no_map"], f"0x{index:04X}.{sub} cannot be mapped with {bits} bits")
            codes.append(code)
        self.keys: tuple[tuple[int, int], ...] = tuple((i, s) for i, s, _ in entries)
        self.struct = struct.Struct("<" + "".join(codes))
        if self.struct.size > 8:
            raise SdoAbort(ABORT["length"], f"mapping of {self.struct.size} bytes exceeds 8")
        self.pack = self.struct.pack
        self.unpack = self.struct.unpack

    @classmethod
    def from_od(cls, od: Any, map_index: int) -> PdoCodec:
        """Compile the mapping stored as defaults of ``map_index`` in an EDS dictionary."""
        return cls(od, pdo_mapping(lambda key: _od_default(od, *key), map_index))

    def __len__(self) -> int:
        return self.struct.size


def _od_default(od: Any, index: int, sub: int) -> Any:
    obj = od[index]
    var = obj if isinstance(obj, ODVariable) else obj[sub]
    return var.value if var.value is not None else var.default


def eds_path() -> Path:
    """The EDS of the rths CiA 408 actuator, shipped in :mod:`rths.bus` (``data/``)."""
    from importlib.resources import files

    return Path(str(files("rths.bus") / "data" / "rths_actuator.eds"))



# ----------------------------------------------------------------------------------------
# the rths CiA 408 actuator (bus/data/rths_actuator.eds)
# ----------------------------------------------------------------------------------------

#: Units of the scaled integers on the wire: metres, newtons and m/s^2 per count.  The 18-bit
#: converters of the benchmark resolve 0.229 um and 0.032 N (Silva, Gomez, Maghareh, Dyke & Spencer 2020), far coarser.
POSITION_UNIT = 1e-9
FORCE_UNIT = 1e-3
ACCELERATION_UNIT = 1e-6
#: Device profile number in the low 16 bits of 0x1000 (CiA 301 §7.5.2.1).
DEVICE_PROFILE = 408
#: CiA 408 scaling of the spool objects 0x6300/0x6301 (INTEGER16): 16384 counts = 100 % of the
#: rated spool stroke, so the type spans -200 % .. +200 % - 1 count.
SPOOL_FULL_SCALE = 16384


class Obj:
    """(index, sub) of the objects the rths actuator's EDS defines."""

    DEVICE_TYPE = (0x1000, 0)
    ERROR_REGISTER = (0x1001, 0)
    DEVICE_NAME = (0x1008, 0)
    #: Communication cycle period (us, CiA 301 §7.5.2.6): the SYNC period a real-time master
    #: declares; 0 in lockstep (SYNCs come when the step is ready).
    CYCLE_PERIOD = (0x1006, 0)
    HEARTBEAT_TIME = (0x1017, 0)
    RPDO1_EVENT_TIMER = (0x1400, 5)
    POSITION_SETPOINT = (0x2000, 0)
    VALVE_COMMAND = (0x2001, 0)
    SETPOINT_COUNTER = (0x2003, 0)
    POSITION_ACTUAL = (0x2010, 0)
    FORCE_ACTUAL = (0x2011, 0)
    ACCELERATION_ACTUAL = (0x2012, 0)
    CYCLE_COUNTER = (0x2013, 0)
    #: The emulator's noise-free position (nm), on TPDO4 when enabled: a diagnostic no real
    #: device has, for the criteria that need the truth (J2_true).
    POSITION_TRUE = (0x2014, 0)
    KP = (0x2020, 1)
    KI = (0x2020, 2)
    STROKE_LIMIT = (0x2030, 1)
    VELOCITY_LIMIT = (0x2030, 2)
    FORCE_LIMIT = (0x2030, 3)
    NOISE_DISPLACEMENT = (0x2040, 1)
    NOISE_FORCE = (0x2040, 2)
    NOISE_SEED = (0x2040, 3)
    NOISE_ENABLED = (0x2040, 4)
    SAMPLE_RATE = (0x2050, 1)
    SAMPLES_PER_SYNC = (0x2050, 2)
    RESET_PHYSICS = (0x2050, 3)
    LAST_FAULT = (0x2060, 1)
    LATCH_HOLD = (0x2060, 2)
    CONTROL_WORD = (0x6040, 0)
    STATUS_WORD = (0x6041, 0)
    DEVICE_MODE = (0x6042, 0)
    CONTROL_MODE = (0x6043, 0)
    #: CiA 408 spool position set-point and actual value: records whose sub-index 1 holds the
    #: INTEGER16 value (16384 = 100 %, :data:`SPOOL_FULL_SCALE`), as on CiA 408 valves
    SPOOL_SETPOINT = (0x6300, 1)
    SPOOL_ACTUAL = (0x6301, 1)
    HOLD_SETPOINT = (0x6314, 0)


class DeviceState(IntEnum):
    """CiA 408 device states; the code sits in bits 12-15 of the status word (vendor use)."""

    NOT_READY = 0
    INIT = 1
    DISABLED = 2
    HOLD = 3
    ACTIVE = 4
    FAULT_REACTION = 5
    FAULT_HOLD = 6
    FAULT_DISABLED = 7


class ControlMode(IntEnum):
    """CiA 408 control modes (0x6043) the emulator implements."""

    CLOSED_LOOP_SPOOL = 2
    AXIS_POSITION = 9


#: Control word / status word bits 0-3 (CiA 408): D (enable: leave DISABLED), H (hold),
#: M (device mode active), R (reset fault; in the status word: a fault is present).
CW_D, CW_H, CW_M, CW_R = 0x1, 0x2, 0x4, 0x8
STATE_SHIFT = 12

#: EMCY error codes: CiA 301 generic ones and vendor codes (0xFF00-0xFFFF).
EMCY_CODES = {
    0x0000: "error reset",
    0x8250: "RPDO timeout: no set-point within the RPDO1 event timer",
    0x6100: "internal software error",
    0xFF01: "stroke limit exceeded",
    0xFF02: "velocity limit exceeded",
    0xFF03: "force limit exceeded",
    0xFF04: "transfer system void",
    0xFF10: "emulator shut down",
}


def status_state(status_word: int) -> DeviceState:
    """The device state a status word reports."""
    return DeviceState((status_word >> STATE_SHIFT) & 0x7)
