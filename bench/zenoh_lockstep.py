"""Benchmark: the lockstep hybrid loop over zenoh between two site processes, against a raw TCP
round trip measured in the same run.

A lockstep step over the wire is one trial out and one measurement back; the loop sends trial
``k + 1`` before it waits for the measurement of step ``k`` (``rths.sites.loop.hybrid``), so a step
can cost less than a round trip.  The baseline is the cheapest thing Python can do between two
processes: a blocking TCP echo of 64 bytes on 127.0.0.1.  Goal: a step <= 2x the round trip.

The ways of receiving and of configuring zenoh are measured side by side, interleaved, ``--runs``
rounds (``--variants``, any of):

- ``callback``: a zenoh callback into a queue the loop waits on (``RTHS_RECEIVE=callback``): zenoh's
  receiving thread, the callback's interpreter lock, the queue, the loop thread;
- ``recv``: the loop thread blocks in the FIFO handler's ``recv()`` (the sites' way): zenoh's
  receiving thread wakes it directly;
- ``recv-lowlatency``: and zenoh's low-latency unicast transport (``[realtime] zenoh_lowlatency``);
- ``recv-default-runtime``: ``recv`` with zenoh's own runtime sizing instead of one worker for
  its receiving and transmitting runtimes (``[realtime] zenoh_runtime = "default"``).

For each, the context switches of every thread of both site processes per step, in mid-run
(``/proc/PID/task/TID/status``): the wake-ups the path from a measurement to the next trial costs,
thread by thread.

    python bench/zenoh_lockstep.py [--seconds 20] [--rate 4096] [--runs 3] [--variants recv,callback,...]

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

VARIANTS = {
    "callback": ({"RTHS_RECEIVE": "callback"}, ""),
    "recv": ({}, ""),
    "recv-lowlatency": ({}, "zenoh_lowlatency = true\n"),
    "recv-default-runtime": ({}, 'zenoh_runtime = "default"\n'),
}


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


def _switches(pid: int) -> dict[str, int]:
    """Context switches (voluntary + involuntary: the times each thread was put to sleep or off its
    CPU, so about its wake-ups) of every thread of ``pid``, summed by thread name."""
    out: dict[str, int] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            text = Path(f"/proc/{pid}/task/{tid}/status").read_text()
        except OSError:
            continue
        fields = dict(line.split(":\t", 1) for line in text.splitlines() if ":\t" in line)
        name = fields.get("Name", "?").strip().rstrip("0123456789")
        out[name] = out.get(name, 0) + int(fields["voluntary_ctxt_switches"]) + int(fields["nonvoluntary_ctxt_switches"])
    return out


def thread_census(runs_dir: Path, name: str, proc: subprocess.Popen, window: float = 3.0) -> tuple[dict, float]:
    """While ``rths run`` runs: each site process's context switches by thread over ``window``
    seconds in mid-run, and the window's length (the step rate turns them into per-step counts)."""
    sites = None
    while proc.poll() is None and sites is None:
        found = list(runs_dir.glob(f"{name}-*/sites.json"))
        if found:
            try:
                sites = json.loads(found[0].read_text())
            except ValueError:
                pass
        time.sleep(0.2)
    if sites is None:
        return {}, 0.0
    time.sleep(window)   # past the start: proposal, link probes
    try:
        before = {s: _switches(p) for s, p in sites.items() if s in ("numerical", "experimental")}
        t0 = time.monotonic()
        time.sleep(window)
        after = {s: _switches(p) for s, p in sites.items() if s in ("numerical", "experimental")}
    except FileNotFoundError:   # the run ended first
        return {}, 0.0
    dt = time.monotonic() - t0
    return {s: {t: after[s][t] - before[s].get(t, 0) for t in after[s]} for s in after}, dt


def zenoh_lockstep(seconds: float, rate: float, runs_dir: Path, variant: str) -> dict:
    """``rths run --lockstep`` of vRTHS case 1 (pi-lead, the plant emulated inside the
    experimental site, so the wire is zenoh only); time per step at the numerical site, and each
    site's thread wake-ups per step in mid-run."""
    env, realtime = VARIANTS[variant]
    name = f"zenoh-lockstep-{variant}"
    test = runs_dir / f"{name}.toml"
    test.write_text(f'[test]\nname = "{name}"\nmode = "lockstep"\nrate_hz = {rate}\nduration_s = {seconds}\n'
                    '[controller]\nname = "pi-lead"\n[experimental]\nsetup = "emulated"\n'
                    + (f"[realtime]\n{realtime}" if realtime else ""))
    out = runs_dir / f"{name}.json"
    proc = subprocess.Popen([sys.executable, "-m", "rths", "run", str(test), "--runs-dir", str(runs_dir),
                             "--json", str(out), "--quiet"], stdout=subprocess.DEVNULL, env={**os.environ, **env})
    census, window = thread_census(runs_dir, name, proc)
    if proc.wait() != 0:
        raise SystemExit(f"{name} failed (exit {proc.returncode})")
    s = json.loads(out.read_text())
    steps, wall = s["loop"]["steps"], s["loop"]["wall_s"]
    per_step = 1e6 * wall / steps
    wakeups = {site: {t: round(n / (window * 1e6 / per_step), 2) for t, n in th.items() if n}
               for site, th in census.items()} if window else {}
    return {"steps": steps, "wall_s": wall, "us_per_step": per_step, "state": s["state"],
            "link_round_trip_us": s["loop"]["latency_us"], "J2": s["criteria"].get("J2"),
            "switches_per_step": wakeups}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds of the lockstep run")
    ap.add_argument("--rate", type=float, default=4096.0, help="loop rate (Hz)")
    ap.add_argument("--runs", type=int, default=3, help="rounds of every variant, interleaved")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "zenoh_lockstep.json"))
    args = ap.parse_args(argv)
    variants = args.variants.split(",")
    for v in variants:
        if v not in VARIANTS:
            ap.error(f"--variants: unknown {v!r}; choose from {', '.join(VARIANTS)}")
    tcp, rows = [], {v: [] for v in variants}
    with tempfile.TemporaryDirectory(prefix="rths-bench-") as tmp:
        tcp.append(tcp_round_trip())
        for _ in range(args.runs):
            for v in variants:
                rows[v].append(zenoh_lockstep(args.seconds, args.rate, Path(tmp), v))
                tcp.append(tcp_round_trip())
                print(f"{v}: {rows[v][-1]['us_per_step']:.0f} us per step (TCP echo {tcp[-1]['mean_us']:.0f} us)",
                      file=sys.stderr, flush=True)
    rtt = float(np.median([t["mean_us"] for t in tcp]))
    med = {v: float(np.median([r["us_per_step"] for r in rs])) for v, rs in rows.items()}
    best = min(med, key=med.get)
    result = {"machine": platform.node(), "cpus": os.cpu_count(),
              "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "load_average": os.getloadavg(),
              "tcp_round_trips": tcp, "tcp_round_trip_median_us": rtt, "zenoh_lockstep": rows,
              "median_us_per_step": med, "step_over_round_trip": {v: m / rtt for v, m in med.items()},
              "best": best, "goal_step_at_most_2x_round_trip": bool(med.get("recv", med[best]) <= 2 * rtt)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps({k: v for k, v in result.items() if k not in ("tcp_round_trips", "zenoh_lockstep")}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
