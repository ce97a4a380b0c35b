"""Benchmark: a real-time distributed test, all three processes, against what the VM allows.

``rths run`` of vRTHS case 1 at 1024 Hz for ``--seconds`` (El Centro x0.4, model-based-fffb, the
emulator behind udp: CAN): the experimental site holds the clock and spins, the emulator polls
around each SYNC, the numerical site blocks on the measurements.  Measured in the same run:

- the floor (``bench/vm_wakeup.py``): a cycle needs two blocked processes to wake within about a
  millisecond (the numerical site on the measurement, the emulator before its SYNC), so the share
  of sleeps that wake more than 1 ms late, plus the cycles a spinning process loses to stalls, is
  the share of cycles no loop on this machine can make;
- the same test in lockstep, for the criteria.

Goals: missed cycles within 2x that floor, tick lateness p99 < 200 us, J2 within 0.5 points of
the lockstep run.

    python bench/realtime_sites.py [--seconds 60]

Prints the figures and writes ``bench/results/realtime_sites.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent


def _vm_wakeup():
    spec = importlib.util.spec_from_file_location("vm_wakeup", HERE / "vm_wakeup.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run_test(runs: Path, name: str, mode: str, seconds: float) -> dict:
    test = runs / f"{name}.toml"
    test.write_text(f'[test]\nname = "{name}"\nmode = "{mode}"\nrate_hz = 1024\nduration_s = {seconds}\n'
                    '[controller]\nname = "model-based-fffb"\n[identification]\nduration_s = 20\n'
                    '[experimental]\nsetup = "can"\nbus = "udp:"\n')
    out = runs / f"{name}.json"
    subprocess.run([sys.executable, "-m", "rths", "run", str(test), "--runs-dir", str(runs), "--json", str(out),
                    "--quiet"], stdout=subprocess.DEVNULL, check=False)
    return json.loads(out.read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--floor-seconds", type=float, default=20.0)
    ap.add_argument("--out", default=str(HERE / "results" / "realtime_sites.json"))
    args = ap.parse_args(argv)
    vm = _vm_wakeup()
    sleep = vm.sleep_overshoot(args.floor_seconds)
    spin = vm.spin_gaps(args.floor_seconds)
    cycles = args.floor_seconds * 1024
    floor = sleep["percent_later_than_1ms"] + 100.0 * spin["cycles_of_1024Hz_hit"] / cycles
    with tempfile.TemporaryDirectory(prefix="rths-bench-") as tmp:
        rt = run_test(Path(tmp), "rt-sites", "realtime", args.seconds)
        lock = run_test(Path(tmp), "lock-sites", "lockstep", args.seconds)
    loop = rt["loop"]
    steps = max(loop.get("steps", 0), 1)
    missed_pct = 100.0 * loop.get("missed_cycles", 0) / steps
    p99 = (loop.get("tick_lateness_us") or {}).get("p99")
    dj2 = None
    if rt["criteria"].get("J2") is not None and lock["criteria"].get("J2") is not None:
        dj2 = rt["criteria"]["J2"] - lock["criteria"]["J2"]
    result = {
        "machine": platform.node(), "cpus": os.cpu_count(), "load_average": os.getloadavg(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "seconds": args.seconds,
        "floor": {"sleep_overshoot": sleep, "one_spinner": spin, "missed_percent": floor},
        "realtime": {"state": rt["state"], "reason": rt["reason"], "loop": loop, "criteria": rt["criteria"],
                     "missed_percent": missed_pct},
        "lockstep": {"state": lock["state"], "criteria": lock["criteria"]},
        "J2_realtime_minus_lockstep": dj2,
        "goals": {"missed_within_2x_floor": bool(missed_pct <= 2 * floor),
                  "tick_lateness_p99_below_200us": bool(p99 is not None and p99 < 200.0),
                  "J2_within_0.5_points": bool(dj2 is not None and abs(dj2) <= 0.5)},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2, default=str))
    print(json.dumps(result, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
