"""Benchmark: what routing zenoh's log into the site's log costs a secured link.

Two processes, each a site of a test with the test's mutual TLS and access control: the
experimental site listens and echoes; the numerical site sends 64-byte messages at a fixed rate
and times each round trip (it waits on a queue its subscriber's callback fills, as a blocking
site does).  Three configurations, each in fresh processes (zenoh's log can be set once per
process), interleaved run by run:

- ``off``: no log subscriber (zenoh's default in the Python bindings);
- ``default``: :data:`rths.bus.zenoh_log.DEFAULT_FILTER` through :class:`~rths.bus.zenoh_log.ZenohLog`
  (warnings, refused handshakes): what every site runs;
- ``audit``: :data:`~rths.bus.zenoh_log.AUDIT_FILTER` (every access-control decision, one line
  per message, to count denied messages).

Figures: round trip p50 / p99 / max, and the CPU time both processes used per second of
messages (the echo's from its ready line to the end, the sender's over its loop).

    python bench/zenoh_log.py [--seconds 10] [--rate 1000] [--runs 3]

Prints the figures and writes ``bench/results/zenoh_log.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TEST = "bench-log"
CONFIGS = ("off", "default", "audit")

_SITE = """
import json, os, sys, time
import numpy as np
import zenoh
from rths.bus.security import security_config
from rths.bus.zenoh import open_session

role, config, certs, endpoint, seconds, rate = sys.argv[1:7]
if config != "off":
    from rths.bus.zenoh_log import AUDIT_FILTER, DEFAULT_FILTER, ZenohLog
    bridge = ZenohLog.install(AUDIT_FILTER if config == "audit" else DEFAULT_FILTER)
extra = security_config(os.path.join(certs, role), "%s")
if role == "experimental":
    s = open_session([endpoint], [], peers=0, extra=extra)
    pub = s.declare_publisher("rths/%s/experimental/daq")
    sub = s.declare_subscriber("rths/%s/numerical/trial", lambda sample: pub.put(sample.payload.to_bytes()))
    print("ready", flush=True)
    cpu0 = time.process_time()
    sys.stdin.readline()
    print(time.process_time() - cpu0, flush=True)
    s.close()
    sys.exit()
s = open_session([], [endpoint], timeout=10, extra=extra)
import queue
inbox = queue.SimpleQueue()
sub = s.declare_subscriber("rths/%s/experimental/daq", lambda sample: inbox.put(sample.payload.to_bytes()))
pub = s.declare_publisher("rths/%s/numerical/trial")
while not pub.matching_status.matching:
    time.sleep(0.01)
time.sleep(0.5)
n = int(float(seconds) * float(rate))
period = 1.0 / float(rate)
rtt = np.empty(n)
cpu0, t_start = time.process_time(), time.perf_counter()
next_t = t_start
for i in range(n):
    next_t += period
    t0 = time.perf_counter()
    pub.put(b"x" * 64)
    inbox.get(timeout=5.0)
    rtt[i] = time.perf_counter() - t0
    delay = next_t - time.perf_counter()
    if delay > 0:
        time.sleep(delay)
wall = time.perf_counter() - t_start
us = rtt * 1e6
print(json.dumps({"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
                  "max_us": float(us.max()), "cpu_s_per_s": (time.process_time() - cpu0) / wall, "wall_s": wall,
                  "zenoh_lines": bridge.lines if config != "off" else 0}), flush=True)
s.close()
""" % ((TEST,) * 5)


def one_run(config: str, certs: Path, seconds: float, rate: float) -> dict:
    """Both sites with ``config``; the round trips the numerical site measured and both sites' CPU."""
    from rths.bus.zenoh import free_port

    endpoint = f"tls/127.0.0.1:{free_port()}"
    echo = subprocess.Popen([sys.executable, "-c", _SITE, "experimental", config, str(certs), endpoint, "0", "0"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert echo.stdout.readline().strip() == "ready"
        ping = subprocess.run([sys.executable, "-c", _SITE, "numerical", config, str(certs), endpoint,
                               str(seconds), str(rate)], capture_output=True, text=True, check=True)
        result = json.loads(ping.stdout.strip().splitlines()[-1])
        echo.stdin.write("done\n")
        echo.stdin.flush()
        echo_cpu = float(echo.stdout.readline())
    finally:
        echo.stdin.close()
        echo.wait(10)
    result["cpu_both_s_per_s"] = result["cpu_s_per_s"] + echo_cpu / result["wall_s"]
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds of messages per run")
    ap.add_argument("--rate", type=float, default=1000.0, help="messages per second")
    ap.add_argument("--runs", type=int, default=3, help="runs of each configuration (interleaved)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "zenoh_log.json"))
    args = ap.parse_args(argv)
    from rths.bus.security import certs_main

    runs: dict[str, list[dict]] = {c: [] for c in CONFIGS}
    with tempfile.TemporaryDirectory(prefix="rths-bench-") as tmp:
        certs_main(Path(tmp) / "certs", TEST, ["numerical", "experimental"])
        for i in range(args.runs):
            for config in CONFIGS:
                r = one_run(config, Path(tmp) / "certs", args.seconds, args.rate)
                runs[config].append(r)
                print(f"run {i + 1}/{args.runs} {config:8s} round trip p50 {r['p50_us']:.0f} us p99 {r['p99_us']:.0f} "
                      f"us max {r['max_us']:.0f} us, CPU {r['cpu_both_s_per_s']:.3f} s/s, zenoh lines "
                      f"{r['zenoh_lines']}", file=sys.stderr, flush=True)
    table = {c: {k: float(np.median([r[k] for r in rs])) for k in ("p50_us", "p99_us", "max_us", "cpu_both_s_per_s")}
             for c, rs in runs.items()}
    result = {"machine": platform.node(), "cpus": os.cpu_count(),
              "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "load_average": os.getloadavg(),
              "seconds": args.seconds, "rate_hz": args.rate, "runs": runs, "median": table}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps(table, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
