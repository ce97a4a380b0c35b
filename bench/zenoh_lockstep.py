"""Benchmark: the lockstep hybrid loop over zenoh between two site processes, against a raw TCP
round trip measured in the same run.

A lockstep step over the wire is one trial out and one measurement back; the loop sends trial
``k + 1`` before it waits for the measurement of step ``k`` (``rths.sites.loop.hybrid``), so a step
can cost less than a round trip.  The baseline is the cheapest thing Python can do between two
processes: a blocking TCP echo of 64 bytes on 127.0.0.1.  Goal: a step <= 2x the round trip.

    python bench/zenoh_lockstep.py [--seconds 20] [--rate 4096]

Prints the figures and writes ``bench/results/zenoh_lockstep.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

_ECHO = """
import socket, sys
s = socket.socket(); s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
s.bind(("127.0.0.1", 0)); s.listen(1); print(s.getsockname()[1], flush=True)
c, _ = s.accept(); c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
while True:
    d = c.recv(64)
    if not d:
        break
    c.sendall(d)
"""


def tcp_round_trip(count: int = 20000) -> dict:
    """Blocking 64-byte TCP echo to another process on 127.0.0.1 (us)."""
    proc = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port = int(proc.stdout.readline())
        s = socket.create_connection(("127.0.0.1", port))
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        msg = b"x" * 64
        rtt = np.empty(count)
        for i in range(count):
            t0 = time.perf_counter()
            s.sendall(msg)
            got = 0
            while got < 64:
                got += len(s.recv(64 - got))
            rtt[i] = time.perf_counter() - t0
        s.close()
    finally:
        proc.kill()
        proc.wait()
    us = rtt * 1e6
    return {"count": count, "mean_us": float(us.mean()), "p50_us": float(np.percentile(us, 50)),
            "p99_us": float(np.percentile(us, 99))}


def zenoh_lockstep(seconds: float, rate: float, runs_dir: Path) -> dict:
    """``rths run --lockstep`` of vRTHS case 1 (pi-lead, the plant emulated inside the
    experimental site, so the wire is zenoh only); time per step at the numerical site."""
    test = runs_dir / "zenoh_lockstep.toml"
    test.write_text(f'[test]\nname = "zenoh-lockstep"\nmode = "lockstep"\nrate_hz = {rate}\nduration_s = {seconds}\n'
                    '[controller]\nname = "pi-lead"\n[experimental]\nsetup = "emulated"\n')
    out = runs_dir / "summary.json"
    subprocess.run([sys.executable, "-m", "rths", "run", str(test), "--runs-dir", str(runs_dir),
                    "--json", str(out), "--quiet"], check=True, stdout=subprocess.DEVNULL)
    s = json.loads(out.read_text())
    steps, wall = s["loop"]["steps"], s["loop"]["wall_s"]
    return {"steps": steps, "wall_s": wall, "us_per_step": 1e6 * wall / steps, "state": s["state"],
            "link_round_trip_us": s["loop"]["latency_us"], "J2": s["criteria"].get("J2")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds of the lockstep run")
    ap.add_argument("--rate", type=float, default=4096.0, help="loop rate (Hz)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "zenoh_lockstep.json"))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rths-bench-") as tmp:
        before = tcp_round_trip()
        lock = zenoh_lockstep(args.seconds, args.rate, Path(tmp))
        after = tcp_round_trip()
    rtt = 0.5 * (before["mean_us"] + after["mean_us"])
    result = {"machine": platform.node(), "cpus": os.cpu_count(),
              "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
              "load_average": os.getloadavg(), "tcp_round_trip_before": before, "tcp_round_trip_after": after,
              "zenoh_lockstep": lock, "step_over_round_trip": lock["us_per_step"] / rtt,
              "goal_step_at_most_2x_round_trip": bool(lock["us_per_step"] <= 2 * rtt)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
