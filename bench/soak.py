"""Soak: one long real-time distributed test with faults injected at random bounded times.

``rths run`` of vRTHS case 1 (``model-based-fffb``, the emulator behind ``udp:`` CAN, three
processes over zenoh on 127.0.0.1, the lab's clock at 1024 Hz) for ``--minutes``, the ground motion
the built-in El Centro x0.4 repeated with 5 s of rest between repetitions.  The fault a test
rides through (``spike:link``: the link stalls beyond a step, ``--spike-ms`` long; every other
scenario of ``bench/fault_matrix.py`` ends the test, as it must) is injected at seeded random
times at least ``--spacing`` s apart.  The stall must stay below what the partition survives:
its critical round-trip delay is about 14 ms, and a 50 ms stall (``rths run``'s default spike)
voided the 30-minute attempt of an earlier stop at its second spike; 20 ms stalls the lab's
targets past their extrapolation (10 ms), so that each one is seen, and is ridden through.
``--setup emulated`` runs the plant in the experimental site's process instead of the CAN
emulator.  Measured in the same run:

- the resident memory (RSS) of every site process every 2 s, and its growth from the first to the
  last tenth of the run (goal: flat, under 10 %);
- that every step ran is in both sites' MCAP files when read back (goal: no data lost);
- that every fault was seen: injected without error, and the lab's late-data monitor going past
  extrapolation (to holding) within a second of it, in test time (``lab_held_after_ms``).

    python bench/soak.py [--minutes 30] [--seed 0] [--spacing 60] [--spike-ms 20] [--setup can|emulated]

Prints the figures and writes ``bench/results/soak.json`` and ``soak_rss.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
# the faults a test rides through (bench/fault_matrix.py: every other scenario ends the test, as
# it must): a stall of the link beyond the step, bridged by the lab's extrapolation
FAULTS = ("spike:link",)


def long_record(minutes: float, path: Path) -> float:
    """The built-in El Centro x1 repeated with 5 s of rest to ``minutes``; returns its length (s)."""
    from rths.structures.ground_motion import elcentro

    gm = elcentro()
    dt = float(gm.dt)
    one = np.concatenate([np.asarray(gm.accel, dtype=float), np.zeros(int(round(5.0 / dt)))])
    reps = int(np.ceil(minutes * 60.0 / (one.size * dt)))
    a = np.tile(one, reps)[: int(round(minutes * 60.0 / dt))]
    t = np.arange(a.size) * dt
    np.savetxt(path, np.column_stack([t, a]), delimiter=",", header="time_s,accel_m_per_s2", comments="")
    return float(a.size * dt)


def schedule(minutes: float, spacing: float, seed: int, faults=FAULTS, spike_ms: float | None = None) -> list[str]:
    """Seeded fault times, at least ``spacing`` apart, none in the first or last minute
    (``spike_ms``: the length of each link spike)."""
    if not faults:
        return []
    rng = np.random.default_rng(seed)
    out, t, end = [], 60.0, minutes * 60.0 - 60.0
    while True:
        t += spacing * (1.0 + rng.random())
        if t >= end:
            return out
        fault = faults[len(out) % len(faults)]
        out.append(f"{fault}@{t:.1f}" + (f"/{spike_ms:g}ms" if spike_ms and fault == "spike:link" else ""))


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (a site's recorder process)."""
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _role(pid: int) -> str:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return "child"
    return "recorder" if b"rths.sites.recording.recorder" in cmd else "emulator" if b"emulator" in cmd else "child"


def watch_memory(runs_dir: Path, stop: threading.Event, samples: dict) -> None:
    """Every 2 s: the RSS of each site process (pids from the run directory's sites.json) and of
    the sites' recorder processes (their children)."""
    t0, pids = time.monotonic(), None
    while not stop.wait(2.0):
        if pids is None:
            found = list(runs_dir.glob("*/sites.json"))
            if not found:
                continue
            pids = json.loads(found[0].read_text())
        for site, pid in pids.items():
            procs = [(site, int(pid))] + [(f"{site}-{_role(c)}", c) for c in children(int(pid))]
            for name, p in procs:
                kb = rss_kb(p)
                if kb is not None:
                    samples.setdefault(name, []).append((time.monotonic() - t0, kb))


def fault_detections(exp_events: list, injections: list) -> list:
    """For each injected link spike: how long after it (ms) the lab's late-data monitor went
    beyond extrapolation, to holding; None if not within a second.

    Both times are this host's wall clock: the injection's (``rths run``'s summary) and the log
    time of the lab's late-data event in its MCAP file.  (The lab's step count is no clock: the
    ticks its clock skipped are not steps.)
    """
    import ast

    holds = []
    for e in exp_events:
        msg = e.get("message", "")
        if e.get("name") == "late-data" and msg.startswith("late data: "):
            if ast.literal_eval(msg[len("late data: "):]).get("to") in ("holding", "aborted"):
                ts = e.get("timestamp") or {}
                holds.append(ts.get("sec", 0) + 1e-9 * ts.get("nsec", 0))
    out = []
    for inj in injections:
        t = inj.get("injected_unix")
        after = [h - t for h in holds if t is not None and 0.0 <= h - t <= 1.0]
        out.append(round(min(after) * 1e3, 1) if after else None)
    return out


def growth(series: list[tuple[float, int]]) -> float | None:
    """RSS growth (%) from the median of the first tenth of the run to that of the last tenth."""
    if len(series) < 20:
        return None
    kb = np.array([v for _, v in series], dtype=float)
    n = max(2, kb.size // 10)
    return float(100.0 * (np.median(kb[-n:]) / np.median(kb[n:2 * n]) - 1.0))


def plot(samples: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for site, series in samples.items():
        t, kb = zip(*series)
        ax.plot(np.array(t) / 60.0, np.array(kb) / 1024.0, label=site)
    ax.set_xlabel("time (min)")
    ax.set_ylabel("RSS (MiB)")
    ax.set_title("soak: resident memory of every site process")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--spacing", type=float, default=60.0, help="minimum seconds between faults")
    ap.add_argument("--faults", default=",".join(FAULTS),
                    help="comma-separated scenarios to inject ('' for none: memory and data only)")
    ap.add_argument("--spike-ms", type=float, default=20.0, help="how long each spike:link stalls the link (ms)")
    ap.add_argument("--setup", choices=("can", "emulated"), default="can",
                    help="the CAN emulator's process behind udp: (default), or the plant in the lab's process")
    ap.add_argument("--policy", choices=("realtime", "predicted"), default="realtime",
                    help="predicted: the lab runs behind a jitter buffer and never waits on the relay "
                         "(the Smith predictor bridges it at the numerical site)")
    ap.add_argument("--rate", type=float, default=None,
                    help="the numerical site's step rate (Hz; default the test's own: chosen for the structure)")
    ap.add_argument("--actuator-rate", type=float, default=None,
                    help="the lab's loop rate (Hz), a multiple of --rate (default 1024)")
    ap.add_argument("--rt", choices=("auto", "fifo", "off"), default="auto", help="the sites' real-time scheduling")
    ap.add_argument("--out", default=str(HERE / "results" / "soak.json"))
    ap.add_argument("--keep", metavar="DIR", help="copy the run directory (recordings, logs) here")
    args = ap.parse_args(argv)
    from rths.analysis.recording import read_recording

    with tempfile.TemporaryDirectory(prefix="rths-soak-") as tmp:
        tmp = Path(tmp)
        seconds = long_record(args.minutes, tmp / "soak.csv")
        test = tmp / "soak.toml"
        rate = f"rate_hz = {args.rate:g}\n" if args.rate else ""
        actuator = f"actuator_rate_hz = {args.actuator_rate:g}\n" if args.actuator_rate else ""
        test.write_text(f'[test]\nname = "soak"\nmode = "realtime"\n{rate}'
                        f'[record]\nname = "{tmp / "soak.csv"}"\nscale = 0.4\n'
                        '[controller]\nname = "model-based-fffb"\n[identification]\nduration_s = 20\n'
                        f'[experimental]\nsetup = "{args.setup}"\n' + ('bus = "udp:"\n' if args.setup == "can" else "")
                        + actuator)
        faults = schedule(args.minutes, args.spacing, args.seed, [f for f in args.faults.split(",") if f], args.spike_ms)
        runs = tmp / "runs"
        runs.mkdir()
        stop, samples = threading.Event(), {}
        watcher = threading.Thread(target=watch_memory, args=(runs, stop, samples), daemon=True)
        watcher.start()
        cmd = [sys.executable, "-m", "rths", "run", str(test), "--runs-dir", str(runs),
               "--json", str(tmp / "summary.json"), "--quiet", "--rt", args.rt]
        for f in faults:
            cmd += ["--inject", f]
        if args.policy != "realtime":
            cmd += ["--policy", args.policy, "--wan-delay-ms", "0"]
        print(f"soak: {args.minutes:g} min of real time, {len(faults)} faults: {', '.join(faults)}",
              file=sys.stderr, flush=True)
        t0 = time.monotonic()
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        wall = time.monotonic() - t0
        stop.set()
        watcher.join()
        summary = json.loads((tmp / "summary.json").read_text())
        rec = read_recording(Path(summary["run_dir"]))
        steps = summary["loop"]["steps"]
        kept = {site: int(r.streams["daq"]["k"].size) for site, r in rec.sites.items()}
        injections = summary.get("injections") or ([summary["inject"]] if "inject" in summary else [])
        out = {
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "cpus": os.cpu_count(),
            "minutes": args.minutes, "record_s": seconds, "wall_s": wall, "exit_code": proc.returncode,
            "state": summary["state"], "reason": summary["reason"], "steps": steps,
            "steps_in_mcap": kept, "no_data_lost": all(v == steps for v in kept.values()),
            "faults": [{k: i.get(k) for k in ("scenario", "injected_at_s", "injected_unix", "test_time_s", "detail", "error",
                                                   "detected_by")}
                       for i in injections],
            "faults_injected_without_error": None if not injections else all(
                i.get("error") is None and i.get("injected_at_s") is not None for i in injections),
            "rates": summary.get("rates"), "setup": args.setup, "spike_ms": args.spike_ms, "seed": args.seed,
            "policy": summary["loop"].get("policy"), "timing": summary.get("timing"),
            "tracking": summary.get("tracking"), "realtime": summary.get("realtime"),
            "slowdown": summary["loop"].get("slowdown"),
            "can": summary.get("can"), "late_data": summary["loop"].get("late_data"),
            "missed_cycles": summary["loop"].get("missed_cycles"), "criteria": summary["criteria"],
            "rss_growth_percent": {s: growth(v) for s, v in samples.items()},
            "rss_mib_max": {s: max(kb for _, kb in v) / 1024.0 for s, v in samples.items()},
        }
        detected = fault_detections(rec.sites["experimental"].events if "experimental" in rec.sites else [],
                                    injections)
        for row, ms in zip(out["faults"], detected):
            row["lab_held_after_ms"] = ms   # the late-data monitor went past extrapolation
        out["every_fault_seen"] = (bool(out["faults_injected_without_error"]) and all(ms is not None for ms in detected)
                                   ) if injections else None
        out["memory_flat"] = all(g is not None and g < 10.0 for g in out["rss_growth_percent"].values())
        plot(samples, Path(args.out).with_name("soak_rss.png"))
        out["events"] = summary.get("events")
        if args.keep:
            import shutil

            shutil.copytree(summary["run_dir"], Path(args.keep) / Path(summary["run_dir"]).name, dirs_exist_ok=True)
    print(json.dumps(out, indent=2, default=str))
    Path(args.out).write_text(json.dumps(out, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
