"""zenoh's own log in the site's log, and the security events in it counted.

A lab must see an intrusion attempt: a peer whose TLS handshake the site refused, a message its
access control dropped, a second peer presenting a certificate a connected site already holds.
zenoh decides all of these inside its Rust core and says so only in its ``tracing`` log.

Python bindings 1.10.2 have no bridge from that log to Python's :mod:`logging`: the module is
commented out (``// mod logging;`` and ``// crate::logging::init_logger(...)`` in ``src/lib.rs``,
pending upstream review).  What the bindings do have is ``zenoh.init_log_from_env_or(filter)``,
which installs ``tracing``'s formatting subscriber for the whole process (``RUST_LOG`` wins when
it is set); that subscriber writes every line to file descriptor 1.  :class:`ZenohLog` therefore
takes descriptor 1 for itself: it points it at a pipe, keeps Python's ``sys.stdout`` on the
original stdout, and a reader thread turns each zenoh line into a record of the ``rths.zenoh``
logger (the site's log) while passing anything else written to descriptor 1 through unchanged.

What zenoh 1.10.2 logs, measured (``tests/bus/test_zenoh_log.py`` replays each probe against a
real listener):

=========================================  =====  ===============================================
event                                      level  line (target ``zenoh_link_tls::unicast``)
=========================================  =====  ===============================================
plain TCP to a ``tls/`` port               WARN   ``received corrupt message of type ...``
TLS without a client certificate           WARN   ``peer sent no certificates``
a certificate of another CA                WARN   ``received fatal alert: ...`` or ``invalid peer
                                                  certificate: UnknownIssuer``
a peer whose certificate names no site     INFO   ``... did not match any configured ACL subject``
                                                  (target ``...interceptor::access_control``)
a message the access control drops         TRACE  ``... is unauthorized to <action> (ingress) on
                                                  <key>`` (same target)
=========================================  =====  ===============================================

Refusals cost nothing until they happen, so :data:`DEFAULT_FILTER` always has them.  Denied
messages are logged at ``trace`` only, beside one line for every *allowed* message (zenoh logs
each cached permission it uses): :data:`AUDIT_FILTER` turns that on for the access control alone,
at a cost ``bench/zenoh_log.py`` measures.  A second peer holding a certificate already in use is
not in zenoh's log at all: :class:`LinkWatch` follows the session's links (``Link.auth_identifier``
is the TLS common name) and flags it.

Every event lands in one :class:`SecurityLedger` per process, which the site puts in its final
report (``summary.json`` ``"security"``).
"""

from __future__ import annotations

import atexit
import io
import logging
import os
import re
import select
import sys
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

__all__ = ["DEFAULT_FILTER", "AUDIT_FILTER", "SecurityLedger", "ZenohLog", "LinkWatch", "ledger", "parse_line"]

log = logging.getLogger("rths.zenoh")

_ACL = "zenoh::net::routing::interceptor::access_control"
#: zenoh's warnings and errors, and the access control's notice of a peer that matches no subject
DEFAULT_FILTER = f"warn,{_ACL}=info"
#: also every access-control decision (one line per message: the denied ones are counted)
AUDIT_FILTER = f"warn,{_ACL}=trace"

_ANSI = re.compile(rb"\x1b\[[0-9;]*m")
_HEAD = re.compile(r"(?P<time>\d{4}-\d\d-\d\dT[\d:.]+Z)\s+(?P<level>TRACE|DEBUG|INFO|WARN|ERROR)\s+(?P<rest>.*)")
_THREAD = re.compile(r"ThreadId\((?P<thread>\d+)\)\s+")
_TARGET = re.compile(r"(?P<target>zenoh\w*(?:::\w+)*): (?P<message>.*)")
_LEVELS = {"TRACE": logging.DEBUG, "DEBUG": logging.DEBUG, "INFO": logging.INFO, "WARN": logging.WARNING,
           "ERROR": logging.ERROR}
#: zenoh's accept loop appends this to every failed accept, a handshake refused included
_HINT = ". Hint: increase the system open file limit."
#: warnings of a configuration rths chooses on purpose (scouting off): kept in the log as INFO
_EXPECTED = ("Gossip is disabled",)
_DECISION = re.compile(r"(?:Using cached result: )?(?P<zid>[0-9a-f]+)(?: on (?P<subject>\S+))? is unauthorized to "
                       r"(?P<action>.+?) \((?P<flow>ingress|egress)\) on (?P<key>\S+)$")
_CACHE = re.compile(r"ACL \((?P<flow>ingress|egress)\): caching permissions for `(?P<key>[^`]*)`")
_COMMON_NAME = re.compile(r"CertCommonName\((?P<cn>[^)]*)\)")
#: the actions zenoh evaluates when it caches a key's permissions (not messages: no one sent them)
_CACHE_ACTIONS = {"Query", "Reply", "Put", "Delete", "Declare/Undeclare Subscriber", "Declare/Undeclare Queryable",
                  "Declare/Undeclare Liveliness Token", "Liveliness Query", "Declare Liveliness Subscriber"}


@dataclass(frozen=True)
class ZenohLine:
    """One line of zenoh's log: its level, the emitting thread, the Rust target and the message."""

    level: str
    thread: str
    target: str
    message: str


def parse_line(raw: bytes | str) -> ZenohLine | None:
    """A line of ``tracing``'s formatter, or None when the line is not zenoh's."""
    if isinstance(raw, str):
        raw = raw.encode()
    text = _ANSI.sub(b"", raw).decode("utf-8", "replace").rstrip("\r\n")
    head = _HEAD.match(text)
    if head is None:
        return None
    rest = head["rest"]
    thread = _THREAD.search(rest)
    target = _TARGET.search(rest, thread.end() if thread else 0)
    if target is None:
        return None
    return ZenohLine(head["level"], thread["thread"] if thread else "", target["target"], target["message"])


@dataclass
class SecurityLedger:
    """What one site refused, denied and flagged; thread-safe.

    ``examples`` keeps the first :attr:`max_examples` distinct events (kind and detail), each with
    how often it came and when it came first (Unix time).
    """

    max_examples: int = 10
    #: distinct events remembered (and logged): a peer trying thousands of keys fills neither the
    #: memory nor the log; beyond, events are only counted
    max_distinct: int = 1000
    refused: int = 0
    denied: int = 0
    duplicates: int = 0
    examples: list[dict] = field(default_factory=list)
    _seen: set = field(default_factory=set, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def record(self, kind: str, detail: str) -> bool:
        """Count one event (``refused``, ``denied`` or ``duplicate``); True when it should be logged
        (the first time it is seen, while fewer than :attr:`max_distinct` were)."""
        with self._lock:
            if kind == "refused":
                self.refused += 1
            elif kind == "denied":
                self.denied += 1
            elif kind == "duplicate":
                self.duplicates += 1
            else:
                raise ValueError(f"security event kind {kind!r}: refused, denied or duplicate")
            for ex in self.examples:
                if ex["kind"] == kind and ex["detail"] == detail:
                    ex["count"] += 1
                    return False
            if len(self.examples) < self.max_examples:
                self.examples.append({"kind": kind, "detail": detail, "count": 1, "first_unix": round(time.time(), 3)})
            if (kind, detail) in self._seen or len(self._seen) >= self.max_distinct:
                return False
            self._seen.add((kind, detail))
            return True

    def summary(self) -> dict:
        """``{"refused", "denied", "duplicates", "examples"}`` (the site's report, ``summary.json``)."""
        with self._lock:
            return {"refused": self.refused, "denied": self.denied, "duplicates": self.duplicates,
                    "examples": [dict(ex) for ex in self.examples]}


_LEDGER = SecurityLedger()


def ledger() -> SecurityLedger:
    """This process's ledger (a process is one site)."""
    return _LEDGER


def _refusal(message: str) -> str:
    """What a refused handshake means for the lab, from rustls's words."""
    text = message.removesuffix(_HINT)
    low = text.lower()
    if "no certificates" in low:
        why = "a TLS client without a certificate"
    elif "corrupt message" in low or "invalidcontenttype" in low:
        why = "not TLS (a plain TCP client on the TLS port?)"
    elif any(w in low for w in ("unknownissuer", "unknownca", "unknown ca", "decrypterror", "badcertificate",
                                "bad certificate")):
        why = "a certificate of another CA (not this test's)"
    elif "expired" in low or "notvalidyet" in low:
        why = "a certificate outside its validity"
    else:
        why = "TLS handshake failed"
    return f"{why}: {text}"


class _Classifier:
    """Turns zenoh's lines into security events (the zenoh 1.10.2 wording; see the module docstring)."""

    def __init__(self, ledger: SecurityLedger) -> None:
        self.ledger = ledger
        self.names: dict[str, str] = {}          # zid -> certificate common name, as zenoh printed them
        self._cache: dict[str, tuple[str, str]] = {}   # thread -> the (flow, key) whose permissions it caches

    def __call__(self, line: ZenohLine) -> tuple[str, str] | None:
        if line.target.startswith(("zenoh_link_tls", "zenoh_link_quic")) and line.level in ("WARN", "ERROR") \
                and line.message.endswith(_HINT):
            return "refused", _refusal(line.message)
        if not line.target.endswith("access_control"):
            return None
        cache = _CACHE.match(line.message)
        if cache:
            self._cache[line.thread] = (cache["flow"], cache["key"])
            return None
        decision = _DECISION.search(line.message)
        open_cache = self._cache.get(line.thread)
        if decision is None:
            if "is authorized to" in line.message and not line.message.startswith("Using cached result"):
                return None   # a permission cached as allowed: the block goes on
            self._cache.pop(line.thread, None)
            return None
        if decision["subject"]:
            cn = _COMMON_NAME.search(decision["subject"])
            if cn:
                self.names[decision["zid"]] = cn["cn"]
        cached = line.message.startswith("Using cached result")
        if not cached and open_cache == (decision["flow"], decision["key"]) and decision["action"] in _CACHE_ACTIONS:
            return None   # evaluated while caching the key's permissions, not a message
        self._cache.pop(line.thread, None)
        if decision["flow"] != "ingress":
            return None   # a site declining to tell a peer of its own subscriptions is the rules working
        who = self.names.get(decision["zid"], decision["zid"][:8])
        return "denied", f"{who}: {decision['action']} on {decision['key']}"


class ZenohLog:
    """zenoh's log routed into the ``rths.zenoh`` logger; its security events into :func:`ledger`.

    Install once per process, before the first session opens (:meth:`install`); later calls
    return the same object.  The filter is a ``tracing`` directive list (``RUST_LOG`` syntax), and
    ``RUST_LOG`` in the environment replaces it, as in zenoh.

    Parameters
    ----------
    filter : str
        :data:`DEFAULT_FILTER` (warnings and refusals) or :data:`AUDIT_FILTER` (also denied messages).
    poll_s : float
        The reader wakes at most this often: zenoh's lines are batched so that an audit's thousands
        of lines a second cost a few wake-ups of the interpreter, not one each.
    """

    _installed: ZenohLog | None = None
    _guard = threading.Lock()

    def __init__(self, filter: str, poll_s: float) -> None:
        self.filter = os.environ.get("RUST_LOG") or filter
        self.poll_s = poll_s
        self.lines = 0
        self.ledger = _LEDGER
        self._classify = _Classifier(self.ledger)
        self._stdout = -1                      # the original stdout (a descriptor of its own)
        self._fd = -1                          # the pipe's read end
        self._tail = b""                       # a line not yet complete
        self._read_lock = threading.Lock()
        self._thread: threading.Thread | None = None

    @classmethod
    def install(cls, filter: str = DEFAULT_FILTER, *, poll_s: float = 0.02) -> ZenohLog:
        import zenoh

        with cls._guard:
            if cls._installed is not None:
                return cls._installed
            self = cls(filter, poll_s)
            read_end, write_end = os.pipe()
            try:   # room for a burst: a full pipe would block zenoh's threads on their next line
                import fcntl

                fcntl.fcntl(write_end, 1031, 1 << 20)   # F_SETPIPE_SZ
            except OSError:
                pass
            sys.stdout.flush()
            self._stdout = os.dup(1)
            os.dup2(write_end, 1)
            os.close(write_end)
            sys.stdout = io.TextIOWrapper(io.FileIO(os.dup(self._stdout), "w"), encoding=sys.stdout.encoding,
                                          errors=sys.stdout.errors, line_buffering=bool(sys.stdout.line_buffering),
                                          write_through=getattr(sys.stdout, "write_through", False))
            os.set_blocking(read_end, False)
            self._fd = read_end
            self._thread = threading.Thread(target=self._read, name="zenoh-log", daemon=True)
            self._thread.start()
            atexit.register(self.drain)   # the lines of a site's last moments
            zenoh.init_log_from_env_or(self.filter)
            cls._installed = self
            return self

    def _read(self) -> None:
        while True:
            try:
                select.select([self._fd], [], [], 1.0)
            except (OSError, ValueError):
                return
            if not self.drain():
                return
            time.sleep(self.poll_s)

    def drain(self) -> bool:
        """Handle every complete line waiting in the pipe; False once its write end has closed."""
        with self._read_lock:
            while True:
                try:
                    chunk = os.read(self._fd, 1 << 20)
                except BlockingIOError:
                    return True
                except OSError:
                    return False
                if not chunk:
                    return False
                *lines, self._tail = (self._tail + chunk).split(b"\n")
                for raw in lines:
                    self.handle(raw + b"\n")

    def handle(self, raw: bytes) -> None:
        """One line written to descriptor 1: zenoh's into the log, anything else passed through."""
        line = parse_line(raw)
        if line is None:
            try:
                os.write(self._stdout, raw)
            except OSError:
                pass
            return
        self.lines += 1
        event = self._classify(line)
        if event is not None:
            kind, detail = event
            if self.ledger.record(kind, detail):
                log.warning("security: %s %s", kind, detail)
            return
        level = _LEVELS[line.level]
        if level == logging.WARNING and line.message.startswith(_EXPECTED):
            level = logging.INFO
        if log.isEnabledFor(level):
            log.log(level, "%s: %s", line.target, line.message.removesuffix(_HINT))


class LinkWatch:
    """Flag a second peer presenting a certificate that a connected peer already holds.

    zenoh's TLS links carry the peer's certificate common name (``Link.auth_identifier``).  Two
    zenoh ids behind one site's name mean a copied key: the access control cannot tell them apart
    (both may publish what that site may), so the site logs an error and counts a ``duplicate``.
    A common name that is no site of the test is counted as ``refused`` (the access control
    gives it nothing).

    Parameters
    ----------
    session : zenoh.Session
    sites : iterable of str
        The test's site names (the common names its certificates carry).
    """

    def __init__(self, session, sites: Iterable[str], ledger: SecurityLedger | None = None) -> None:
        self.sites = set(sites)
        self.ledger = ledger or _LEDGER
        self.holders: dict[str, set[str]] = {}   # common name -> zenoh ids of the peers presenting it
        self._lock = threading.Lock()
        self._listener = session.info.declare_link_events_listener(self._event, history=True)

    def _event(self, event) -> None:
        import zenoh

        link = event.link
        name, zid = link.auth_identifier, str(link.zid)
        if not name:
            return
        with self._lock:
            holders = self.holders.setdefault(name, set())
            if event.kind != zenoh.SampleKind.PUT:
                holders.discard(zid)
                return
            others = holders - {zid}
            holders.add(zid)
        if name not in self.sites:
            if self.ledger.record("refused", f"peer {zid[:8]} at {link.dst} presents certificate {name!r}, no site "
                                             "of this test: everything it sends is denied"):
                log.warning("security: refused peer %s at %s: certificate %r names no site of this test",
                            zid[:8], link.dst, name)
        elif others:
            detail = (f"a second peer ({zid[:8]} at {link.dst}) presents the {name} site's certificate, which "
                      f"{', '.join(sorted(o[:8] for o in others))} already holds: a copied key?")
            self.ledger.record("duplicate", detail)
            log.error("security: %s", detail)

    def close(self) -> None:
        try:
            self._listener.undeclare()
        except Exception:  # noqa: BLE001 - the session may be closed already
            pass
