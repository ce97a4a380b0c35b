"""Benchmark: the real-time CAN cycle between the master and the emulator in separate processes.

Over ``udp:`` (python-can udp_multicast on an interface-local ff11:: group): SYNC at 1024 Hz for
``--seconds`` (default 60) with the emulator's benchmark plant at 4096 Hz (4 samples per SYNC),
measuring missed SYNC deadlines, SYNC-to-TPDO latency (p50/p99/max: from sending SYNC to the last
TPDO of that cycle), CPU per cycle of master and emulator, and, in the same run, a raw python-can
send/receive round trip to an echo process as the baseline.  Also lockstep throughput (steps/s)
over udp (two processes) and virtual (one process).  Targets (issue 4): < 0.1 % missed cycles,
p99 latency < 300 us.

    python bench/can_cycle.py [--seconds 60] [--rate 1024]

Prints the figures and writes ``bench/results/can_cycle.json``.  Timing figures depend on the
machine's load: run on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np

ECHO_REQ, ECHO_REP, ECHO_STOP = 0x7E0, 0x7E8, 0x7EF


def _echo(url: str) -> int:
    from rths.bus.can import open_bus

    with open_bus(url) as bus:
        ready = can.Message(arbitration_id=ECHO_REP, data=b"ready", is_extended_id=False)
        bus.send(ready)
        while True:
            msg = bus.recv(5.0)
            if msg is None:
                bus.send(ready)
                continue
            if msg.arbitration_id == ECHO_STOP:
                return 0
            if msg.arbitration_id == ECHO_REQ:
                bus.send(can.Message(arbitration_id=ECHO_REP, data=msg.data, is_extended_id=False))


def _proc_cpu(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def raw_round_trip(url: str, n: int = 2000, period: float = 1 / 1024) -> dict:
    """python-can send -> echo process -> receive, paced at ``period``."""
    from rths.bus.can import open_bus

    with open_bus(url) as bus:
        echo = subprocess.Popen([sys.executable, __file__, "--echo", url])
        try:
            msg = bus.recv(30.0)
            while msg is not None and msg.arbitration_id != ECHO_REP:
                msg = bus.recv(30.0)
            rtt = []
            for i in range(n):
                t0 = time.perf_counter()
                bus.send(can.Message(arbitration_id=ECHO_REQ, data=i.to_bytes(4, "little"), is_extended_id=False))
                while True:
                    r = bus.recv(1.0)
                    if r is None or (r.arbitration_id == ECHO_REP and bytes(r.data) == i.to_bytes(4, "little")):
                        break
                rtt.append(time.perf_counter() - t0 if r is not None else np.nan)
                time.sleep(max(0.0, period - (time.perf_counter() - t0)))
            bus.send(can.Message(arbitration_id=ECHO_STOP, data=b"", is_extended_id=False))
            echo.wait(5)
        finally:
            if echo.poll() is None:
                echo.kill()
    rtt = np.array(rtt) * 1e6
    ok = rtt[np.isfinite(rtt)]
    return {"n": n, "lost": int(n - ok.size), "p50_us": float(np.percentile(ok, 50)),
            "p99_us": float(np.percentile(ok, 99)), "max_us": float(ok.max())}


def _sched_fifo(pid: int, priority: int) -> bool:
    """SCHED_FIFO for a process (measured here: with /dev/cpu_dma_latency at 0, p99 ~23 us)."""
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (PermissionError, OSError):
        return False


def _hold_dma_latency():
    """Hold /dev/cpu_dma_latency at 0 while the returned file stays open (None if not allowed)."""
    try:
        fh = open("/dev/cpu_dma_latency", "wb", buffering=0)
        fh.write((0).to_bytes(4, "little"))
        return fh
    except OSError:
        return None


def _pin(pid: int, cpu: int) -> bool:
    """Pin a process to one CPU (master and emulator then never compete for a core)."""
    try:
        os.sched_setaffinity(pid, {cpu})
        return True
    except (OSError, ValueError):
        return False


def realtime(url: str, seconds: float, rate: float, fifo: int = 0, pin: bool = False,
             master_spin: float | None = None, emulator_spin: float = 400e-6, poll: bool = True) -> dict:
    """The real-time CAN cycle through the hybrid loop: a 1 Hz, 1 mm sine of set-points at ``rate``,
    paced by its Periodic clock, the emulator in its own process."""
    from rths.controllers.basic import NoCompensation
    from rths.sites.lab.can_setup import open_can_setup
    from rths.sites.loop.hybrid import Periodic, run_hybrid
    from rths.sites.loop.local import LocalSite
    from rths.structures.substructure import PrescribedTrajectory

    cycles = int(round(seconds * rate))
    period = 1.0 / rate
    config = {"samples_per_sync": int(round(4096 / rate)), "sample_rate": 4096.0}
    target = PrescribedTrajectory(1e-3 * np.sin(2 * np.pi * 1.0 * np.arange(cycles) * period), period)
    with open_can_setup(url, config=config, spin=emulator_spin) as setup:
        setup.poll_tpdos = poll
        pid = setup.emulator_process.pid
        fifo_ok = bool(fifo) and _sched_fifo(pid, fifo) and _sched_fifo(0, fifo)
        pinned = pin and (os.cpu_count() or 1) >= 2 and _pin(0, 0) and _pin(pid, 1)
        dma = _hold_dma_latency() if fifo else None
        cpu0, master0 = _proc_cpu(pid), time.process_time()
        try:
            run = run_hybrid(target, LocalSite(NoCompensation(period), setup), Periodic(period, spin=master_spin))
        finally:
            if fifo_ok:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            if dma is not None:
                dma.close()
        master_cpu = (time.process_time() - master0) / cycles
        emulator_cpu = (_proc_cpu(pid) - cpu0) / cycles
    out = run.timing.summary()
    out["master_spin_us"] = None if master_spin is None else master_spin * 1e6
    out["emulator_spin_us"] = emulator_spin * 1e6
    out["master_polls_for_tpdos"] = poll
    out["sched_fifo"] = fifo_ok
    out["pinned"] = bool(pinned)
    out["cpu_dma_latency_held"] = dma is not None
    out["emulator_cpu_per_cycle_us"] = emulator_cpu * 1e6
    out["master_cpu_per_cycle_us"] = master_cpu * 1e6
    return out


def lockstep(url: str, steps: int) -> float:
    from rths.sites.lab.can_setup import open_can_setup

    with open_can_setup(url) as setup:
        u = 1e-3 * np.sin(2 * np.pi * np.arange(steps) / 4096)
        t0 = time.perf_counter()
        for v in u:
            setup.step(v)
        return steps / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="real-time run length (s)")
    ap.add_argument("--rate", type=float, default=1024.0, help="SYNC rate (Hz)")
    ap.add_argument("--lockstep-steps", type=int, default=4096)
    ap.add_argument("--sched-fifo", type=int, default=0, metavar="PRIO",
                    help="run master and emulator SCHED_FIFO at PRIO and hold /dev/cpu_dma_latency at 0 "
                         "(needs privileges; for a quiet dedicated machine)")
    ap.add_argument("--master-spin-us", type=float, default=None, metavar="US",
                    help="the master sleeps until US before each tick, then spins (default: never sleeps)")
    ap.add_argument("--emulator-spin-us", type=float, default=400.0, metavar="US",
                    help="the emulator polls from US before each expected SYNC (0: blocks; inf: always polls)")
    ap.add_argument("--block", action="store_true", help="the master blocks on the bus for the TPDOs instead of polling")
    ap.add_argument("--skip-baseline", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--pin", action="store_true", help="pin the master to CPU 0 and the emulator to CPU 1")
    ap.add_argument("--echo", metavar="URL", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "can_cycle.json"))
    args = ap.parse_args(argv)
    if args.echo:
        return _echo(args.echo)
    url = f"udp:ff11::{random.randrange(0x100, 0xFFFF):x}@{random.randrange(40000, 60000)}"
    results = {"bus": url, "machine": platform.node(), "cpus": os.cpu_count(),
               "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "seconds": args.seconds}
    if not args.skip_baseline:
        results["raw_round_trip_before"] = raw_round_trip(url)
    results["realtime"] = realtime(url, args.seconds, args.rate, args.sched_fifo, args.pin,
                                   None if args.master_spin_us is None else args.master_spin_us * 1e-6,
                                   args.emulator_spin_us * 1e-6, not args.block)
    if args.skip_baseline:
        print(json.dumps(results["realtime"], indent=2))
        return 0
    results["raw_round_trip_after"] = raw_round_trip(url)
    results["lockstep_steps_per_s"] = {
        "udp_two_processes": lockstep(url, args.lockstep_steps),
        "virtual_one_process": lockstep("virtual:bench", args.lockstep_steps),
    }
    rt = results["realtime"]
    results["targets"] = {"missed_percent_below_0.1": bool(rt["missed_percent"] < 0.1),
                          "p99_latency_below_300us": bool(rt["latency_us"]["p99"] < 300.0)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
