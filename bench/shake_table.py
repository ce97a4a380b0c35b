"""Benchmark: shake-table acceleration tracking (the seed's ch. 8), baseline and model-based.

For each record and each specimen (bare table, two-storey linear building, yielding Bouc-Wen
storey) the table is identified and the scaled record is reproduced, in the same run, with

* ``displacement-command``: the classic approach, the baseline;
* ``model-based-ff``: the inverse of the identified table alone;
* ``model-based-fb``: that plus LQG feedback on the measured displacement alone;
* ``model-based-mm``: that plus LQG feedback on the multi-metric (displacement + acceleration)
  deviation: the seed's method, the one the goal is about.

Goal (issue 12): ``model-based-mm`` cuts the acceleration NRMS error at least 2x below the
baseline's for every specimen.  Also measured: the loop's cost per sample of each controller
(the baseline's in the same run), and the accelerometer over CAN (``virtual:`` bus).

Records: the benchmark's El Centro, Kobe and Morgan Hill from ``/work/shared/data/vrths-benchmark``
(the built-in El Centro 1940 record when that folder is absent), each scaled to the table's
capacity (80 % of stroke, velocity or force, whichever binds).

    nice -n 10 python bench/shake_table.py              # three records, figures of the first
    nice -n 10 python bench/shake_table.py --quick      # El Centro only

Writes ``bench/results/shake_table.json``, ``shake_table.md`` and
``shake_table_{accel,spectra,frf,ident}.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
# the benchmark's records, or the built-in El Centro where they are absent (bench/ is on the path
# of a bench script)
from controller_comparison import load_records  # noqa: E402

CONTROLLERS = ("displacement-command", "model-based-ff", "model-based-fb", "model-based-mm")


def markdown(results: dict) -> str:
    lines = ["| record (scale) | specimen | controller | accel NRMS % | peak % | spectrum max % | ratio (NRMS) |",
             "|---|---|---|---|---|---|---|"]
    for rec, out in results.items():
        for spec, r in out["specimens"].items():
            rows = [("displacement-command", r["baseline"]), ("model-based-mm", r["model_based"])]
            rows += list(r["others"].items())
            for name, m in rows:
                ratio = r["ratio"] if name == "model-based-mm" else r["baseline"]["accel_nrms"] / m["accel_nrms"]
                bold = "**" if name == "model-based-mm" else ""
                lines.append(f"| {rec} (x{out['scale']:.3f}) | {spec} | {bold}{name}{bold} | {m['accel_nrms']:.2f} | "
                             f"{m['accel_peak']:.2f} | {m['spectrum_max_error']:.2f} | {ratio:.1f} |")
    return "\n".join(lines) + "\n"


def can_check() -> dict:
    from rths.experiments.shake_table import can_accelerometer_check

    t0 = time.perf_counter()
    r = can_accelerometer_check(f"virtual:bench-table-{int(time.time())}", duration_s=2.0)
    return {"wall_s": time.perf_counter() - t0, "samples": int(r["can"].u.size),
            "void": r["can"].void, "peak_accel_m_per_s2": r["peak_accel"],
            "max_accel_difference_m_per_s2": r["max_accel_difference"],
            "max_command_difference_m": r["max_command_difference"],
            "replay_difference_m": r["replay_difference"],
            "without_accelerometer_difference_m": r["without_accelerometer_difference"],
            "without_accelerometer_void": r["blind"].void,
            "without_accelerometer_void_reason": r["blind"].void_reason}


def main(argv=None) -> int:
    from rths.experiments.shake_table import run_shake_table_benchmark

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="El Centro only")
    ap.add_argument("--records", default="elcentro,kobe,morganhill")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-can", action="store_true", help="skip the CAN accelerometer check")
    args = ap.parse_args(argv)
    names = ["elcentro"] if args.quick else [n for n in args.records.split(",") if n]
    records = load_records(names)
    RESULTS.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    results = {}
    for i, (name, gm) in enumerate(records.items()):
        print(f"== {name}", file=sys.stderr)
        out = run_shake_table_benchmark(record=gm, controllers=CONTROLLERS, seed=args.seed,
                                        plot=RESULTS / "shake_table" if i == 0 else None, progress=True)
        results[name] = out
        for spec, r in out["specimens"].items():
            print(f"{name:12s} {spec:11s} baseline {r['baseline']['accel_nrms']:6.2f} %  "
                  f"model-based-mm {r['model_based']['accel_nrms']:5.2f} %  ratio {r['ratio']:5.1f}")
    # cost per sample of each controller's loop (same machine, same run; the baseline first)
    cost = {}
    for spec in next(iter(results.values()))["specimens"]:
        r = next(iter(results.values()))["specimens"][spec]
        rows = {"displacement-command": r["baseline"], "model-based-mm": r["model_based"], **r["others"]}
        cost[spec] = {c: 1e6 * m["wall_s"] / m["samples"] for c, m in rows.items()}
    summary = {
        "records": results,
        "goal": {"ratio_min": 2.0, "met": all(o["goal"]["met"] for o in results.values()),
                 "worst_ratio": min(r["ratio"] for o in results.values() for r in o["specimens"].values())},
        "loop_us_per_sample": cost,
        "wall_s": time.perf_counter() - t0,
        "machine": "2-core VM shared with other engineers (loaded): timings are indicative",
    }
    if not args.no_can:
        summary["can_accelerometer"] = can_check()
    for out in results.values():
        out.pop("plots", None)
    (RESULTS / "shake_table.json").write_text(json.dumps(summary, indent=2) + "\n")
    (RESULTS / "shake_table.md").write_text(markdown(results))
    print(markdown(results))
    print(json.dumps({k: summary[k] for k in ("goal", "loop_us_per_sample", "wall_s")}, indent=2))
    if "can_accelerometer" in summary:
        print(json.dumps(summary["can_accelerometer"], indent=2))
    return 0 if summary["goal"]["met"] else 1


if __name__ == "__main__":
    sys.exit(main())
