"""Benchmark: the MR damper building RTHS through the distributed sites, in real time.

``bench/mr_damper.py`` runs the semi-active building in one process.  This runs
``examples/mr_damper_sites.toml`` with ``rths run``: the building and its semi-active law in the
numerical site's process, the damper and its 252 kN actuator (emulated) in the experimental
site's, zenoh on 127.0.0.1 between them, 1024 Hz in real time; the damper's current set-point
crosses the link with every trial.  The benchmark's El Centro and Kobe x0.4, clipped-optimal with
and without command shaping.

The baseline, measured in the same run: each law in one process (the experiment's own runner,
``run_building``, with the model it identifies at 1 A), and the uncontrolled building.

    python bench/mr_damper_sites.py [--record-dir DIR] [--records elcentro,kobe]

Prints the table, writes ``bench/results/mr_damper_sites.json`` and ``mr_damper_sites.png``
(normalised peak drift per storey, through the sites against one process).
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
from mr_damper import DEFAULT_DIR, benchmark_records  # bench/mr_damper.py, beside this script

from rths.experiments import mr_damper as mr

HERE = Path(__file__).resolve().parent
EXAMPLE = HERE.parent / "examples" / "mr_damper_sites.toml"
LAWS = {"clipped_optimal": False, "clipped_optimal_shaped": True}   # strategy: command shaping


def through_sites(record: Path, shaping: bool, tmp: Path, i: int) -> dict:
    """One ``rths run`` of the example (real time) with ``record``; the summary's figures."""
    test = tmp / f"mr_damper_sites_{i}.toml"
    test.write_text(EXAMPLE.read_text().replace("command_shaping = true", f"command_shaping = {str(shaping).lower()}"))
    out = tmp / f"run{i}.json"
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "rths", "run", str(test), "--record", str(record),
                    "--runs-dir", str(tmp), "--json", str(out), "--quiet"],
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    s = json.loads(out.read_text())
    loop = s.get("loop") or {}
    # the building's figures of a run that did not complete cover part of the record only
    crit = (s.get("criteria") or {}) if s["state"] == "completed" else {}
    steps = loop.get("steps") or 0
    return {"state": s["state"], "reason": s.get("reason"), "wall_s": time.monotonic() - t0, "steps": steps,
            "peak_drift_m": crit.get("peak_drift_m"), "peak_accel_mps2": crit.get("peak_accel_mps2"),
            "uncontrolled_peak_drift_m": crit.get("uncontrolled_peak_drift_m"),
            "normalised_peak_drift": crit.get("normalised_peak_drift"), "J2": crit.get("J2"),
            "late_targets_percent": 100.0 * (loop.get("predicted_steps") or 0) / max(1, steps),
            "missed_cycles_percent": 100.0 * (loop.get("missed_cycles") or 0) / max(1, steps),
            "held_steps": loop.get("held_steps")}


def in_one_process(gm, strategy: str, controller, uncontrolled: dict) -> dict:
    res = mr.run_building(gm, strategy, controller=controller, seed=0)
    entry = {"uncontrolled": uncontrolled, strategy: res.metrics}
    return {"peak_drift_m": res.metrics["peak_drift_m"], "peak_accel_mps2": res.metrics["peak_accel_mps2"],
            "normalised_peak_drift": mr.normalised_peak_drift(entry, strategy), "J2": res.metrics.get("J2"),
            "void": res.void}


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = list(result["records"])
    fig, axes = plt.subplots(1, len(records), figsize=(4.5 * len(records), 3.6), squeeze=False)
    for ax, name in zip(axes[0], records):
        entry = result["records"][name]
        unc = np.array(entry["uncontrolled"]["peak_drift_m"])
        storeys = np.arange(1, unc.size + 1)
        for j, strategy in enumerate(LAWS):
            for where, hatch, off in (("one_process", "", -0.3), ("sites", "//", -0.1)):
                run = entry[strategy][where]
                if not run.get("peak_drift_m"):
                    continue
                ax.bar(storeys + off + 0.4 * j, np.array(run["peak_drift_m"]) / unc, width=0.2, hatch=hatch,
                       color=f"C{j}", edgecolor="k", label=f"{strategy.replace('_', ' ')}, {where.replace('_', ' ')}")
        ax.set_xticks(storeys)
        ax.set_xlabel("storey")
        ax.set_ylabel("peak drift / uncontrolled")
        ax.set_title(f"{name} x0.4", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7)
    fig.suptitle("MR damper building, 1024 Hz: through the distributed sites in real time against one process",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record-dir", default=str(DEFAULT_DIR))
    ap.add_argument("--records", default="elcentro,kobe")
    ap.add_argument("--out", default=str(HERE / "results" / "mr_damper_sites.json"))
    args = ap.parse_args(argv)
    records = benchmark_records(args.records, args.record_dir, "bench/mr_damper_sites.py")
    if records is None:
        return 2
    controller = mr.design_actuator_controller("model-based-fffb", 1.0 / mr.RATE_HZ)
    result: dict = {"date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "cpus": os.cpu_count(),
                    "rate_hz": mr.RATE_HZ, "scale": 0.4, "controller": "model-based-fffb", "setup": "emulated",
                    "example": "examples/mr_damper_sites.toml", "records": {}}
    with tempfile.TemporaryDirectory(prefix="rths-mr-damper-sites-") as tmp:
        i = 0
        for name in records:
            gm = mr.load_record_by_name(name, args.record_dir).scaled(0.4)
            uncontrolled = mr.run_uncontrolled(gm).metrics
            entry: dict = {"uncontrolled": {"peak_drift_m": uncontrolled["peak_drift_m"]}}
            for strategy, shaping in LAWS.items():
                print(f"  {name} {strategy}: one process, then through the sites", file=sys.stderr, flush=True)
                local = in_one_process(gm, strategy, controller, uncontrolled)
                sites = through_sites(Path(args.record_dir) / f"{name}.csv", shaping, Path(tmp), i)
                i += 1
                entry[strategy] = {"one_process": local, "sites": sites}
                print(f"    {sites['state']}: normalised peak drift {sites['normalised_peak_drift']} "
                      f"(one process {local['normalised_peak_drift']:.3f}), late targets "
                      f"{sites['late_targets_percent']:.1f} %", file=sys.stderr, flush=True)
            result["records"][name] = entry
    result["load_avg_at_end"] = os.getloadavg()
    Path(args.out).write_text(json.dumps(result, indent=2))
    plot(result, Path(args.out).with_suffix(".png"))
    fmt = lambda v, f=".3f": format(v, f) if isinstance(v, (int, float)) else "-"   # noqa: E731
    print(f"\n{'record':<10} {'law':<24} {'sites':>10} {'norm. drift':>11} {'one process':>11} {'J2 %':>6} {'late %':>7}")
    for name, entry in result["records"].items():
        for strategy in LAWS:
            s, o = entry[strategy]["sites"], entry[strategy]["one_process"]
            print(f"{name:<10} {strategy:<24} {s['state']:>10} {fmt(s['normalised_peak_drift']):>11} "
                  f"{fmt(o['normalised_peak_drift']):>11} {fmt(s['J2'], '.2f'):>6} {s['late_targets_percent']:7.1f}")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
