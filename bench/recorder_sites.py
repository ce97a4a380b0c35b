"""Benchmark: the recorder's design in a real distributed test, writer process against writer thread.

``bench/recorder_cost.py`` measures one loop process with and without a recorder.  This runs the
whole thing: ``rths run`` of vRTHS case 1 at 1024 Hz in real time (``model-based-fffb``, the
emulator behind ``udp:`` CAN, three processes over zenoh on 127.0.0.1, every site recording), for
``--seconds`` of El Centro x0.4, alternating the sites' recorder between
:class:`rths.sites.recording.recorder.ProcessRecorder` (the default) and the in-process
:class:`rths.sites.recording.recorder.Recorder` (``RTHS_RECORDER=thread``), ``--rounds`` times each.

For each run: the lab's predicted (extrapolated) steps, missed cycles, tick lateness p99, the
link latency, J2 and each site's recorder drops.

    python bench/recorder_sites.py [--seconds 40] [--rounds 2]

Prints the figures and writes ``bench/results/recorder_sites.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
DESIGNS = ("process", "thread")


def run_once(tmp: Path, design: str, seconds: float, i: int) -> dict:
    test = tmp / "recorder_sites.toml"
    test.write_text(f'[test]\nname = "recorder-sites"\nmode = "realtime"\nrate_hz = 1024\nduration_s = {seconds:g}\n'
                    '[controller]\nname = "model-based-fffb"\n[identification]\nduration_s = 20\n'
                    '[experimental]\nsetup = "can"\nbus = "udp:"\n')
    out = tmp / f"run{i}.json"
    subprocess.run([sys.executable, "-m", "rths", "run", str(test), "--runs-dir", str(tmp), "--json", str(out),
                    "--quiet"], env=dict(os.environ, RTHS_RECORDER=design), stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, check=False)
    s = json.loads(out.read_text())
    loop, steps = s["loop"], s["loop"].get("steps") or 0
    return {"design": design, "state": s["state"], "steps": steps,
            "predicted_percent": 100.0 * (loop.get("predicted_steps") or 0) / max(1, steps),
            "missed_percent": 100.0 * (loop.get("missed_cycles") or 0) / max(1, steps),
            "tick_lateness_p99_us": (loop.get("tick_lateness_us") or {}).get("p99"),
            "link_latency_p50_us": (loop.get("latency_us") or {}).get("p50"),
            "J2": (s.get("criteria") or {}).get("J2"),
            "recorder_dropped": {k: (v.get("recording") or {}).get("dropped") for k, v in s["sites"].items()
                                 if v.get("recording")}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default=str(HERE / "results" / "recorder_sites.json"))
    args = ap.parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory(prefix="rths-recorder-sites-") as tmp:
        for r in range(args.rounds):
            for design in DESIGNS:   # interleaved: the machine's load falls on both alike
                print(f"  round {r + 1}/{args.rounds}: {design} recorder, {args.seconds:g} s at 1024 Hz",
                      file=sys.stderr, flush=True)
                runs.append(run_once(Path(tmp), design, args.seconds, len(runs)))
                print("   ", runs[-1], file=sys.stderr, flush=True)
    means = {d: {key: float(np.mean([r[key] for r in runs if r["design"] == d and r[key] is not None]))
                 for key in ("predicted_percent", "missed_percent", "tick_lateness_p99_us", "J2")}
             for d in DESIGNS}
    out = {"date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "cpus": os.cpu_count(),
           "load_avg_at_end": os.getloadavg(), "seconds": args.seconds, "rounds": args.rounds,
           "runs": runs, "mean": means,
           "all_completed": all(r["state"] == "completed" for r in runs),
           "drops": sum(sum(v or 0 for v in r["recorder_dropped"].values()) for r in runs)}
    print(f"\n{'recorder':<9} {'predicted %':>11} {'missed %':>9} {'tick p99 us':>11} {'J2 %':>6}")
    for d, m in means.items():
        print(f"{d:<9} {m['predicted_percent']:11.1f} {m['missed_percent']:9.1f} {m['tick_lateness_p99_us']:11.0f} "
              f"{m['J2']:6.2f}")
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
