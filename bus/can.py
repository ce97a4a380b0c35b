"""CAN bus URLs: one function opens every transport rths speaks.

Forms (what works on which machine is in the README):

``socketcan:CHANNEL``
    A kernel SocketCAN interface, e.g. ``socketcan:vcan0`` or ``socketcan:can0``.
``udp:`` or ``udp:GROUP@PORT``
    python-can's ``udp_multicast`` interface on an *interface-local* IPv6 multicast group
    (``ff11::/16``), so that frames never leave the host.  ``udp:`` uses the rths group
    ``ff11:7079:7468:6f6e:6465:6d6f:6d63:6173`` and port 43113.  The default on machines
    without kernel CAN; works between processes.
``virtual:NAME``
    python-can's in-process ``virtual`` bus (every bus opened with the same NAME in one
    process shares the frames).

A udp multicast socket also receives the frames it sends itself; :class:`CanBus` tags every
frame it sends and drops its own echoes, so every transport behaves like a real CAN controller
(which does not receive its own frames).
"""

from __future__ import annotations

import ipaddress
import os
import secrets
import socket
from dataclasses import dataclass
from typing import Any

import can
from can.interfaces.udp_multicast import utils as _udp_utils

__all__ = [
    "DEFAULT_UDP_GROUP",
    "DEFAULT_UDP_PORT",
    "BusRecorder",
    "BusUrl",
    "CanBus",
    "replay",
    "open_bus",
    "parse_bus_url",
    "socketcan_available",
]

DEFAULT_UDP_GROUP = "ff11:7079:7468:6f6e:6465:6d6f:6d63:6173"
DEFAULT_UDP_PORT = 43113
_INTERFACE_LOCAL = ipaddress.IPv6Network("ff11::/16")
_FORMS = (
    "valid forms: 'socketcan:CHANNEL' (e.g. socketcan:vcan0), 'udp:' or 'udp:GROUP@PORT' "
    "with GROUP in ff11::/16, 'virtual:NAME'"
)


@dataclass(frozen=True)
class BusUrl:
    """A parsed bus URL: ``interface`` is the python-can interface name."""

    url: str
    interface: str
    channel: str
    port: int | None = None


def _parse_udp(url: str, rest: str) -> BusUrl:
    group, sep, port_text = rest.rpartition("@") if "@" in rest else (rest, "", "")
    group = group.strip("[]") or DEFAULT_UDP_GROUP
    port = DEFAULT_UDP_PORT
    if sep:
        try:
            port = int(port_text)
        except ValueError:
            raise ValueError(f"bus URL {url!r}: port {port_text!r} is not an integer; {_FORMS}") from None
        if not 1 <= port <= 65535:
            raise ValueError(f"bus URL {url!r}: port {port} outside 1..65535; {_FORMS}")
    try:
        address = ipaddress.IPv6Address(group)
    except ValueError:
        raise ValueError(f"bus URL {url!r}: {group!r} is not an IPv6 multicast group; {_FORMS}") from None
    if address not in _INTERFACE_LOCAL:
        raise ValueError(
            f"bus URL {url!r}: group {group} is not interface-local; rths only sends CAN over UDP "
            f"to ff11::/16 groups so that frames never leave this host; {_FORMS}"
        )
    return BusUrl(url, "udp_multicast", str(address), port)


def parse_bus_url(url: str) -> BusUrl:
    """Parse a bus URL (see the module docstring) without opening anything.

    Raises
    ------
    ValueError
        Naming the URL and the valid forms.
    """
    if not isinstance(url, str) or ":" not in url:
        raise ValueError(f"bus URL {url!r} has no scheme; {_FORMS}")
    scheme, _, rest = url.partition(":")
    scheme = scheme.strip().lower()
    if scheme == "udp":
        return _parse_udp(url, rest.strip())
    if scheme == "socketcan":
        if not rest.strip():
            raise ValueError(f"bus URL {url!r} names no channel; {_FORMS}")
        return BusUrl(url, "socketcan", rest.strip())
    if scheme == "virtual":
        if not rest.strip():
            raise ValueError(f"bus URL {url!r} names no virtual bus; {_FORMS}")
        return BusUrl(url, "virtual", rest.strip())
    raise ValueError(f"bus URL {url!r}: unknown scheme {scheme!r}; {_FORMS}")


class CanBus(can.BusABC):
    """A python-can bus opened from an rths bus URL.

    Behaves like any :class:`can.BusABC` (usable by :class:`can.Notifier`, the ``canopen``
    package's ``Network`` and python-can's loggers).  On ``udp:`` it drops the echoes of its
    own frames, recognised by a per-bus tag carried in the frame's ``channel`` field.

    Parameters
    ----------
    url : str
        A bus URL.
    **kwargs
        Passed to :class:`can.Bus` (e.g. ``can_filters``).
    """

    def __init__(self, url: str, **kwargs: Any) -> None:
        self.url = parse_bus_url(url)
        opts: dict[str, Any] = {"interface": self.url.interface, "channel": self.url.channel}
        if self.url.interface == "udp_multicast":
            opts.update(port=self.url.port, hop_limit=1, fd=False)
        self._inner = can.Bus(**opts)
        self._echo = self.url.interface == "udp_multicast"
        self._tag = "rths" + secrets.token_hex(6)  # fixed width: no tag is part of another
        self._tag_bytes = self._tag.encode()
        self._raw = getattr(self._inner, "_multicast", None) if self._echo else None
        self.channel_info = self.url.url
        super().__init__(channel=self.url.channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one frame (on ``udp:`` tagged so that our own echo is dropped)."""
        if not self._echo:
            self._inner.send(msg, timeout)
            return
        channel = msg.channel
        msg.channel = self._tag
        try:
            self._inner.send(msg, timeout)
        finally:
            msg.channel = channel

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._raw is not None:
            return self._recv_udp(timeout), False
        msg = self._inner.recv(timeout)
        if msg is None:
            return None, False
        if self._echo:
            if msg.channel == self._tag:
                return None, False
            msg.channel = self.url.url
        return msg, False

    def _recv_udp(self, timeout: float | None) -> can.Message | None:
        """udp fast path: drop our own echo before unpacking it (the tag is in the datagram)."""
        while True:
            result = self._raw.recv(timeout)
            if not result:
                return None
            data, _, timestamp = result
            if self._tag_bytes not in data:
                break
            # our own echo: read on (without waiting again), so that None means nothing else
            # has arrived, not that the frame before the others was ours
            timeout = 0.0
        try:
            msg = _udp_utils.unpack_message(data, replace={"timestamp": timestamp}, check=True)
        except Exception as exc:
            raise can.CanOperationError("could not unpack received message") from exc
        msg.channel = self.url.url
        return msg

    def fileno(self) -> int:
        return self._inner.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._inner.shutdown()


def open_bus(url: str, **kwargs: Any) -> CanBus:
    """Open the bus that ``url`` names.

    Parameters
    ----------
    url : str
        ``socketcan:CHANNEL``, ``udp:``, ``udp:GROUP@PORT`` (GROUP in ``ff11::/16``) or
        ``virtual:NAME``.

    Returns
    -------
    CanBus
        A python-can bus; close it with ``shutdown()`` or a ``with`` block.

    Raises
    ------
    ValueError
        If the URL is malformed (naming the URL and the valid forms).
    can.CanInitializationError
        If the transport cannot be opened (e.g. no such SocketCAN interface).
    """
    return CanBus(url, **kwargs)


def socketcan_available(channel: str = "vcan0") -> bool:
    """Whether this kernel has SocketCAN and an interface named ``channel`` is up."""
    if not hasattr(socket, "AF_CAN") or not os.path.exists(f"/sys/class/net/{channel}"):
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            sock.bind((channel,))
    except OSError:
        return False
    return True


class BusRecorder:
    """Write every frame seen on a bus to a python-can log file (BLF, ASC, CSV, ... by suffix).

    Opens its own bus on ``url`` (a listener, like a CAN analyser on the wire) and a
    :class:`can.Notifier` thread feeding a :class:`can.Logger`; use as a context manager.

    Parameters
    ----------
    url : str
        Bus URL.
    path : str or Path
        Log file; ``.blf`` gives Vector's binary logging format.
    """

    def __init__(self, url: str, path) -> None:
        self.bus = open_bus(url)
        self.path = path
        self.writer = can.Logger(str(path))
        self.notifier = can.Notifier(self.bus, [_OneChannel(self.writer)], timeout=0.05)

    def close(self) -> None:
        """Stop recording and close the file."""
        if self.notifier is not None:
            self.notifier.stop(2.0)  # also stops (flushes, closes) the writer
            self.notifier = None
            self.bus.shutdown()

    def __enter__(self) -> BusRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _OneChannel(can.Listener):
    """Log every frame on the writer's default channel (bus names are not BLF channel numbers)."""

    def __init__(self, writer: can.Listener) -> None:
        self.writer = writer

    def on_message_received(self, msg: can.Message) -> None:
        msg.channel = None
        self.writer.on_message_received(msg)

    def stop(self) -> None:
        self.writer.stop()


def replay(path, bus: can.BusABC | None = None, *, timestamps: bool = True, gap: float = 0.0001):
    """Replay a log file (python-can :class:`can.LogReader` through :class:`can.MessageSync`).

    Yields each frame at its recorded relative time (``timestamps=True``); with ``bus`` also
    sends it there.
    """
    with can.LogReader(str(path)) as reader:
        for msg in can.MessageSync(reader, timestamps=timestamps, gap=gap):
            if bus is not None:
                bus.send(msg)
            yield msg
