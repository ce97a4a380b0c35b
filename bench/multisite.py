"""Several experimental sites in one test: the figures of the two-lab partition.

The test is ``examples/two_specimens.toml`` (the benchmark frame, case 1, with its specimen at
floor 1 in lab A and a second one added at floor 2 in lab B, ``model-based-fffb`` designed by
each lab from the model it identifies, El Centro x0.4), shortened with ``--duration``.

``equality``  lockstep through the processes (numerical site, two labs, two emulators; zenoh on
              127.0.0.1, each lab's actuator behind its own ``udp:`` CAN bus) against the same
              partition in one process (:func:`rths.sites.distributed.inprocess.run_in_process`: the
              same actuators and decentralised controllers, emulated in process): to the PDO
              resolution; and with both labs' setups emulated in their sites' processes, to 1e-9.
``cost``      the lockstep loop's wall time per step with one lab (two sites: numerical and
              experimental) and with two labs (three sites), emulated setups, the two interleaved,
              ``--runs`` each; the figure is the ratio of the medians (goal <= 1.5).
``realtime``  the two labs in real time through ``rths run`` (five processes), ``--runs`` times,
              against the lockstep run in the same invocation: J2_true per interface (goal within
              0.2 points), missed cycles and late targets per lab.

    python bench/multisite.py equality cost realtime [--duration 20] [--runs 3]

Prints the figures and writes ``bench/results/multisite.json`` (merging what is already there).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "multisite.json"
EXAMPLE = ROOT / "examples" / "two_specimens.toml"


def _definition(tmp: Path, name: str, *, mode: str, duration: float, setups=("can", "can"), labs: int = 2,
                controller: str | None = None) -> Path:
    """The example with its mode, length, labs' setups (and, for ``cost``, one or two labs)."""
    from rths.config.definition import apply_overrides, dump_toml, load_test, parse_test

    defn = load_test(EXAMPLE)
    data = defn.model_dump(by_alias=True)
    for lab, setup in zip("AB", setups):
        data["labs"][lab]["setup"] = setup
    if labs == 1:   # the benchmark's own partition, one lab at floor 1
        data["experimental"] = {k: v for k, v in data["labs"]["A"].items() if k not in ("interface", "controller",
                                                                                         "identification")}
        data["labs"] = {}
        data["sites"]["labs"] = {}
    defn = parse_test(data, "bench", base_dir=defn.base_dir)
    over = {"test.name": name, "test.mode": mode, "test.duration_s": duration}
    if controller:
        over["controller.name"] = controller
    defn = apply_overrides(defn, **over)
    path = tmp / f"{name}.toml"
    path.write_text(dump_toml(defn))
    return path


def _rths_run(path: Path, tmp: Path, *extra) -> dict:
    out = tmp / f"{path.stem}.json"
    proc = subprocess.run([sys.executable, "-m", "rths", "run", str(path), "--runs-dir", str(tmp / "runs"), "--json",
                           str(out), "--quiet", *extra], capture_output=True, text=True, timeout=3600)
    if not out.exists():
        raise RuntimeError(f"rths run {path.name} wrote no summary: {proc.stderr.strip()[-400:]}")
    return json.loads(out.read_text())


def _differences(dist: dict, local: dict) -> dict:
    """Largest absolute and relative difference of every float criterion, whole and per interface."""
    pairs = [(k, dist.get(k), v) for k, v in local.items() if isinstance(v, float)]
    for lab, one in (local.get("interfaces") or {}).items():
        pairs += [(f"{lab}.{k}", dist["interfaces"][lab].get(k), v) for k, v in one.items() if isinstance(v, float)]
    out = {}
    for name, a, b in pairs:
        if a is None:
            continue
        out[name] = {"distributed": a, "in_process": b, "abs": abs(a - b), "rel": abs(a - b) / max(abs(b), 1e-300)}
    return out


def equality(tmp: Path, duration: float) -> dict:
    """Lockstep through the processes against the same partition in one process."""
    from rths.config.definition import load_test
    from rths.sites.distributed.inprocess import run_in_process

    res = {}
    for label, setups in (("can", ("can", "can")), ("emulated", ("emulated", "emulated"))):
        path = _definition(tmp, f"eq-{label}", mode="lockstep", duration=duration, setups=setups)
        t0 = time.monotonic()
        summary = _rths_run(path, tmp)
        wall = time.monotonic() - t0
        local_path = _definition(tmp, f"eq-{label}-local", mode="lockstep", duration=duration,
                                 setups=("emulated", "emulated"))
        _, local = run_in_process(load_test(local_path))
        diffs = _differences(summary["criteria"], local)
        worst = max(diffs.values(), key=lambda d: d["rel"])
        res[label] = {"state": summary["state"], "reason": summary["reason"], "wall_s": wall,
                      "processes": sorted(summary["sites"]), "max_rel_difference": worst["rel"],
                      "max_abs_difference_points": max(d["abs"] for k, d in diffs.items() if "J" in k),
                      "differences": diffs, "interfaces": summary["criteria"].get("interfaces")}
        print(f"equality {label}: {summary['state']}, {len(summary['sites'])} processes, largest relative difference "
              f"{worst['rel']:.2e}, largest absolute {res[label]['max_abs_difference_points']:.4f} points", flush=True)
    return res


def cost(tmp: Path, duration: float, runs: int) -> dict:
    """Wall time per lockstep step with one lab and with two, interleaved."""
    per = {"one_lab": [], "two_labs": []}
    # the example's own controller (model-based-fffb, each lab's from its identified model): the
    # pi-lead loop of the two-lab frame is not stable enough, and lab B's energy indicator stopped it
    paths = {"one_lab": _definition(tmp, "cost-one", mode="lockstep", duration=duration, setups=("emulated",), labs=1),
             "two_labs": _definition(tmp, "cost-two", mode="lockstep", duration=duration,
                                     setups=("emulated", "emulated"))}
    for i in range(runs):
        for name, path in paths.items():
            s = _rths_run(path, tmp)
            steps = s["loop"].get("steps") or 0
            if s["state"] != "completed" or not steps:
                print(f"cost {name} run {i}: {s['state']} ({s['reason']})", flush=True)
                continue
            us = 1e6 * s["loop"]["wall_s"] / steps
            per[name].append(us)
            print(f"cost {name} run {i}: {us:.1f} us per step ({steps} steps)", flush=True)
    med = {k: statistics.median(v) if v else None for k, v in per.items()}
    ratio = med["two_labs"] / med["one_lab"] if med["one_lab"] and med["two_labs"] else None
    print(f"cost: median {med['one_lab']} us (one lab) vs {med['two_labs']} us (two labs): ratio {ratio}", flush=True)
    return {"us_per_step": per, "median_us": med, "ratio": ratio, "goal": 1.5}


def realtime(tmp: Path, duration: float, runs: int) -> dict:
    """The two labs in real time against their lockstep run, each run and its figures per lab."""
    lock = _rths_run(_definition(tmp, "rt-lockstep", mode="lockstep", duration=duration), tmp)
    base = {lab: v["J2_true"] for lab, v in (lock["criteria"].get("interfaces") or {}).items()}
    print(f"realtime: lockstep {lock['state']}, J2_true {base}", flush=True)
    rows = []
    for i in range(runs):
        s = _rths_run(_definition(tmp, f"rt-{i}", mode="realtime", duration=duration), tmp)
        interfaces = s["criteria"].get("interfaces") or {}
        row = {"state": s["state"], "reason": s["reason"], "link": (s.get("link") or {}).get("advice"),
               "J2_true": {lab: v.get("J2_true") for lab, v in interfaces.items()},
               "J2_true_minus_lockstep": {lab: (v.get("J2_true") - base[lab]) if v.get("J2_true") is not None
                                          and base.get(lab) is not None else None for lab, v in interfaces.items()},
               "labs": {site: {k: one.get(k) for k in ("outcome", "late_targets", "predicted_steps", "missed_cycles",
                                                     "missed_percent", "held_steps", "tick_lateness_us")}
                        for site, one in ((s.get("loop") or {}).get("sites") or {}).items()},
               "steps": (s.get("loop") or {}).get("steps")}
        rows.append(row)
        print(f"realtime run {i}: {row['state']} {row['reason'] or ''} J2_true {row['J2_true']} (lockstep {base}); "
              + "; ".join(f"{site}: late targets {v['late_targets']}, missed cycles {v['missed_cycles']}"
                          for site, v in row["labs"].items()), flush=True)
    return {"lockstep": {"state": lock["state"], "J2_true": base, "criteria": lock["criteria"]}, "runs": rows,
            "goal_points": 0.2}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("parts", nargs="+", choices=["equality", "cost", "realtime"])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of the record (default: %(default)s)")
    ap.add_argument("--runs", type=int, default=3, help="runs of each configuration (cost, realtime)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    out = Path(args.out)
    result = json.loads(out.read_text()) if out.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for part in args.parts:
            t0 = time.monotonic()
            value = {"equality": lambda: equality(tmp, args.duration), "cost": lambda: cost(tmp, args.duration, args.runs),
                     "realtime": lambda: realtime(tmp, args.duration, args.runs)}[part]()
            result[part] = {**value, "duration_s": args.duration, "wall_s": time.monotonic() - t0,
                            "machine": platform.node(), "cpus": os.cpu_count(), "load_avg": os.getloadavg(),
                            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
            out.write_text(json.dumps(result, indent=2, default=str))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
