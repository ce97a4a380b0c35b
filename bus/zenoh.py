"""zenoh between the sites: one session factory, the key expressions, inboxes, liveliness.

Sessions are peers with multicast and gossip scouting off and explicit endpoints only: a site
listens where it is told (loopback by default) and connects where it is told, and nothing is
discovered (measured here: with gossip off a peer does not relay between two others, so every
pair that talks is connected directly).  Sites behind firewalls accept no inbound connection:
each then connects out to a router as a *client* (``mode = "client"``, no listen endpoint) and
the router relays between them (:func:`open_router`, ``rths router``; peers connected to a router
with gossip off do not reach each other through it, clients do).  A connection that cannot be made is an error at start
(``connect/exit_on_failure`` with a finite timeout, then the peers are counted), never a silent
empty session.

Key expressions: ``rths/<test-id>/<site>/{trial,daq,status,event,command}`` and a liveliness token
``rths/<test-id>/<site>/alive`` per site (a killed peer's token disappears within milliseconds, a
frozen one's after the lease).  In a test with several labs each lab is the site
``experimental.<lab>``, and what the numerical site sends one lab carries its name
(``rths/<test-id>/numerical/trial/<lab>``, :func:`lab_stream`).

Receiving: a process that spins (the experimental site's real-time loop) must not take zenoh
callbacks — latency went to seconds and three quarters of the messages were lost when it did —
so it polls a FIFO handler with ``try_recv()``; a loop that waits for its next message (the
numerical site, a site in lockstep) blocks in the handler's ``recv()`` on its own thread, woken by
zenoh's receiving thread directly; the coordinator takes a callback into a queue.  :class:`Inbox`
is all three.

References
----------
zenoh 1.x configuration reference (``DEFAULT_CONFIG.json5`` of eclipse-zenoh); the README says what was
measured with zenoh-python 1.10 on this project's machines.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import os
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from rths.errors import LinkSilentError, UserError

__all__ = ["open_session", "open_router", "session_config", "check_endpoint", "free_port", "key", "lab_stream",
           "Inbox", "LivelinessWatch", "SITES", "STREAMS", "runtime_spec", "size_runtime"]

log = logging.getLogger(__name__)

#: the sites of a test, and the streams each publishes
SITES = ("numerical", "experimental", "coordinator")
STREAMS = ("trial", "daq", "status", "event", "command", "alive")
_PROTOCOLS = ("tcp", "tls", "udp", "quic")


#: zenoh's runtime threads, by name prefix (``app``, ``acc``, ``net``, ``rx``, ``tx`` runtimes)
RUNTIME_THREADS = ("app-", "acc-", "net-", "rx-", "tx-")


def runtime_spec(setting: str, n_cpus: int | None = None) -> str | None:
    """The ``ZENOH_RUNTIME`` value (zenoh's RON syntax) for ``[realtime] zenoh_runtime``.

    ``"auto"``: one worker thread for the receiving and the transmitting runtime on a machine of
    up to 4 cores (zenoh's default gives the receiver two: one more thread to wake and to compete
    with the loops), zenoh's own sizing beyond; ``"default"``: zenoh's own (None); anything else
    is passed as it is.
    """
    if setting == "default":
        return None
    if setting == "auto":
        n = (os.cpu_count() or 1) if n_cpus is None else int(n_cpus)
        return "(rx: (worker_threads: 1), tx: (worker_threads: 1))" if n <= 4 else None
    return setting


def size_runtime(setting: str) -> str | None:
    """Set ``ZENOH_RUNTIME`` for this process from ``setting`` (:func:`runtime_spec`), unless the
    user set it; before the first session opens (zenoh reads it when its runtimes start)."""
    spec = runtime_spec(setting)
    if spec is not None and "ZENOH_RUNTIME" not in os.environ:
        os.environ["ZENOH_RUNTIME"] = spec
    return os.environ.get("ZENOH_RUNTIME")


def key(test_id: str, site: str, stream: str) -> str:
    """``rths/<test-id>/<site>/<stream>``."""
    if not test_id or any(c in test_id for c in "/*$#?") or test_id.strip() != test_id:
        raise UserError(f"test id {test_id!r}: use letters, digits, '-', '_' or '.', no '/', '*', '$', '#', '?'")
    return f"rths/{test_id}/{site}/{stream}"


def lab_stream(stream: str, site: str) -> str:
    """The numerical site's stream addressed to one lab: ``trial`` (the test's one experimental
    site) or ``trial/<lab>`` for site ``experimental.<lab>`` of a test with several labs."""
    _, dot, lab = site.partition(".")
    return f"{stream}/{lab}" if dot else stream


def check_endpoint(endpoint: str, *, field: str = "endpoint", loopback_only: bool = False) -> str:
    """Validate ``proto/host:port`` (tcp, tls, udp, quic); return it.

    ``loopback_only`` refuses anything but 127.0.0.1 / ::1 / localhost (the default of tests and
    of ``rths run`` on one machine).
    """
    proto, sep, rest = endpoint.partition("/")
    host, colon, port = rest.rpartition(":")
    if not sep or proto not in _PROTOCOLS or not colon:
        raise UserError(f"{field} {endpoint!r} must look like tcp/127.0.0.1:7447 "
                        f"(protocol one of {', '.join(_PROTOCOLS)})")
    try:
        p = int(port)
    except ValueError:
        raise UserError(f"{field} {endpoint!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise UserError(f"{field} {endpoint!r}: port {p} outside 0..65535")
    bare = host.strip("[]")
    if loopback_only:
        try:
            ok = bare == "localhost" or ipaddress.ip_address(bare).is_loopback
        except ValueError:
            ok = False
        if not ok:
            raise UserError(f"{field} {endpoint!r}: only loopback endpoints here (tcp/127.0.0.1:PORT); "
                            "sites on other machines are started with `rths site ... --listen/--connect`")
    return endpoint


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now (for a site to listen on)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def session_config(listen: Iterable[str] = ("tcp/127.0.0.1:0",), connect: Iterable[str] = (), *,
                   timeout: float = 10.0, extra: dict | None = None, mode: str = "peer") -> zenoh.Config:
    """A session's configuration: scouting off, explicit endpoints, connect failures are errors.

    Parameters
    ----------
    listen, connect : iterables of endpoint strings
        Where to listen (default: loopback, a port chosen by the system) and whom to connect to.
    timeout : float
        Seconds to keep trying each connect endpoint before the session fails to open.
    extra : dict, optional
        More configuration merged on top (TLS, access control: :mod:`rths.bus.security`), as
        ``{"path/of/key": value}`` or nested dicts.
    mode : {"peer", "client", "router"}
        ``peer`` (the sites between themselves), ``client`` (a site behind a firewall that
        connects out to a router and listens on nothing), ``router`` (:func:`open_router`).
    """
    listen, connect = list(listen), list(connect)
    for ep in listen + connect:
        check_endpoint(ep)
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"mode must be 'peer', 'client' or 'router', got {mode!r}")
    conf = {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "listen": {"endpoints": listen},
        "connect": {"endpoints": connect, "exit_on_failure": True,
                    "timeout_ms": int(round(1000 * timeout))},
    }
    cfg = zenoh.Config.from_json5(json.dumps(conf))
    for path, value in _flatten(extra or {}).items():
        cfg.insert_json5(path, json.dumps(value))
    return cfg


def _flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a/b": 1}`` (lists and scalars are leaves; keys may hold slashes)."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        path = f"{prefix}/{k}" if prefix else k
        if isinstance(v, dict) and v:
            out.update(_flatten(v, path))
        else:
            out[path] = v
    return out


def open_session(listen: Iterable[str] = ("tcp/127.0.0.1:0",), connect: Iterable[str] = (), *,
                 timeout: float = 10.0, extra: dict | None = None, peers: int | None = None,
                 mode: str = "peer") -> zenoh.Session:
    """Open a session and check it is connected to ``peers`` peers (default: one per connect).

    ``mode = "client"``: connect out to a router (``connect``), listen on nothing, and check the
    router is there.  Raises :class:`~rths.errors.LinkSilentError` naming the endpoints when a
    peer cannot be reached within ``timeout`` (zenoh itself would open a session with nobody in it).
    """
    connect = list(connect)
    if mode == "client":
        listen = []
    want = len(connect) if peers is None else peers
    deadline = time.monotonic() + timeout
    while True:
        try:
            session = zenoh.open(session_config(listen, connect, timeout=max(0.2, deadline - time.monotonic()),
                                                extra=extra, mode=mode))
            break
        except zenoh.ZError as exc:
            text = str(exc)
            if "Unable to connect" in text and time.monotonic() < deadline:
                time.sleep(0.05)   # the peer is not listening yet: it may still be starting
                continue
            where = ", ".join(connect) or ", ".join(listen)
            if "Unable to connect" in text:
                raise LinkSilentError(f"no zenoh peer answered at {where} within {timeout:g} s") from None
            raise LinkSilentError(f"zenoh session on {where} failed to open: {text.splitlines()[0]}") from None
    linked = session.info.routers_zid if mode == "client" else session.info.peers_zid
    while len(linked()) < min(want, 1 if mode == "client" else want):
        if time.monotonic() > deadline:
            got = len(linked())
            session.close()
            raise LinkSilentError(f"connected to {got} of {want} zenoh peers at {', '.join(connect)} "
                                  f"within {timeout:g} s (a refused TLS handshake looks like this too)")
        time.sleep(0.01)
    return session


def open_router(listen: Iterable[str], *, extra: dict | None = None) -> zenoh.Session:
    """A zenoh session in router mode listening on ``listen`` (explicit endpoints, scouting off):
    the meeting point of sites that cannot accept inbound connections (each connects out to it
    as a client and the router relays between them)."""
    listen = list(listen)
    if not listen:
        raise UserError("a router listens somewhere: give --listen tcp/HOST:PORT")
    try:
        return zenoh.open(session_config(listen, (), extra=extra, mode="router"))
    except zenoh.ZError as exc:
        raise LinkSilentError(f"the router could not listen on {', '.join(listen)}: {str(exc).splitlines()[0]}") from None


class Inbox:
    """What arrives on a key expression: polled, waited on from the loop thread, or through a queue.

    Three ways to receive, by who waits and how:

    - ``poll=True``: a FIFO handler read with :meth:`try_get` (no callback into this process): a
      loop that never waits for the link (the lab's real-time loop) takes what is there;
    - ``recv=True``: the same FIFO, and :meth:`get` blocks in the handler's ``recv()`` on the
      caller's own thread (the interpreter lock released meanwhile).  A sample wakes the loop
      thread directly from zenoh's receiving thread: one wake-up and no callback, where a queue
      fed by a callback takes a second thread and a hand-off of the interpreter lock
      (``bench/zenoh_lockstep.py``).  ``recv()`` has no timeout, so a waker thread publishes an
      empty sample on ``<key>/wake`` to this session only (never on the wire) every
      :attr:`WAKE_S`: a wait with a timeout returns within that much of it;
    - neither: a callback into a queue that :meth:`get` waits on with a timeout (a process with
      several things to wait on).

    Parameters
    ----------
    session : zenoh.Session
    key_expr : str
    poll, recv : bool
        See above.
    capacity : int
        FIFO capacity (poll and recv modes).
    """

    #: the waker's period (s) in ``recv`` mode: the granularity of a timed wait
    WAKE_S = 0.05

    def __init__(self, session: zenoh.Session, key_expr: str, *, poll: bool = False, recv: bool = False,
                 capacity: int = 4096) -> None:
        self.key_expr = key_expr
        self.poll = poll
        # RTHS_RECEIVE=callback: the queue instead (bench/zenoh_lockstep.py measures both ways)
        self.recv = recv and not poll and os.environ.get("RTHS_RECEIVE") != "callback"
        self._queue: queue.SimpleQueue | None = None
        self._wake = self._waker = None
        if poll:
            self._sub = session.declare_subscriber(key_expr, zenoh.handlers.FifoChannel(capacity))
        elif self.recv:
            # the samples and the waker's, on one FIFO: key_expr/** matches key_expr itself too
            self._sub = session.declare_subscriber(f"{key_expr}/**", zenoh.handlers.FifoChannel(capacity))
            self._wake_key = f"{key_expr}/wake"
            self._wake = session.declare_publisher(self._wake_key, allowed_destination=zenoh.Locality.SESSION_LOCAL)
            self._stop = threading.Event()
            self._waker = threading.Thread(target=self._wake_up, name="rths-inbox-waker", daemon=True)
            self._waker.start()
        else:
            self._queue = queue.SimpleQueue()
            put = self._queue.put
            self._sub = session.declare_subscriber(key_expr, lambda sample: put(sample.payload.to_bytes()))

    def _wake_up(self) -> None:
        while not self._stop.wait(self.WAKE_S):
            try:
                self._wake.put(b"")
            except zenoh.ZError:   # the session closed under us
                return

    def _payload(self, sample) -> bytes | None:
        """The sample's payload, None for the waker's."""
        if self._wake is not None and str(sample.key_expr) == self._wake_key:
            return None
        return sample.payload.to_bytes()

    def try_get(self) -> bytes | None:
        """The next payload, or None now."""
        if self._queue is None:
            while (sample := self._sub.try_recv()) is not None:
                data = self._payload(sample)
                if data is not None:
                    return data
            return None
        try:
            return self._queue.get_nowait()
        except queue.Empty:
            return None

    def get(self, timeout: float) -> bytes | None:
        """The next payload, waiting up to ``timeout`` s (poll mode sleeps 50 us between tries;
        recv mode blocks in the handler and returns None at the first wake-up past ``timeout``)."""
        if self._queue is not None:
            try:
                return self._queue.get(timeout=max(0.0, timeout))
            except queue.Empty:
                return None
        end = time.monotonic() + timeout
        if self.recv:
            recv = self._sub.recv
            while True:
                data = self.try_get() if timeout <= 0 else self._payload(recv())
                if data is not None or time.monotonic() >= end:
                    return data
        while True:
            got = self.try_get()
            if got is not None or time.monotonic() >= end:
                return got
            time.sleep(50e-6)

    def close(self) -> None:
        if self._waker is not None:
            self._stop.set()
            self._waker.join(1.0)
        for decl in (self._sub, self._wake):
            if decl is None:
                continue
            try:
                decl.undeclare()
            except zenoh.ZError:  # the session is already closed
                pass


class LivelinessWatch:
    """Follow the liveliness tokens of other sites: who is up, and who left.

    A callback (never called into a spinning loop: the experimental site's real-time loop reads
    :attr:`gone` only) keeps :attr:`alive` and :attr:`gone` up to date.
    """

    def __init__(self, session: zenoh.Session, test_id: str, *, on_change: Callable[[str, bool], None] | None = None,
                 poll: bool = False, sites: Iterable[str] | None = None) -> None:
        self.alive: set[str] = set()
        self.gone: dict[str, float] = {}
        self._lock = threading.Lock()
        self._on_change = on_change
        self._prefix = f"rths/{test_id}/"
        # one subscription per site when the sites are known: each is within that site's keys, which
        # a router's access rules allow (a wildcard over every site is no single site's key)
        exprs = [f"rths/{test_id}/*/alive"] if sites is None else [key(test_id, site, "alive") for site in sites]
        live = session.liveliness()
        if poll:
            self._subs = [live.declare_subscriber(e, zenoh.handlers.FifoChannel(256), history=True) for e in exprs]
        else:
            self._subs = [live.declare_subscriber(e, self._sample, history=True) for e in exprs]
        self._poll = poll

    def _site(self, key_expr) -> str:
        return str(key_expr)[len(self._prefix):].split("/", 1)[0]

    def _sample(self, sample) -> None:
        site = self._site(sample.key_expr)
        up = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            if up:
                self.alive.add(site)
                self.gone.pop(site, None)
            else:
                self.alive.discard(site)
                self.gone[site] = time.monotonic()
        if self._on_change is not None:
            self._on_change(site, up)

    def update(self) -> None:
        """Poll mode: take the liveliness changes that arrived."""
        if self._poll:
            for sub in self._subs:
                while (sample := sub.try_recv()) is not None:
                    self._sample(sample)

    def wait_for(self, sites: Iterable[str], timeout: float) -> bool:
        """True once every site in ``sites`` is alive; False after ``timeout``."""
        want = set(sites)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.update()
            if want <= self.alive:
                return True
            time.sleep(0.005)
        return want <= self.alive

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except zenoh.ZError:
                pass
