"""Benchmark: real-time distributed tests through the three processes, against what one process gets.

``rths run`` of the default test (vRTHS case 1, El Centro x0.4, ``model-based-fffb``, the emulator
behind ``udp:`` CAN, the numerical site, the experimental site and the emulator as processes over
zenoh on 127.0.0.1) for ``--seconds`` in several configurations, every configuration interleaved
with the others, ``--runs`` of each, and each with and without one competing CPU-bound process
per core (as cyclictest is run under load).  The actuator is identified once and the model
reused by every run (``controller.model``).  Measured in the same invocation:

- the *floor*: one process at the same scheduling, sleeping to a 1024 Hz tick (the lab's clock
  without the lab) for ``--floor-seconds``: the share of its ticks later than a quarter period, with
  and without the load;
- the same test in lockstep (the criteria a real-time run is compared with), single- and
  multi-rate.

Configurations (``--configs``, any of): ``multirate`` (the default: numerical site 256 Hz, lab
1024 Hz, SCHED_FIFO where allowed), ``single`` (both at 1024 Hz, SCHED_FIFO), ``multirate-normal``
and ``single-normal`` (the same at normal priority: ``--rt off``).  ``--spin`` sweeps the lab's
and emulator's spin (us) instead: ``multirate`` at each value, under each policy.  ``--cases
1,2,3,4`` runs the four benchmark cases (multi-rate and single-rate real time, and lockstep) once
each instead, for their criteria.  ``--whole N`` and ``--predicted N`` run ``rths run`` as a user
types it (identification included, the whole record), the default test and the ``predicted``
policy over an emulated 40 +/- 4 ms WAN, and count the runs that complete.

Goals (the issue's): missed cycles within 2x the floor and under 0.5 %; late (extrapolated)
targets under 0.2 %; tick lateness p99 under 200 us; under load, the same within 2x of the
unloaded run; J2_true within 0.1 points of lockstep.

    python bench/realtime_sites.py [--seconds 30] [--runs 5] [--configs multirate,single,...]
        [--load both|none|load] [--spin 0,100,400] [--cases 1,2,3,4] [--whole 5] [--predicted 5]

Prints the figures and writes ``bench/results/realtime_sites.json`` (``--out``).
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

HERE = Path(__file__).resolve().parent

CONFIGS = {
    "multirate": {"rt": "auto", "rates": {}},
    "single": {"rt": "auto", "rates": {"rate_hz": 1024}},
    "multirate-normal": {"rt": "off", "rates": {}},
    "single-normal": {"rt": "off", "rates": {"rate_hz": 1024}},
}

_HOG = "while True:\n    pass\n"

_FLOOR = """
import json, os, sys, time, gc
from rths.sites.loop.hybrid import Periodic
from rths.sites.loop.scheduling import LoopScheduling, SchedulingPlan, cpu_plan
mode, seconds, spin = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
period = 1 / 1024
n = int(seconds / period)
with LoopScheduling("experimental", SchedulingPlan(mode=mode, priority=80, cpus=cpu_plan("experimental"))) as g:
    clock = Periodic(period, spin=spin)
    clock.start()
    late = [clock.wait(k) for k in range(n)]
    clock.stop()
late = [x * 1e6 for x in late]
missed = sum(1 for x in late if x > period * 1e6 / 4) + clock.skipped
late.sort()
print(json.dumps({"policy": g.policy, "ticks": n, "missed_percent": 100.0 * missed / (n + clock.skipped),
                  "lateness_p99_us": late[int(0.99 * len(late))], "lateness_max_us": late[-1]}))
"""


class Load:
    """One CPU-bound process per core (normal priority), for as long as the ``with`` lasts."""

    def __init__(self, on: bool) -> None:
        self.on = on
        self.procs: list[subprocess.Popen] = []

    def __enter__(self):
        if self.on:
            self.procs = [subprocess.Popen([sys.executable, "-c", _HOG]) for _ in range(os.cpu_count() or 1)]
            time.sleep(0.5)
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.kill()
            p.wait()


def floor(mode: str, seconds: float, spin_us: float) -> dict:
    """One process sleeping to a 1024 Hz tick at scheduling ``mode``: its missed ticks."""
    out = subprocess.run([sys.executable, "-c", _FLOOR, mode, str(seconds), str(spin_us * 1e-6)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def definition(name: str, mode: str, seconds: float, model: Path | None, case: int = 1, rates: dict | None = None,
               spin_us: float | None = None, identification_s: float = 20.0) -> str:
    rates = dict(rates or {})
    lines = [f'[test]\nname = "{name}"\nmode = "{mode}"\nduration_s = {seconds}']
    if "rate_hz" in rates:
        lines.append(f"rate_hz = {rates['rate_hz']}")
    lines.append(f"[structure]\ncase = {case}")
    lines.append('[controller]\nname = "model-based-fffb"' + (f'\nmodel = "{model}"' if model else ""))
    lines.append(f"[identification]\nduration_s = {identification_s}")
    ex = '[experimental]\nsetup = "can"\nbus = "udp:"'
    if spin_us is not None:
        ex += f"\nspin_us = {spin_us}\nemulator_spin_us = {spin_us}"
    lines.append(ex)
    if spin_us is not None:
        lines.append(f"[realtime]\nspin_us = {spin_us}")
    return "\n".join(lines) + "\n"


def run_test(runs: Path, name: str, text: str, rt: str = "auto") -> dict:
    test = runs / f"{name}.toml"
    test.write_text(text)
    out = runs / f"{name}.json"
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "rths", "run", str(test), "--runs-dir", str(runs), "--json", str(out),
                    "--quiet", "--rt", rt], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    s = json.loads(out.read_text()) if out.exists() else {"state": "no summary", "loop": {}, "criteria": {}}
    s["bench_wall_s"] = time.monotonic() - t0
    return s


def figures(s: dict) -> dict:
    """What one run says: state, timing verdict, the clock's figures, the criteria."""
    loop, crit = s.get("loop") or {}, s.get("criteria") or {}
    track = s.get("tracking") or {}
    steps = max(int(loop.get("steps") or 0), 1)
    timing = s.get("timing") or {}
    exp = (s.get("realtime") or {}).get("experimental") or {}
    lat = loop.get("tick_lateness_us") or {}
    return {"state": s.get("state"), "reason": s.get("reason"), "timing": timing.get("verdict"),
            "missed_percent": timing.get("missed_percent"), "late_percent": 100.0 * (loop.get("predicted_steps") or 0) / steps,
            "longest_hold_ms": timing.get("longest_hold_ms"), "tick_p99_us": lat.get("p99"), "tick_max_us": lat.get("max"),
            "link_p99_us": (loop.get("latency_us") or {}).get("p99"),
            "J2_true": track.get("J2_true", crit.get("J2_true")), "J1_signed": track.get("J1_signed", crit.get("J1_signed")),
            "J2": track.get("J2", crit.get("J2")), "J4": crit.get("J4"), "policy": exp.get("policy"),
            "rates": s.get("rates"), "wall_s": s.get("bench_wall_s")}


def identify(runs: Path, seconds: float) -> Path:
    """Identify the actuator once (a short real run); its ``model.json``."""
    s = run_test(runs, "identify", definition("identify", "lockstep", 1.0, None, identification_s=seconds), "off")
    model = Path(s["run_dir"]) / "model.json"
    if not model.is_file():
        raise SystemExit(f"the identification run did not write {model}: {s.get('reason')}")
    return model


def _median(rows: list[dict], key: str):
    vals = [r[key] for r in rows if isinstance(r.get(key), (int, float))]
    return float(np.median(vals)) if vals else None


def summarise(rows: list[dict]) -> dict:
    keys = ("missed_percent", "late_percent", "longest_hold_ms", "tick_p99_us", "J2_true", "J4", "J1_signed")
    return {"runs": len(rows), "completed": sum(r["state"] == "completed" for r in rows),
            "held": sum(r["timing"] == "held" for r in rows), **{f"median_{k}": _median(rows, k) for k in keys}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--configs", default="multirate,single,multirate-normal,single-normal")
    ap.add_argument("--load", choices=["both", "none", "load"], default="both")
    ap.add_argument("--floor-seconds", type=float, default=10.0)
    ap.add_argument("--identification-s", type=float, default=20.0)
    ap.add_argument("--spin", default=None, help="sweep the spin (us) instead: e.g. 0,100,400")
    ap.add_argument("--cases", default=None, help="the benchmark cases' criteria instead: e.g. 1,2,3,4")
    ap.add_argument("--whole", type=int, default=0, metavar="N",
                    help="instead: the unmodified `rths run` N times (identification, the whole record)")
    ap.add_argument("--predicted", type=int, default=0, metavar="N",
                    help="instead: `rths run --policy predicted --wan-delay-ms 40 --wan-jitter-ms 4` N times")
    ap.add_argument("--out", default=str(HERE / "results" / "realtime_sites.json"))
    args = ap.parse_args(argv)
    if args.whole or args.predicted:
        return _whole_runs(args)
    loads = {"both": (False, True), "none": (False,), "load": (True,)}[args.load]
    result: dict = {"machine": platform.node(), "cpus": os.cpu_count(), "load_average": os.getloadavg(),
                    "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "seconds": args.seconds,
                    "runs": args.runs, "argv": sys.argv[1:]}
    with tempfile.TemporaryDirectory(prefix="rths-bench-") as tmp:
        runs = Path(tmp)
        model = identify(runs, args.identification_s)
        result["model"] = json.loads(model.read_text()).get("meta", {})
        if args.cases:
            result["cases"] = _cases(runs, model, [int(c) for c in args.cases.split(",")], args.seconds)
        else:
            result.update(_configs(runs, model, args, loads))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2, default=str))
    print(json.dumps({k: v for k, v in result.items() if k not in ("runs_detail",)}, indent=2, default=str))
    return 0


def _configs(runs: Path, model: Path, args, loads) -> dict:
    """Every configuration interleaved, ``args.runs`` rounds, each under each load."""
    if args.spin:
        spins = [float(x) for x in args.spin.split(",")]
        plan = {f"{rt}-spin{int(s)}": (dict(CONFIGS["multirate"], rt=rt), s) for rt in ("auto", "off") for s in spins}
    else:
        plan = {name: (CONFIGS[name], None) for name in args.configs.split(",")}
    detail: dict = {f"{name}/{'load' if ld else 'quiet'}": [] for name in plan for ld in loads}
    floors: dict = {}
    for loaded in loads:
        with Load(loaded):
            for mode in sorted({cfg["rt"] for cfg, _ in plan.values()}):
                floors[f"{mode}/{'load' if loaded else 'quiet'}"] = floor("off" if mode == "off" else "auto",
                                                                          args.floor_seconds, 0.0 if mode != "off" else 400e-6)
    for i in range(args.runs):
        for loaded in loads:
            for name, (cfg, spin) in plan.items():
                key = f"{name}/{'load' if loaded else 'quiet'}"
                with Load(loaded):
                    s = run_test(runs, f"{name.replace('/', '-')}-{i}-{int(loaded)}",
                                 definition(f"rt-{name}-{i}", "realtime", args.seconds, model, rates=cfg["rates"],
                                            spin_us=spin), cfg["rt"])
                row = figures(s)
                detail[key].append(row)
                print(f"{key} #{i}: {row['state']} timing {row['timing']} missed {row['missed_percent']} % late "
                      f"{row['late_percent']:.2f} % p99 {row['tick_p99_us']} us J2_true {row['J2_true']} J4 {row['J4']}",
                      file=sys.stderr, flush=True)
    lock = {}
    for name, rates in (("lockstep-multirate", {}), ("lockstep-single", {"rate_hz": 1024})):
        lock[name] = figures(run_test(runs, name, definition(name, "lockstep", args.seconds, model, rates=rates), "off"))
    return {"floor": floors, "lockstep": lock, "summary": {k: summarise(v) for k, v in detail.items()},
            "runs_detail": detail, "goals": _goals(detail, floors, lock)}


def _goals(detail: dict, floors: dict, lock: dict) -> dict:
    """The issue's goals for the default configuration (``multirate``), where it was run."""
    out = {}
    for loaded in ("quiet", "load"):
        rows = detail.get(f"multirate/{loaded}")
        if not rows:
            continue
        s = summarise(rows)
        fl = (floors.get(f"auto/{loaded}") or {}).get("missed_percent")
        ref = lock.get("lockstep-multirate", {}).get("J2_true")
        out[loaded] = {
            "completes_5_of_5": s["completed"] == s["runs"],
            "missed_within_2x_floor_and_under_0.5": (s["median_missed_percent"] is not None and fl is not None
                                                       and s["median_missed_percent"] <= max(2 * fl, 0.0)
                                                       and s["median_missed_percent"] < 0.5),
            "late_targets_under_0.2": s["median_late_percent"] is not None and s["median_late_percent"] < 0.2,
            "tick_p99_under_200us": s["median_tick_p99_us"] is not None and s["median_tick_p99_us"] < 200.0,
            "J2_true_within_0.1_of_lockstep": (ref is not None and s["median_J2_true"] is not None
                                               and abs(s["median_J2_true"] - ref) <= 0.1)}
    q, l_ = (summarise(detail[k]) if k in detail else None for k in ("multirate/quiet", "multirate/load"))
    if q and l_:
        out["load_within_2x_of_quiet"] = all(
            l_[k] is not None and q[k] is not None and l_[k] <= 2 * max(q[k], 1e-9)
            for k in ("median_missed_percent", "median_late_percent", "median_tick_p99_us"))
    return out


def _whole_runs(args) -> int:
    """``rths run`` as a user types it, N times: the default test, and ``--policy predicted`` over
    an emulated 40 +/- 4 ms WAN (both with the default CAN setup); how many complete in real time."""
    out: dict = {"machine": platform.node(), "cpus": os.cpu_count(), "load_average": os.getloadavg(),
                 "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    jobs = [("default", [])] * args.whole + \
           [("predicted", ["--policy", "predicted", "--wan-delay-ms", "40", "--wan-jitter-ms", "4"])] * args.predicted
    rows: dict = {"default": [], "predicted": []}
    with tempfile.TemporaryDirectory(prefix="rths-bench-") as tmp:
        for i, (kind, extra) in enumerate(jobs):
            summary = Path(tmp) / f"{kind}-{i}.json"
            t0 = time.monotonic()
            subprocess.run([sys.executable, "-m", "rths", "run", "--runs-dir", tmp, "--json", str(summary), "--quiet",
                            *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
            s = json.loads(summary.read_text()) if summary.exists() else {"state": "no summary"}
            s["bench_wall_s"] = time.monotonic() - t0
            row = figures(s)
            row["smith_model_error"] = (s.get("loop") or {}).get("smith_model_error")
            rows[kind].append(row)
            print(f"{kind} #{len(rows[kind])}: {row['state']} ({row['reason']}) timing {row['timing']} missed "
                  f"{row['missed_percent']} % J2_true {row['J2_true']} J4 {row['J4']}", file=sys.stderr, flush=True)
    for kind, rs_ in rows.items():
        if rs_:
            out[kind] = {"runs": rs_, "completed": sum(r["state"] == "completed" for r in rs_), "of": len(rs_)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, default=str))
    print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "runs"} if isinstance(v, dict) else v
                      for k, v in out.items()}, indent=2, default=str))
    return 0


def _cases(runs: Path, model: Path, cases: list[int], seconds: float) -> dict:
    """Each benchmark case: multi-rate and single-rate real time, multi-rate and single-rate lockstep."""
    out = {}
    for case in cases:
        row = {}
        for name, mode, rates in (("multirate", "realtime", {}), ("single", "realtime", {"rate_hz": 1024}),
                                  ("lockstep-multirate", "lockstep", {}), ("lockstep-single", "lockstep", {"rate_hz": 1024})):
            s = run_test(runs, f"case{case}-{name}", definition(f"case{case}-{name}", mode, seconds, model, case=case,
                                                                rates=rates), "auto" if mode == "realtime" else "off")
            row[name] = figures(s)
            print(f"case {case} {name}: {row[name]['state']} J2_true {row[name]['J2_true']} J4 {row[name]['J4']} "
                  f"J1_signed {row[name]['J1_signed']}", file=sys.stderr, flush=True)
        out[str(case)] = row
    return out


if __name__ == "__main__":
    sys.exit(main())
