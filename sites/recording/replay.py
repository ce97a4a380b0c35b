"""Replay a recording: republish its streams on zenoh (and to a live view) at their recorded pace.

``rths replay FILE.mcap [--speed X]`` plays a site's recording back as if the run were happening:
every message goes out, in log-time order, on a zenoh key derived from its topic
(:func:`key_for`), with the recorded message bytes as the payload and the recorded log time
(int64 ns, little endian) as the attachment.  The schedule is kept by sleeping until each
message's time (``(log_time - first) / speed``), never by spinning, as a process that also serves
zenoh must.  With ``--live`` the same messages feed a Foxglove WebSocket server
(:mod:`rths.sites.recording.live`).

The wire layout of the live system (binary, versioned) belongs to :mod:`rths.bus`; until it is
defined the replay publishes the recorded JSON, and :func:`key_for` is the one place that maps a
topic to a key.
"""

from __future__ import annotations

import argparse
import math
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["key_for", "read_messages", "replay", "ReplayStats", "session_config", "replay_main",
           "add_replay_arguments", "DEFAULT_KEY_PREFIX"]

#: zenoh keys of replayed streams: ``<prefix>/<site>/<stream>``
DEFAULT_KEY_PREFIX = "rths/replay"

#: sleep only when at least this far ahead of the schedule (s): messages due together go together
_AHEAD = 0.5e-3


def key_for(topic: str, key_prefix: str = DEFAULT_KEY_PREFIX) -> str:
    """The zenoh key of a recorded topic: ``/rths/<site>/<stream>`` -> ``<prefix>/<site>/<stream>``."""
    parts = [p for p in topic.split("/") if p]
    if parts and parts[0] == "rths":
        parts = parts[1:]
    return "/".join([key_prefix.strip("/"), *parts])


@dataclass
class Message:
    """One recorded message: log time (ns), topic, payload bytes, and its channel's schema."""

    log_time: int
    topic: str
    data: bytes
    schema_name: str = ""
    schema_encoding: str = ""
    schema_data: bytes = b""
    message_encoding: str = "json"


def read_messages(path, streams=None) -> list[Message]:
    """Every message of a recording in log-time order (recovering a truncated file's chunks).

    ``streams``: keep only these stream names (the topic's last part).
    """
    from mcap.records import Channel, Chunk, Schema
    from mcap.records import Message as McapMessage
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    schemas, channels, out = {}, {}, []

    def take(r):
        if isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            channels[r.id] = r
        elif isinstance(r, McapMessage):
            ch = channels.get(r.channel_id)
            if ch is None or (streams is not None and ch.topic.rsplit("/", 1)[-1] not in streams):
                return
            s = schemas.get(ch.schema_id)
            out.append(Message(r.log_time, ch.topic, bytes(r.data), s.name if s else "", s.encoding if s else "",
                               bytes(s.data) if s else b"", ch.message_encoding))

    with open(path, "rb") as f:
        try:
            for r in StreamReader(f, emit_chunks=True).records:
                if isinstance(r, Chunk):
                    try:
                        recs = breakup_chunk(r, validate_crc=True)
                    except Exception:  # noqa: BLE001 - a damaged chunk: skip it
                        continue
                    for inner in recs:
                        take(inner)
                else:
                    take(r)
        except Exception:  # noqa: BLE001 - no footer: everything up to the last complete record is kept
            pass
    out.sort(key=lambda m: m.log_time)   # stable: messages of one time keep their file order
    return out


@dataclass
class ReplayStats:
    """What a replay did: messages sent, the recorded and the replayed span, the worst lag (s)."""

    messages: int = 0
    recorded_s: float = 0.0
    replayed_s: float = 0.0
    max_lag_s: float = 0.0
    keys: list = field(default_factory=list)


def replay(path, session=None, speed: float = 1.0, key_prefix: str = DEFAULT_KEY_PREFIX, *,
           streams=None, sink=None, messages: list[Message] | None = None) -> ReplayStats:
    """Republish a recording on an open zenoh session at its recorded pace.

    Parameters
    ----------
    path : str or Path
        One site's MCAP recording.
    session : zenoh.Session, optional
        Where to publish (None: only ``sink``).
    speed : float
        Pace factor: 2 plays twice as fast; ``math.inf`` sends without waiting.
    key_prefix : str
        Keys are :func:`key_for` ``(topic, key_prefix)``.
    streams : iterable of str, optional
        Replay only these streams.
    sink : callable, optional
        Also called as ``sink(message)`` for every message (a live view).
    messages : list of Message, optional
        Already read with :func:`read_messages` (then ``path`` is only named in errors).
    """
    if not (speed > 0):
        raise ValueError(f"speed must be positive (1 = recorded pace, inf = as fast as possible), got {speed!r}")
    msgs = read_messages(path, streams) if messages is None else messages
    stats = ReplayStats(messages=0)
    if not msgs:
        return stats
    pubs = {}
    if session is not None:
        import zenoh

        for topic in dict.fromkeys(m.topic for m in msgs):
            key = key_for(topic, key_prefix)
            enc = zenoh.Encoding.APPLICATION_JSON if msgs[0].message_encoding == "json" else None
            pubs[topic] = session.declare_publisher(key, encoding=enc)
            stats.keys.append(key)
    first = msgs[0].log_time
    start = time.monotonic()
    paced = math.isfinite(speed)
    pack = struct.Struct("<q").pack
    for m in msgs:
        if paced:
            due = start + (m.log_time - first) / 1e9 / speed
            ahead = due - time.monotonic()
            if ahead > _AHEAD:
                time.sleep(ahead)
            else:
                stats.max_lag_s = max(stats.max_lag_s, -ahead)
        pub = pubs.get(m.topic)
        if pub is not None:
            pub.put(m.data, attachment=pack(m.log_time))
        if sink is not None:
            sink(m)
        stats.messages += 1
    stats.replayed_s = time.monotonic() - start
    stats.recorded_s = (msgs[-1].log_time - first) / 1e9
    for p in pubs.values():
        p.undeclare()
    return stats


def session_config(listen=(), connect=()):
    """A zenoh peer config that stays on this machine: no scouting, explicit endpoints only.

    Every endpoint must be ``tcp/127.0.0.1:PORT`` (the project's network rule).  The lead's
    :mod:`rths.bus` session helper supersedes this once it lands.
    """
    import json

    import zenoh

    for ep in (*listen, *connect):
        if not str(ep).startswith("tcp/127.0.0.1:"):
            raise ValueError(f"zenoh endpoint {ep!r} must be tcp/127.0.0.1:PORT (traffic stays on this machine)")
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return conf


# -- command line (rths.cli.analyze registers it) ---------------------------------------------

def add_replay_arguments(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The ``rths replay`` arguments."""
    ap.add_argument("recording", help="a site's .mcap recording")
    ap.add_argument("--speed", type=float, default=1.0, help="pace factor (1 = recorded pace; inf = no waiting)")
    ap.add_argument("--key-prefix", default=DEFAULT_KEY_PREFIX, help="zenoh key prefix of the replayed streams")
    ap.add_argument("--listen", action="append", default=[], metavar="tcp/127.0.0.1:PORT",
                    help="zenoh endpoint to listen on (repeatable)")
    ap.add_argument("--connect", action="append", default=[], metavar="tcp/127.0.0.1:PORT",
                    help="zenoh endpoint to connect to (repeatable)")
    ap.add_argument("--no-zenoh", action="store_true", help="do not publish on zenoh (with --live)")
    ap.add_argument("--live", action="store_true", help="serve the streams to the Foxglove app too")
    ap.add_argument("--port", type=int, default=0, help="live view port on 127.0.0.1 (0: any free port)")
    ap.add_argument("--streams", default=None, help="comma-separated streams to replay (default: all)")
    return ap


def replay_main(args) -> int:
    """``rths replay FILE.mcap [--speed X] [--live] ...``: returns the exit status."""
    from rths.errors import UserError

    path = Path(args.recording)
    if path.is_dir():   # a run directory: it holds one recording per site
        files = sorted(p.name for p in path.glob("*.mcap"))
        hint = f"give one of its recordings: {', '.join(str(path / f) for f in files)}" if files else \
            "it holds no .mcap recording"
        raise UserError(f"recording {path}: is a folder; {hint}")
    if not path.is_file():
        raise UserError(f"recording {path}: no such file")
    if not (args.speed > 0):
        raise UserError(f"--speed must be positive, got {args.speed}")
    streams = [s for s in args.streams.split(",") if s] if args.streams else None
    msgs = read_messages(path, streams)
    if not msgs:
        raise UserError(f"{path} holds no messages to replay")
    session = live = None
    try:
        if not args.no_zenoh:
            import zenoh

            try:
                conf = session_config(args.listen, args.connect)
            except ValueError as exc:
                raise UserError(str(exc)) from None
            session = zenoh.open(conf)
        sink = None
        if args.live:
            from rths.sites.recording.live import LiveView

            live = LiveView(port=args.port)
            live.declare(msgs)
            print(f"live view: {live.url}  (Foxglove app: open connection, layout {live.layout_path})", flush=True)
            sink = live.feed
        print(f"replaying {len(msgs)} messages from {path} at {args.speed:g}x", flush=True)
        stats = replay(path, session, args.speed, args.key_prefix, sink=sink, messages=msgs)
        print(f"replayed {stats.messages} messages: {stats.recorded_s:.3f} s recorded in {stats.replayed_s:.3f} s "
              f"(worst lag {stats.max_lag_s * 1e3:.1f} ms)", flush=True)
    finally:
        if live is not None:
            live.close()
        if session is not None:
            session.close()
    return 0
