"""The site recorder: every stream a site sees, written to its own MCAP file without stalling the loop.

A lab keeps what each site saw; the analysis is done from those files (:mod:`rths.analysis.recording`).
One :class:`Recorder` per site writes one MCAP file with one channel per stream, topic
``/rths/<site>/<stream>``:

============  ===========================================================================
stream        message (JSON; every per-step message carries the step index ``k`` and ``t``)
============  ===========================================================================
trial         ``k, t, xd, vd, ad``: the target of step ``k`` (one entry per actuator)
command       ``k, t, ctrl`` and optionally ``error``: what the controller commanded
daq           ``k, t, xm, fm`` measured at the end of step ``k``; ``x_true, f_true`` when known
response      ``k, t, x`` and ``x_ref``: the numerical substructure's recorded DOFs and the
              reference response (numerical site), so the criteria can be recomputed from the file
controller    ``k, t`` plus the controller's internals (free-form numbers)
can           ``k, t, timestamp, id, dlc, data`` (hex), ``direction`` (``rx``/``tx``): raw frames
timing        ``k, t, lateness, latency, late, predicted``: the loop's clock
events        the ``foxglove.Log`` schema (timestamp, level, message, name) plus ``k``
============  ===========================================================================

Metadata records (MCAP ``Metadata``) carry the site (``rths.site``: name, dt, actuators, the
clock's epoch) and anything the caller adds (the resolved test definition, the outcome); model
files go in as attachments.

Design (``bench/recorder_cost.py`` measured the alternatives on this machine): the control loop
only appends a tuple to a bounded :class:`collections.deque` (about 0.3 us per message).  In a
:class:`Recorder` a writer thread drains it every few milliseconds, encodes JSON and hands the
bytes to foxglove-sdk's Rust MCAP writer (about 1 us per message), and finishes a chunk at least
every ``flush_interval`` (100 ms).  That thread shares the interpreter with the loop; the sites
therefore use a :class:`ProcessRecorder`, whose thread only pickles small batches down a pipe to a
child process that runs a :class:`Recorder` on them.  A full queue drops the message and counts it
(:attr:`Recorder.dropped`; the goal is zero).  A writer killed with -9 leaves a file without its
footer whose complete chunks :func:`rths.analysis.recording.read_recording` recovers (at most one
flush interval is lost); a site killed with -9 leaves its recorder process to finish the file.

The same foxglove context can feed a live view (:mod:`rths.sites.recording.live`): the Foxglove app then
sees the channels while they are recorded.

References
----------
.. [1] Foxglove, "MCAP file format specification", https://mcap.dev/spec (chunks, summary,
   metadata and attachment records).
"""

from __future__ import annotations

import json
import logging
import math
import os
import pickle
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

__all__ = ["Recorder", "ProcessRecorder", "record_run", "STREAMS", "SCHEMAS", "topic", "LOG_LEVELS", "PROFILE"]

#: MCAP header profile of rths recordings
PROFILE = "rths"

#: foxglove.Log levels
log = logging.getLogger(__name__)

LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}

_NUM = {"type": "number"}
_ARR = {"type": "array", "items": {"type": ["number", "null"]}}
_STEP = {"k": {"type": "integer", "description": "step index"},
         "t": {"type": "number", "description": "site clock (s since the recording's epoch)"}}


def _schema(title: str, description: str, props: dict, required=("k", "t")) -> dict:
    return {"title": title, "description": description, "type": "object",
            "properties": {**_STEP, **props}, "required": list(required)}


#: JSON schema of every stream (channel schema encoding ``jsonschema``)
SCHEMAS: dict[str, dict] = {
    "trial": _schema("rths.Trial", "target of step k: desired displacement (m), velocity, acceleration; "
                              "aux: the auxiliary commands in force (an MR damper's current set-point, A)",
                     {"xd": _ARR, "vd": _ARR, "ad": _ARR, "aux": _ARR}, ("k", "t", "xd")),
    "command": _schema("rths.Command", "actuator command of step k and the tracking error the controller saw",
                       {"ctrl": _ARR, "error": _ARR}, ("k", "t", "ctrl")),
    "daq": _schema("rths.Daq", "measured displacement (m) and force (N) at the end of step k; truth when known",
                   {"xm": _ARR, "fm": _ARR, "x_true": _ARR, "f_true": _ARR}, ("k", "t", "xm", "fm")),
    "response": _schema("rths.Response", "recorded DOFs of the numerical substructure and the reference response",
                        {"x": _ARR, "x_ref": _ARR}, ("k", "t", "x")),
    "controller": {"title": "rths.ControllerInternals", "type": "object",
                   "description": "free-form internals of the outer-loop controller at step k",
                   "properties": dict(_STEP), "additionalProperties": True, "required": ["k", "t"]},
    "can": _schema("rths.CanFrame", "one raw CAN frame seen by the site",
                   {"timestamp": _NUM, "id": {"type": "integer"}, "dlc": {"type": "integer"},
                    "data": {"type": "string", "description": "payload, hex"},
                    "direction": {"type": "string", "enum": ["rx", "tx"]}},
                   ("k", "t", "id", "dlc", "data", "direction")),
    "timing": _schema("rths.LoopTiming", "the loop's clock at step k: lateness and latency (s)",
                      {"lateness": _NUM, "latency": {"type": ["number", "null"]},
                       "late": {"type": "boolean"}, "predicted": {"type": "boolean"}},
                      ("k", "t", "lateness")),
    # the Foxglove Log schema (foxglove.dev/docs: foxglove.Log), plus the step index
    "events": {"title": "foxglove.Log", "type": "object",
               "properties": {
                   "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                                  "nsec": {"type": "integer"}}},
                   "level": {"type": "integer", "description": "0 unknown, 1 debug, 2 info, 3 warning, "
                                                              "4 error, 5 fatal"},
                   "message": {"type": "string"}, "name": {"type": "string"},
                   "file": {"type": "string"}, "line": {"type": "integer"},
                   "k": {"type": ["integer", "null"]}},
               "required": ["timestamp", "level", "message"]},
}

#: the streams, in channel order
STREAMS = tuple(SCHEMAS)
_ID = {s: i for i, s in enumerate(STREAMS)}
_META, _ATTACH = -1, -2  # queue items that are not messages
_COMPRESSION = ("zstd", "lz4", "none")


def topic(site: str, stream: str) -> str:
    """The MCAP topic of ``stream`` at ``site``: ``/rths/<site>/<stream>``."""
    return f"/rths/{site}/{stream}"


def _check_site(site: str) -> str:
    if not isinstance(site, str) or not site or not all(c.isalnum() or c in "-_." for c in site):
        raise ValueError(f"site name must be letters, digits, '-', '_' or '.' (it becomes a topic), got {site!r}")
    return site


# -- JSON encoding in the writer thread ---------------------------------------------------------
# repr() of a float round-trips exactly, so criteria recomputed from the file equal the live ones;
# non-finite values (never valid JSON) become null.

def _f(x) -> str:
    r = repr(float(x))
    return r if r[-1].isdigit() else "null"


def _a(v) -> str:
    if isinstance(v, list):
        s = repr(v)
        if not any(c in s for c in "n(TF"):   # plain finite numbers (no inf/nan, np.float64, bools)
            return s.replace(" ", "")
        return "[" + ",".join(_f(x) for x in v) + "]"
    if isinstance(v, (int, float)):
        return "[" + _f(v) + "]"
    return _a(np.asarray(v, dtype=float).ravel().tolist())


def _opt(name: str, v) -> str:
    return "" if v is None else f',"{name}":{_a(v)}'


def _encode(stream: int, item: tuple) -> bytes:
    if stream == 7:    # events: foxglove.Log (its k may be None)
        _, k, log_ns, level, message, name = item
        return json.dumps({"timestamp": {"sec": log_ns // 1_000_000_000, "nsec": log_ns % 1_000_000_000},
                           "level": level, "message": message, "name": name,
                           "k": None if k is None else int(k)}).encode()
    k, t = item[1], item[2]
    head = f'{{"k":{int(k)},"t":{_f(t)}'
    if stream == 0:    # trial
        _, _, _, xd, vd, ad, aux = item
        return f'{head},"xd":{_a(xd)}{_opt("vd", vd)}{_opt("ad", ad)}{_opt("aux", aux)}}}'.encode()
    if stream == 1:    # command
        _, _, _, ctrl, err = item
        return f'{head},"ctrl":{_a(ctrl)}{_opt("error", err)}}}'.encode()
    if stream == 2:    # daq
        _, _, _, xm, fm, xt, ft = item
        return f'{head},"xm":{_a(xm)},"fm":{_a(fm)}{_opt("x_true", xt)}{_opt("f_true", ft)}}}'.encode()
    if stream == 3:    # response
        _, _, _, x, xr = item
        return f'{head},"x":{_a(x)}{_opt("x_ref", xr)}}}'.encode()
    if stream == 4:    # controller
        body = json.dumps(_plain(item[3]), allow_nan=False, separators=(",", ":"))
        return (head + ("," + body[1:] if len(body) > 2 else "}")).encode()
    if stream == 5:    # can
        _, _, _, ts, fid, data, direction = item
        return (f'{head},"timestamp":{_f(ts)},"id":{int(fid)},"dlc":{len(data)},'
                f'"data":"{bytes(data).hex()}","direction":"{direction}"}}').encode()
    if stream == 6:    # timing
        _, _, _, late_s, lat, late, pred = item
        lat_s = "null" if lat is None else _f(lat)
        return (f'{head},"lateness":{_f(late_s)},"latency":{lat_s},'
                f'"late":{"true" if late else "false"},"predicted":{"true" if pred else "false"}}}').encode()
    raise ValueError(f"unknown stream {stream}")


def _plain(d: dict) -> dict:
    """Controller internals as JSON-safe values (floats, lists; non-finite -> None)."""
    out = {}
    for key, v in d.items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, (list, tuple)):
            v = [None if isinstance(x, float) and not math.isfinite(x) else float(x) for x in v]
        elif isinstance(v, (bool, np.bool_)):
            v = bool(v)
        elif isinstance(v, (int, np.integer)):
            v = int(v)
        elif isinstance(v, (float, np.floating)):
            v = float(v) if math.isfinite(v) else None
        out[str(key)] = v
    return out


_ND = np.ndarray


def _snap(v):
    """A value the writer thread may read later: arrays are copied (a caller may reuse its buffer)."""
    return v.tolist() if isinstance(v, np.ndarray) else v


class Recorder:
    """One site's MCAP recorder: non-blocking ``log_*`` calls from the loop, a writer thread.

    Parameters
    ----------
    path : str or Path
        MCAP file to write (its folder must exist; an existing file is refused unless
        ``overwrite``).
    site_name : str
        The site (``numerical``, ``experimental``, ...): topics are ``/rths/<site>/<stream>``.
    dt : float
        Step of the site's loop (s), stored in the ``rths.site`` metadata.
    n_actuators : int
        Actuator DOFs (metadata).
    epoch_ns : int, optional
        Unix time (ns) of the site clock's zero; log time = ``epoch_ns + t * 1e9``.  Default: now.
    queue_size : int
        Bound of the queue between the loop and the writer (messages); beyond it messages are
        dropped and counted.
    flush_interval : float
        The writer finishes a chunk at least this often (s) while messages arrive.
    metadata : dict of str -> str, optional
        Extra fields of the ``rths.site`` metadata record.
    streams : iterable of str, optional
        Channels to create (default: all of :data:`STREAMS`).
    context : foxglove.Context, optional
        Log into this foxglove context (e.g. one a live view also serves); default: a new one.
    overwrite : bool
        Replace an existing file.

    Notes
    -----
    ``log_*`` methods may be called from the loop thread (and ``log_event``/``log_can`` from any
    other thread); they never block.  ``write_metadata``/``attach`` go through the same queue, so
    records keep their order.  Call :meth:`close` once (or use the recorder as a context manager)
    to drain the queue and write the MCAP summary and footer.
    """

    def __init__(self, path, site_name: str, *, dt: float, n_actuators: int = 1,
                 epoch_ns: int | None = None, queue_size: int = 1 << 18, flush_interval: float = 0.1,
                 metadata: dict | None = None, streams=None, context=None, overwrite: bool = False,
                 compression: str = "zstd") -> None:
        wanted = self._configure(path, site_name, dt, n_actuators, epoch_ns, queue_size, flush_interval,
                                 streams, overwrite, compression)
        self._open_writer(wanted, context, overwrite, compression)
        site_meta = {"site": self.site, "dt": repr(self.dt), "n_actuators": str(self.n_actuators),
                     "epoch_ns": str(self.epoch_ns), "streams": ",".join(wanted)}
        site_meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        self.write_metadata("rths.site", site_meta)
        self._thread = threading.Thread(target=self._run, name=f"recorder-{self.site}", daemon=True)
        self._thread.start()

    def _configure(self, path, site_name, dt, n_actuators, epoch_ns, queue_size, flush_interval, streams,
                   overwrite, compression) -> tuple[str, ...]:
        """Check the arguments and set up the queue; returns the streams to record."""
        self.site = _check_site(site_name)
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise ValueError(f"recording path {self.path}: folder {self.path.parent} does not exist")
        if self.path.exists() and not overwrite:
            raise ValueError(f"recording path {self.path} exists; choose a new file or pass overwrite=True")
        if not (dt > 0):
            raise ValueError(f"dt must be a positive step in seconds, got {dt!r}")
        if not (0 < flush_interval <= 1.0):
            raise ValueError(f"flush_interval must be in (0, 1] s, got {flush_interval!r}")
        if int(queue_size) < 1:
            raise ValueError(f"queue_size must be a positive number of messages, got {queue_size!r}")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}, got {compression!r}")
        wanted = tuple(STREAMS if streams is None else streams)
        unknown = [s for s in wanted if s not in SCHEMAS]
        if unknown:
            raise ValueError(f"unknown streams {unknown}; choose from {', '.join(STREAMS)}")
        self.dt = float(dt)
        self.n_actuators = int(n_actuators)
        self.epoch_ns = time.time_ns() if epoch_ns is None else int(epoch_ns)
        self.flush_interval = float(flush_interval)
        self.queue_size = int(queue_size)
        self.dropped = 0          #: messages refused because the queue was full
        self.written = 0          #: messages handed to the MCAP writer
        self.failed = 0           #: messages that could not be encoded (logged, skipped)
        self.high_water = 0       #: most messages waiting at once (seen by the writer)
        self._fault: str | None = None   # an injected fault (inject_fault)
        self._q: deque = deque()
        self._room = self.queue_size   # 0 once closed: later messages are counted as dropped
        self._closed = False
        self._stop = threading.Event()
        return wanted

    def _open_writer(self, wanted, context, overwrite: bool, compression: str) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        comp = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}[compression]
        self.context = context if context is not None else foxglove.Context()
        # compression_threads=0: compress in the writer thread, no extra thread pool on a small machine
        opts = MCAPWriteOptions(compression=comp, profile=PROFILE, compression_threads=0)
        self._writer = foxglove.open_mcap(self.path, allow_overwrite=overwrite, context=self.context,
                                          writer_options=opts)
        self._channels = [None] * len(STREAMS)
        for s in wanted:
            ch = foxglove.Channel(topic(self.site, s), schema=SCHEMAS[s], context=self.context,
                                  metadata={"site": self.site, "stream": s})
            self._channels[_ID[s]] = ch.base

    # -- the loop's side: append and return -----------------------------------------------------
    # The hot methods are written out (no helper calls): each costs well under a microsecond.
    @property
    def thread_id(self) -> int | None:
        """The OS id of the thread that takes the queue (its scheduling can be set: ``chrt -p``)."""
        return self._thread.native_id

    @property
    def alive(self) -> bool:
        """The writer thread still runs (False once it died or the recorder was closed)."""
        return self._thread.is_alive()

    @property
    def waiting(self) -> int:
        """Messages queued and not yet written."""
        return len(self._q)

    def inject_fault(self, kind: str) -> None:
        """Fault injection (``rths run --inject kill:recorder`` / ``stop:recorder``): the writer
        thread ends at once, as if it had died (``"kill"``), or stalls (``"stop"``) until
        :meth:`close`.  What it wrote before stays readable."""
        if kind not in ("kill", "stop"):
            raise ValueError(f"recorder fault must be 'kill' or 'stop', got {kind!r}")
        self._fault = kind

    def _put(self, item: tuple) -> None:
        if len(self._q) < self._room:
            self._q.append(item)
        else:
            self.dropped += 1

    def log_trial(self, k: int, t: float, xd, vd=None, ad=None, aux=None) -> None:
        """Target of step ``k``: desired displacement (m), velocity (m/s), acceleration (m/s^2),
        and the auxiliary commands in force (``aux``: an MR damper's current set-point, A)."""
        if len(self._q) < self._room:
            self._q.append((0, k, t, xd.tolist() if type(xd) is _ND else xd,
                            vd.tolist() if type(vd) is _ND else vd, ad.tolist() if type(ad) is _ND else ad,
                            aux.tolist() if type(aux) is _ND else aux))
        else:
            self.dropped += 1

    def log_command(self, k: int, t: float, ctrl, error=None) -> None:
        """Actuator command of step ``k``; ``error``: the tracking error ``x_m - x_d`` it acted on."""
        if len(self._q) < self._room:
            self._q.append((1, k, t, ctrl.tolist() if type(ctrl) is _ND else ctrl,
                            error.tolist() if type(error) is _ND else error))
        else:
            self.dropped += 1

    def log_daq(self, k: int, t: float, xm, fm, x_true=None, f_true=None) -> None:
        """Measured displacement (m) and force (N) at the end of step ``k``; the truth when known."""
        if len(self._q) < self._room:
            self._q.append((2, k, t, xm.tolist() if type(xm) is _ND else xm, fm.tolist() if type(fm) is _ND else fm,
                            x_true.tolist() if type(x_true) is _ND else x_true,
                            f_true.tolist() if type(f_true) is _ND else f_true))
        else:
            self.dropped += 1

    def log_response(self, k: int, t: float, x, x_ref=None) -> None:
        """Numerical site: displacement of the recorded DOFs at step ``k`` and the reference's."""
        if len(self._q) < self._room:
            self._q.append((3, k, t, x.tolist() if type(x) is _ND else x,
                            x_ref.tolist() if type(x_ref) is _ND else x_ref))
        else:
            self.dropped += 1

    def log_timing(self, k: int, t: float, lateness: float, latency: float | None = None,
                   late: bool = False, predicted: bool = False) -> None:
        """The loop's clock at step ``k``: tick lateness (s), measurement latency (s), flags."""
        if len(self._q) < self._room:
            self._q.append((6, k, t, lateness, latency, late, predicted))
        else:
            self.dropped += 1

    def log_controller(self, k: int, t: float, internals: dict) -> None:
        """Free-form controller internals at step ``k`` (numbers or short arrays)."""
        self._put((4, k, t, {a: _snap(b) for a, b in internals.items()}))

    def log_can(self, k: int, t: float, arbitration_id: int, data: bytes, direction: str,
                timestamp: float | None = None) -> None:
        """One raw CAN frame (``direction`` ``"rx"`` or ``"tx"``; ``timestamp``: the bus's, s)."""
        self._put((5, k, t, t if timestamp is None else timestamp, arbitration_id, bytes(data), direction))

    def log_event(self, level: str, message: str, *, k: int | None = None, t: float | None = None,
                  name: str | None = None) -> None:
        """An event (``foxglove.Log``): ``level`` one of debug, info, warning, error, fatal."""
        if level not in LOG_LEVELS:
            raise ValueError(f"event level must be one of {', '.join(LOG_LEVELS)}, got {level!r}")
        log_ns = time.time_ns() if t is None else self.epoch_ns + int(round(t * 1e9))
        self._put((7, k, log_ns, LOG_LEVELS[level], str(message), name or self.site))

    def write_metadata(self, name: str, fields: dict) -> None:
        """A metadata record (string key/values), e.g. the resolved test definition."""
        self._put((_META, name, {str(a): str(b) for a, b in fields.items()}))

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """An attachment (a model file, the test definition as written)."""
        self._put((_ATTACH, name, bytes(data), media_type))

    # -- the writer thread ----------------------------------------------------------------------
    def _run(self) -> None:
        q, chans, epoch = self._q, self._channels, self.epoch_ns
        last_flush = time.monotonic()
        pending = 0
        while True:
            if self._fault == "kill":
                return
            if self._fault == "stop":
                self._stop.wait(0.05)
                continue
            stopping = self._stop.is_set()
            n = 0
            self.high_water = max(self.high_water, len(q))
            while q:
                item = q.popleft()
                sid = item[0]
                if sid >= 0:
                    ch = chans[sid]
                    if ch is not None:
                        log_ns = item[2] if sid == 7 else epoch + int(round(item[2] * 1e9))
                        try:
                            data = _encode(sid, item)
                        except (TypeError, ValueError) as exc:   # one bad message never ends the recording
                            self.failed += 1
                            if self.failed <= 3:
                                log.warning("recorder %s: message of stream %s not recorded: %s", self.site, sid, exc)
                            continue
                        ch.log(data, log_ns)
                        self.written += 1
                        pending += 1
                elif sid == _META:
                    self._writer.write_metadata(item[1], item[2])
                else:
                    now = time.time_ns()
                    self._writer.attach(log_time=now, create_time=now, name=item[1], media_type=item[3],
                                        data=item[2])
                n += 1
                if n % 32 == 0:
                    time.sleep(0)   # let the loop thread have the interpreter between small batches
                if time.monotonic() - last_flush >= self.flush_interval:
                    break
            now = time.monotonic()
            if pending and now - last_flush >= self.flush_interval:
                self._writer.flush()   # finish the chunk: a killed process loses at most this much
                pending = 0
                last_flush = now
            elif not pending:
                last_flush = now
            if stopping and not q:
                return
            if not q:
                self._stop.wait(0.005)

    # -- ending ---------------------------------------------------------------------------------
    def close(self) -> None:
        """Drain the queue, write the summary and footer, release the file. Idempotent."""
        if not self._drain():
            return
        self._writer.close()
        for ch in self._channels:
            if ch is not None:
                ch.close()

    def _drain(self) -> bool:
        """Refuse new messages, end an injected stall and let the thread empty the queue; False
        if the recorder was closed already."""
        if self._closed:
            return False
        self._closed = True
        self._room = 0
        if self._fault == "stop":   # a stalled writer drains what it can before the footer
            self._resume()
            self._fault = None
        self._stop.set()
        self._thread.join()
        return True

    def _resume(self) -> None:
        """End a ``stop`` fault (the writer thread only checks the flag)."""

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def stats(self) -> dict:
        """``written``, ``dropped``, ``high_water`` and the queue bound, for the run's summary."""
        return {"written": self.written, "dropped": self.dropped, "failed": self.failed, "high_water": self.high_water,
                "queue_size": self.queue_size, "path": str(self.path)}


class ProcessRecorder(Recorder):
    """A :class:`Recorder` whose encoding and MCAP writing run in a child process.

    The loop's side is the same (``log_*`` append a tuple to a bounded deque and return); a
    shipper thread sends the queued tuples, pickled in small batches, down a pipe to a child
    process (``python -m rths.sites.recording.recorder``) that runs a :class:`Recorder` on them.  The loop
    process then never spends interpreter time on JSON or on the MCAP writer: what is left of the
    recorder there is a deque append per message and a ``pickle.dumps`` of a few dozen tuples
    every few milliseconds (``bench/recorder_cost.py`` measures both designs against no recorder).

    The child ignores SIGINT and SIGTERM and ends when its pipe closes: when the site closes the
    recorder, and also when the site process is killed, so a site killed with -9 still leaves a
    file with its summary and footer.  A child that dies (``rths run --inject kill:recorder``
    kills it with SIGKILL) or stalls (``stop:recorder``: SIGSTOP) is seen by
    :class:`rths.sites.lab.safety.RecorderWatch` through :attr:`alive` and :attr:`written`; a stalled
    child fills its pipe, the shipper blocks (outside the interpreter lock) and the deque grows
    to its bound, counting what it drops.

    Parameters are those of :class:`Recorder` except ``context`` (a live view serves the zenoh
    streams from its own process, :mod:`rths.sites.recording.live`).
    """

    #: most messages pickled at once: the shipper holds the interpreter lock for one batch
    BATCH = 128

    def __init__(self, path, site_name: str, *, dt: float, n_actuators: int = 1,
                 epoch_ns: int | None = None, queue_size: int = 1 << 18, flush_interval: float = 0.1,
                 metadata: dict | None = None, streams=None, overwrite: bool = False,
                 compression: str = "zstd") -> None:
        import subprocess
        import sys

        wanted = self._configure(path, site_name, dt, n_actuators, epoch_ns, queue_size, flush_interval,
                                 streams, overwrite, compression)
        config = {"path": str(self.path), "site": self.site, "dt": self.dt, "n_actuators": self.n_actuators,
                  "epoch_ns": self.epoch_ns, "queue_size": self.queue_size, "flush_interval": self.flush_interval,
                  "metadata": {str(k): str(v) for k, v in (metadata or {}).items()}, "streams": list(wanted),
                  "overwrite": bool(overwrite), "compression": compression}
        self._proc = subprocess.Popen([sys.executable, "-m", "rths.sites.recording.recorder", json.dumps(config)],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
        self.pid = self._proc.pid   #: the child process (fault injection, the soak's memory watch)
        self._child: dict = {}
        # the child says "ready" once its file is open: a recorder that cannot write fails here,
        # before the test, not silently during it
        if self._proc.stdout.readline().strip() != b"ready":
            code = self._proc.wait()
            raise RuntimeError(f"the recorder process of site {self.site} did not start (exit code {code}); "
                               "its error is above")
        self._thread = threading.Thread(target=self._run, name=f"recorder-{self.site}-shipper", daemon=True)
        self._thread.start()

    @property
    def alive(self) -> bool:
        """The shipper thread runs and the child process is alive."""
        return self._thread.is_alive() and self._proc.poll() is None

    def inject_fault(self, kind: str) -> None:
        """``"kill"``: SIGKILL the child; ``"stop"``: SIGSTOP it until :meth:`close`."""
        import signal

        if kind not in ("kill", "stop"):
            raise ValueError(f"recorder fault must be 'kill' or 'stop', got {kind!r}")
        self._fault = kind
        os.kill(self._proc.pid, signal.SIGKILL if kind == "kill" else signal.SIGSTOP)

    def _resume(self) -> None:
        import signal

        if self._proc.poll() is None:   # a stalled child drains before its footer
            os.kill(self._proc.pid, signal.SIGCONT)

    def _run(self) -> None:
        q, out, batch_size = self._q, self._proc.stdin, self.BATCH
        while True:
            stopping = self._stop.is_set()
            self.high_water = max(self.high_water, len(q))
            if q:
                batch = [q.popleft() for _ in range(min(batch_size, len(q)))]
                data = pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)
                try:
                    _write_all(out, len(data).to_bytes(4, "little") + data)
                except OSError:   # the child is gone: the watch sees it (alive is False)
                    return
                self.written += sum(1 for item in batch if item[0] >= 0)
                continue
            if stopping:
                return
            self._stop.wait(0.005)

    def close(self) -> None:
        """Ship what is queued, close the pipe and wait for the child's summary and footer."""
        import subprocess

        if not self._drain():
            return
        try:
            out, _ = self._proc.communicate(timeout=60.0)   # closes the pipe: the child's EOF
        except subprocess.TimeoutExpired:
            self._proc.kill()
            out, _ = self._proc.communicate()
            log.warning("recorder %s: the writer process did not finish within 60 s; killed", self.site)
        lines = (out or b"").decode(errors="replace").strip().splitlines()
        try:
            self._child = json.loads(lines[-1]) if lines else {}
        except ValueError:
            self._child = {}

    def stats(self) -> dict:
        """As :meth:`Recorder.stats`: before :meth:`close`, ``written`` counts the messages shipped to
        the writer process; after it, those the writer handed to the MCAP file (the child's count)."""
        child = self._child
        return {"written": child.get("written", self.written), "dropped": self.dropped + child.get("dropped", 0),
                "failed": child.get("failed", 0), "high_water": max(self.high_water, child.get("high_water", 0)),
                "queue_size": self.queue_size, "path": str(self.path), "process": True}


def _write_all(out, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = out.write(view)
        view = view[n:]


def _serve_pipe(config_json: str) -> int:
    """The recorder process: batches of queued tuples from stdin into a :class:`Recorder`."""
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the site decides when recording ends
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        os.nice(5)   # the control loops come first on a small machine
    except OSError:
        pass
    c = json.loads(config_json)
    rec = Recorder(c["path"], c["site"], dt=c["dt"], n_actuators=c["n_actuators"], epoch_ns=c["epoch_ns"],
                   queue_size=c["queue_size"], flush_interval=c["flush_interval"], metadata=c["metadata"],
                   streams=c["streams"], overwrite=c["overwrite"], compression=c["compression"])
    print("ready", flush=True)
    inp = sys.stdin.buffer
    half = rec.queue_size // 2
    try:
        while len(head := inp.read(4)) == 4:
            n = int.from_bytes(head, "little")
            body = inp.read(n)
            if len(body) < n:
                break
            for item in pickle.loads(body):
                rec._put(item)
            while rec.waiting > half and rec.alive:   # push back through the pipe, not into memory
                time.sleep(0.005)
    finally:
        rec.close()
        _report(json.dumps(rec.stats()))
    return 0


def _report(line: str) -> None:
    """The child's counts to the site; a site that was killed reads nothing, and that is fine."""
    import sys

    try:
        print(line, flush=True)
    except OSError:   # the pipe's reader is gone (the site died): the file is what matters
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())   # no second error when the interpreter flushes at exit


def record_run(recorder: Recorder, run, x_reference=None, *, outcome: bool = True) -> None:
    """Log a finished in-process run (:class:`rths.sites.loop.hybrid.HybridResult`) step by step.

    What a numerical and an experimental site would have recorded live, into one file: trial
    ``k`` is ``run.xd[k]``; daq ``k`` (measured at the end of step ``k``) is ``run.xm[k + 1]``;
    the command of step ``k`` with the tracking error it acted on; the hybrid and reference
    responses; the truth when the setup knew it; the loop timing of a periodic run.  With
    ``outcome``, the void status goes into an ``rths.outcome`` metadata record.
    """
    dt = run.dt
    n = run.steps
    tx = run.true_x
    if tx is None and run.sensor_error is not None:
        tx = run.xm - run.sensor_error
    tf = run.true_f
    xr = None if x_reference is None else np.asarray(x_reference, dtype=float)
    timing = run.timing
    for k in range(n):
        t = k * dt
        recorder.log_trial(k, t, run.xd[k])
        recorder.log_command(k, t, run.u[k], run.xm[k] - run.xd[k])
        recorder.log_response(k, t, run.x_hybrid[k], None if xr is None else xr[k])
        if k + 1 < n:
            xt = ft = None
            if tx is not None and len(tx) > k + 1:
                xt, ft = tx[k + 1], tf[k + 1]
            recorder.log_daq(k, t + dt, run.xm[k + 1], run.fm[k + 1], xt, ft)
        if timing is not None and k < timing.lateness.size:
            lat = float(timing.latency[k])
            recorder.log_timing(k, t, float(timing.lateness[k]), lat if math.isfinite(lat) else None,
                                bool(timing.late_daq[k]), False)
        if len(recorder._q) > recorder.queue_size // 2:   # an offline burst: let the writer catch up
            time.sleep(0.005)
    if outcome:
        recorder.write_metadata("rths.outcome", {"void": str(bool(run.void)).lower(),
                                                 "void_reason": run.void_reason or "", "steps": str(n)})


if __name__ == "__main__":   # the child of a ProcessRecorder
    import sys

    sys.exit(_serve_pipe(sys.argv[1]))
