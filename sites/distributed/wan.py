"""An emulated wide-area link between two local peers: delay, jitter, loss, spikes, cuts.

This kernel has no netem, so the link is emulated in user space: a relay listens on one
127.0.0.1 port and forwards to another, holding every chunk of data for a drawn one-way delay.
Put it between two zenoh peers (peer A listens on ``tcp/127.0.0.1:P1``, the relay listens on
P2 and forwards to P1, peer B connects to ``tcp/127.0.0.1:P2``) and their traffic crosses a
link of the profile's statistics, in each direction independently.

- :class:`~rths.bus.link_model.WanProfile` (pydantic, :mod:`rths.bus.link_model`) is one
  direction's statistics: a delay with normal jitter, a
  mixture of modes (multimodal delay: route changes, queueing regimes), or an empirical sample
  of measured delays; loss (datagram transport only); spikes (the link stalls for ``S`` ms every
  ``T`` s or at given times); a seed.  Loadable from TOML or JSON (:meth:`WanProfile.load`).
- :class:`~rths.bus.link_model.LinkChannel` is the pure model of one direction: it turns the arrival time of a
  message into its delivery time (or None when lost).  The relays use it on real sockets; an
  in-process simulation uses it in a simulated clock (``bench/long_links.py``).
- :class:`TcpRelay` (zenoh's ``tcp/`` link) and :class:`UdpRelay` (``udp/``) forward between
  two 127.0.0.1 ports with threads that block (no busy loop).

On a TCP stream data cannot be lost (the stream would be corrupted, and TCP retransmits
anyway) and must stay in order: the delivery time of a chunk is ``max(previous delivery,
arrival + drawn delay)``.  When the messages come closer together than the jitter, that
constraint delays the messages that follow a slow one (head-of-line blocking, as on a real TCP
path): the delivered delays are then the requested distribution shifted upward, which
``bench/wan_relay.py`` measures against the spacing.  On UDP every datagram gets its own delay
and may overtake others, and ``loss`` drops datagrams.

Network rule: every socket binds 127.0.0.1 and only 127.0.0.1 is ever connected or sent to.
"""

from __future__ import annotations

import heapq
import socket
import sys
import threading
import time
from collections import deque
from typing import Literal

from pydantic import ValidationError

from rths.bus.link_model import LinkChannel, WanProfile

__all__ = ["TcpRelay", "UdpRelay", "LOCALHOST", "main"]

#: the only address a relay listens on or forwards to
LOCALHOST = "127.0.0.1"


def _check_port(port, field: str) -> int:
    try:
        p = int(port)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a TCP/UDP port number, got {port!r}") from None
    if not 0 <= p <= 65535 or p != port:
        raise ValueError(f"{field} must be a port in 0..65535, got {port!r}")
    return p


def _profiles(up: WanProfile, down: WanProfile | None) -> tuple[WanProfile, WanProfile]:
    if not isinstance(up, WanProfile) or (down is not None and not isinstance(down, WanProfile)):
        raise ValueError("up and down must be WanProfile objects (WanProfile(delay_ms=..., jitter_ms=...))")
    return up, (up if down is None else down)  # the directions draw from different streams


class _DelayLine:
    """Sends items at their delivery times from one thread: ``put(t, payload)``; blocks, never spins."""

    def __init__(self, send, name: str, ordered: bool) -> None:
        self._send = send
        self._ordered = ordered
        self._items: list | deque = deque() if ordered else []
        self._seq = 0
        self._cv = threading.Condition()
        self._stalled = False
        self._closed = False
        self._sending = False   # the line's thread is writing an item it took
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.thread.start()

    def put(self, t: float, payload) -> None:
        with self._cv:
            if self._ordered:
                self._items.append((t, payload))
            else:
                heapq.heappush(self._items, (t, self._seq, payload))
                self._seq += 1
            self._cv.notify()

    def send_now(self, t: float, payload) -> bool:
        """Send ``payload`` from the caller's thread if it is due and nothing is ahead of it;
        False (nothing sent) otherwise, and the caller puts it on the line (:meth:`put`).

        On a link with no delay every chunk is due on arrival: sending it here spares a thread
        wake-up per chunk, which on a loaded machine made targets late.  Order is kept because
        the caller is the line's only producer: with nothing queued or being written, nothing can
        get ahead of this chunk.
        """
        with self._cv:
            if self._items or self._sending or self._stalled or self._closed or t > time.monotonic():
                return False
        self._send(payload)
        return True

    def stall(self, on: bool) -> None:
        with self._cv:
            self._stalled = on
            self._cv.notify()

    def clear(self) -> None:
        with self._cv:
            self._items.clear()

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()

    def _next(self):
        with self._cv:
            while True:
                if self._closed:
                    return None
                if self._items and not self._stalled:
                    head = self._items[0]
                    wait = head[0] - time.monotonic()
                    if wait <= 0:
                        self._sending = True
                        if self._ordered:
                            return self._items.popleft()[1]
                        return heapq.heappop(self._items)[2]
                    self._cv.wait(wait)
                else:
                    self._cv.wait()

    def _run(self) -> None:
        while True:
            payload = self._next()
            if payload is None:
                return
            try:
                self._send(payload)
            except OSError:
                return
            finally:
                with self._cv:
                    self._sending = False


class TcpRelay:
    """A TCP forwarder ``127.0.0.1:listen_port -> 127.0.0.1:target_port`` through an emulated link.

    Every chunk read from one side is written to the other after the delay its direction's
    :class:`LinkChannel` gives it (in order: see the module notes).  ``up`` is the direction
    from the connecting peer to the target, ``down`` the way back (default: the same statistics,
    an independent draw).

    Use as a context manager, or :meth:`start` / :meth:`stop`.  :meth:`cut` and
    :meth:`restore` emulate a link failure: ``mode="reset"`` closes every connection and refuses
    new ones until restored; ``mode="stall"`` freezes forwarding (the data waits, as in a healing
    partition) and delivers it on :meth:`restore`.
    """

    def __init__(self, listen_port: int, target_port: int, up: WanProfile, down: WanProfile | None = None) -> None:
        self.listen_port = _check_port(listen_port, "listen_port")
        self.target_port = _check_port(target_port, "target_port")
        if self.target_port == 0:
            raise ValueError("target_port must be the port the target peer listens on (not 0)")
        self.up, self.down = _profiles(up, down)
        for name, prof in (("up", self.up), ("down", self.down)):
            if prof.loss > 0:
                raise ValueError(f"{name}.loss = {prof.loss}: a TCP stream cannot lose data (it would be corrupted "
                                 "and TCP retransmits); use UdpRelay (zenoh's udp/ link) for loss")
        self._lock = threading.Lock()
        self._conns: list[tuple[socket.socket, socket.socket, _DelayLine, _DelayLine]] = []
        self._listener: socket.socket | None = None
        self._accept_thread: threading.Thread | None = None
        self._running = False
        self._cut = False
        self._stalled = False
        self._n = 0
        self.t0 = time.monotonic()
        self.port = self.listen_port
        self.connections = 0

    # -- life cycle ----------------------------------------------------------------------------
    def __enter__(self) -> TcpRelay:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> TcpRelay:
        """Listen and forward (returns self; ``port`` is the bound port)."""
        self._running = True
        self.t0 = time.monotonic()
        self._listen()
        return self

    def _listen(self) -> None:
        ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        ls.bind((LOCALHOST, self.port))
        ls.listen(16)
        self.port = ls.getsockname()[1]
        self._listener = ls
        self._accept_thread = threading.Thread(target=self._accept, args=(ls,), name="wan-accept", daemon=True)
        self._accept_thread.start()

    def stop(self) -> None:
        """Close the listener and every connection."""
        self._running = False
        self._close_listener()
        self._drop_connections()

    def _close_listener(self) -> None:
        ls, self._listener = self._listener, None
        if ls is not None:
            try:
                ls.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            ls.close()
        if self._accept_thread is not None:
            self._accept_thread.join(timeout=2.0)
            self._accept_thread = None

    def _drop_connections(self) -> None:
        with self._lock:
            conns, self._conns = self._conns, []
        for a, b, l1, l2 in conns:
            l1.close()
            l2.close()
            for s in (a, b):
                # shutdown first: a reader thread blocked in recv() holds the file, so close()
                # alone would neither wake it nor tell the peer
                for op in (lambda: s.shutdown(socket.SHUT_RDWR), s.close):  # noqa: B023 - called within this iteration
                    try:
                        op()
                    except OSError:
                        pass

    # -- failures ------------------------------------------------------------------------------
    def cut(self, mode: Literal["reset", "stall"] = "reset", duration_s: float | None = None) -> None:
        """Cut the link; with ``duration_s`` it restores itself after that long."""
        if mode not in ("reset", "stall"):
            raise ValueError(f"mode must be 'reset' (close and refuse connections) or 'stall' (hold data), got {mode!r}")
        if mode == "reset":
            self._cut = True
            self._close_listener()
            self._drop_connections()
        else:
            self._stalled = True
            with self._lock:
                for *_, l1, l2 in self._conns:
                    l1.stall(True)
                    l2.stall(True)
        if duration_s is not None:
            threading.Timer(float(duration_s), self.restore).start()

    def restore(self) -> None:
        """Undo :meth:`cut`: accept connections again / deliver the held data."""
        if self._cut and self._running:
            self._cut = False
            self._listen()
        if self._stalled:
            self._stalled = False
            with self._lock:
                for *_, l1, l2 in self._conns:
                    l1.stall(False)
                    l2.stall(False)

    # -- forwarding ----------------------------------------------------------------------------
    def _accept(self, ls: socket.socket) -> None:
        while True:
            try:
                client, _ = ls.accept()
            except OSError:
                return
            try:
                server = socket.create_connection((LOCALHOST, self.target_port), timeout=2.0)
                server.settimeout(None)
            except OSError:
                client.close()
                continue
            for s in (client, server):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            n = self._n
            self._n += 1
            up = LinkChannel(self.up, ordered=True, stream=2 * n, t0=self.t0)
            down = LinkChannel(self.down, ordered=True, stream=2 * n + 1, t0=self.t0)
            to_server = _DelayLine(lambda b, s=server: _send_or_shut(s, b), f"wan-up-{n}", ordered=True)
            to_client = _DelayLine(lambda b, s=client: _send_or_shut(s, b), f"wan-down-{n}", ordered=True)
            if self._stalled:
                to_server.stall(True)
                to_client.stall(True)
            with self._lock:
                self._conns.append((client, server, to_server, to_client))
            self.connections += 1
            for src, line, ch, name in ((client, to_server, up, "up"), (server, to_client, down, "down")):
                threading.Thread(target=_pump, args=(src, line, ch), name=f"wan-read-{name}-{n}", daemon=True).start()


def _send_or_shut(sock: socket.socket, data: bytes) -> None:
    if data == b"":
        sock.shutdown(socket.SHUT_WR)
    else:
        sock.sendall(data)


def _pump(src: socket.socket, line: _DelayLine, channel: LinkChannel) -> None:
    """Read chunks as they arrive and schedule them; EOF is forwarded (in order) as a shutdown."""
    while True:
        try:
            data = src.recv(65536)
        except OSError:
            data = b""
        t = channel.delivery(time.monotonic())
        try:
            if not line.send_now(t, data):
                line.put(t, data)
        except OSError:   # the other side is gone: as the delay line's thread does, stop
            return
        if not data:
            return


class UdpRelay:
    """A UDP forwarder ``127.0.0.1:listen_port -> 127.0.0.1:target_port`` through an emulated link.

    Datagrams from each client address go to the target from a socket of their own (so the
    target tells the clients apart, as zenoh's ``udp/`` link needs); the answers come back to that
    client.  Each datagram is delayed independently (it may overtake others) and dropped with
    probability ``loss``.  :meth:`cut` drops every datagram until :meth:`restore`.
    """

    def __init__(self, listen_port: int, target_port: int, up: WanProfile, down: WanProfile | None = None) -> None:
        self.listen_port = _check_port(listen_port, "listen_port")
        self.target_port = _check_port(target_port, "target_port")
        if self.target_port == 0:
            raise ValueError("target_port must be the port the target peer listens on (not 0)")
        self.up, self.down = _profiles(up, down)
        self._lock = threading.Lock()
        self._clients: dict = {}
        self._threads: list[threading.Thread] = []
        self._cut = False
        self.port = self.listen_port
        self.t0 = time.monotonic()
        self._sock: socket.socket | None = None

    def __enter__(self) -> UdpRelay:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> UdpRelay:
        self.t0 = time.monotonic()
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((LOCALHOST, self.port))
        self.port = s.getsockname()[1]
        self._sock = s
        self._up = LinkChannel(self.up, ordered=False, lossy=True, stream=0, t0=self.t0)
        self._down = LinkChannel(self.down, ordered=False, lossy=True, stream=1, t0=self.t0)
        self._to_target = _DelayLine(lambda p: p[0].sendto(p[1], (LOCALHOST, self.target_port)), "wan-udp-up", False)
        self._to_client = _DelayLine(lambda p: s.sendto(p[1], p[0]), "wan-udp-down", False)
        t = threading.Thread(target=self._from_clients, name="wan-udp-read", daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def stop(self) -> None:
        self._to_target.close()
        self._to_client.close()
        socks = [self._sock] + list(self._clients.values())
        for c in socks:
            if c is not None:
                try:
                    c.close()
                except OSError:
                    pass

    def cut(self, duration_s: float | None = None) -> None:
        """Drop every datagram (both directions) until :meth:`restore`."""
        self._cut = True
        self._to_target.clear()
        self._to_client.clear()
        if duration_s is not None:
            threading.Timer(float(duration_s), self.restore).start()

    def restore(self) -> None:
        self._cut = False

    @property
    def lost(self) -> int:
        return self._up.lost + self._down.lost

    def _upstream(self, addr) -> socket.socket:
        with self._lock:
            sock = self._clients.get(addr)
            if sock is None:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.bind((LOCALHOST, 0))
                self._clients[addr] = sock
                t = threading.Thread(target=self._from_target, args=(sock, addr), name="wan-udp-back", daemon=True)
                t.start()
                self._threads.append(t)
            return sock

    def _from_clients(self) -> None:
        s = self._sock
        while True:
            try:
                data, addr = s.recvfrom(65536)
            except OSError:
                return
            if addr[0] != LOCALHOST:  # the relay serves this machine only
                continue
            t = self._up.delivery(time.monotonic())
            if t is not None and not self._cut:
                self._to_target.put(t, (self._upstream(addr), data))

    def _from_target(self, sock: socket.socket, addr) -> None:
        while True:
            try:
                data = sock.recv(65536)
            except OSError:
                return
            t = self._down.delivery(time.monotonic())
            if t is not None and not self._cut:
                self._to_client.put(t, (addr, data))


def main(argv: list[str] | None = None) -> int:
    """``python -m rths.sites.distributed.wan --listen P2 --connect P1 --delay-ms 20 --jitter-ms 2 [--udp]``."""
    import argparse
    import signal

    ap = argparse.ArgumentParser(prog="python -m rths.sites.distributed.wan",
                                 description="emulated WAN relay between two 127.0.0.1 ports")
    ap.add_argument("--listen", type=int, required=True, help="port the relay listens on (127.0.0.1)")
    ap.add_argument("--connect", type=int, required=True, help="port it forwards to (127.0.0.1)")
    ap.add_argument("--udp", action="store_true", help="relay UDP datagrams (zenoh udp/) instead of TCP")
    ap.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay, each direction")
    ap.add_argument("--jitter-ms", type=float, default=0.0, help="standard deviation of the one-way delay")
    ap.add_argument("--loss", type=float, default=0.0, help="datagram loss probability (UDP only)")
    ap.add_argument("--profile", help="a WanProfile TOML or JSON file (overrides the three above)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        if args.profile:
            prof = WanProfile.load(args.profile)
        else:
            prof = WanProfile(delay_ms=args.delay_ms, jitter_ms=args.jitter_ms, loss=args.loss, seed=args.seed)
        relay = (UdpRelay if args.udp else TcpRelay)(args.listen, args.connect, prof)
        relay.start()
    except (ValueError, ValidationError, OSError) as exc:
        msg = exc.errors()[0]["msg"] if isinstance(exc, ValidationError) else str(exc)
        print(f"rths wan: {msg}", file=sys.stderr)
        return 2
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    print(f"relay {'udp' if args.udp else 'tcp'}/{LOCALHOST}:{relay.port} -> {LOCALHOST}:{args.connect}", flush=True)
    done.wait()
    relay.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
