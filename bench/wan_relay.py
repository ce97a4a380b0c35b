"""The WAN relay on real sockets: delivered one-way delays against the request, by message spacing.

Timestamped 16-byte messages through :class:`rths.sites.distributed.wan.TcpRelay` (20 +/- 2 ms, normal) at
spacings of 1, 2, 5 and 10 ms, and through a relay without delay at the same time (the
baseline: the machine's own latency).  On a byte stream a message cannot overtake the one
before it, so when the spacing is below the jitter the delivered delays are the requested ones
shifted up (head-of-line blocking); the link model's closed form of that shift
(``LinkChannel(ordered=True)``) is printed next to the measurement.  Writes
``bench/results/wan_relay.json``.

    python bench/wan_relay.py [--messages N]
"""

from __future__ import annotations

import argparse
import json
import platform
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np

from rths.bus.link_model import LinkChannel, WanProfile
from rths.sites.distributed.wan import TcpRelay

MSG = struct.Struct("<qq")


def measure(profiles, n, spacing):
    got = [[] for _ in profiles]
    servers, threads = [], []

    def receive(srv, out):
        conn, _ = srv.accept()
        buf = b""
        while len(out) < n:
            data = conn.recv(65536)
            if not data:
                break
            now = time.monotonic_ns()
            buf += data
            while len(buf) >= MSG.size:
                _, sent = MSG.unpack_from(buf)
                buf = buf[MSG.size:]
                out.append((now - sent) / 1e6)
        conn.close()

    for out in got:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        servers.append(srv)
        threads.append(threading.Thread(target=receive, args=(srv, out)))
        threads[-1].start()
    relays = [TcpRelay(0, srv.getsockname()[1], p).start() for srv, p in zip(servers, profiles)]
    conns = [socket.create_connection(("127.0.0.1", r.port)) for r in relays]
    for c in conns:
        c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    start = time.monotonic()
    for i in range(n):
        time.sleep(max(0.0, start + i * spacing - time.monotonic()))
        for c in conns:
            c.sendall(MSG.pack(i, time.monotonic_ns()))
    for t in threads:
        t.join(timeout=30)
    for c in conns:
        c.close()
    for r in relays:
        r.stop()
    for s in servers:
        s.close()
    return [np.array(o) for o in got]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=400)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "wan_relay.json"))
    args = ap.parse_args()
    prof = WanProfile(delay_ms=20.0, jitter_ms=2.0, seed=3)
    rows = []
    for spacing_ms in (1.0, 2.0, 5.0, 10.0):
        meas, base = measure([prof, WanProfile(distribution="constant")], args.messages, spacing_ms * 1e-3)
        ch = LinkChannel(prof, ordered=True, stream=77)
        t = np.arange(40000) * spacing_ms * 1e-3
        model = (np.array([ch.delivery(a) for a in t]) - t) * 1e3
        row = {"spacing_ms": spacing_ms, "requested_mean_ms": prof.mean_ms(), "requested_p99_ms": prof.quantile_ms(0.99),
               "model_in_order_mean_ms": float(model.mean()), "model_in_order_p99_ms": float(np.percentile(model, 99)),
               "measured_mean_ms": float(meas.mean()), "measured_p99_ms": float(np.percentile(meas, 99)),
               "baseline_mean_ms": float(base.mean()), "baseline_p99_ms": float(np.percentile(base, 99))}
        rows.append(row)
        print(f"spacing {spacing_ms:4.1f} ms: requested mean {row['requested_mean_ms']:.2f} p99 {row['requested_p99_ms']:.2f}; "
              f"in-order model {row['model_in_order_mean_ms']:.2f} / {row['model_in_order_p99_ms']:.2f}; "
              f"measured {row['measured_mean_ms']:.2f} / {row['measured_p99_ms']:.2f}; "
              f"baseline (no delay) {row['baseline_mean_ms']:.2f} / {row['baseline_p99_ms']:.2f} ms")
    out = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
           "note": "loaded 2-core machine shared by many engineers", "profile": prof.model_dump(),
           "messages": args.messages, "rows": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
