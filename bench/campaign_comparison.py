"""The controller comparison as a campaign, timed against the serial loop in the same run.

Runs ``examples/campaign_controller_comparison.toml`` (every controller x the benchmark's 3
records x 4 cases x 21 plants) with :func:`rths.experiments.campaign.execute` on ``--workers`` Dask
workers, writes its results as ``rths campaign --json/--table`` would
(``bench/results/campaign_controller_comparison.json`` and ``.md``), then runs a sample of the
same runs through the serial loop (:func:`rths.experiments.vrths.run_case`: for every controller and
record, ``--sample`` runs spread over its cases and plants), checks their criteria against the
campaign's, and extrapolates the serial campaign's time from them (a run's time depends on its
controller and its record's length, so each group's mean serves that group's runs).  Writes
``bench/results/campaign_comparison_timing.json``.

    nice -n 10 python bench/campaign_comparison.py [--workers 2] [--sample 2] [--records-dir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--campaign", default=str(ROOT / "examples" / "campaign_controller_comparison.toml"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sample", type=int, default=2, help="serial runs per controller and record")
    ap.add_argument("--records-dir", default=None)
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args(argv)

    import numpy as np
    from tqdm import tqdm

    from rths.emulator import BENCHMARK_PARAMS, perturbed_set
    from rths.experiments import campaign as camp
    from rths.experiments.vrths import run_case

    if args.records_dir:
        import tomllib

        data = tomllib.loads(Path(args.campaign).read_text())
        data["campaign"]["records_dir"] = str(Path(args.records_dir).resolve())
        c = camp.parse_campaign(data, args.campaign, base_dir=Path(args.campaign).resolve().parent)
    else:
        c = camp.load_campaign(args.campaign)
    out_dir = Path(args.out)
    load0 = os.getloadavg()
    bar = tqdm(total=0, unit="run", file=sys.stderr, desc="campaign")

    def progress(done, total):
        bar.total = total
        bar.update(done - bar.n)

    t0 = time.perf_counter()
    result = camp.execute(c, workers=args.workers, progress=progress, log=lambda m: print(m, file=sys.stderr))
    t_campaign = time.perf_counter() - t0
    bar.close()
    (out_dir / "campaign_controller_comparison.json").write_text(json.dumps(result, indent=1))
    table = camp.markdown_table(result["table"])
    (out_dir / "campaign_controller_comparison.md").write_text(table)
    print(table)

    # the serial loop on a sample of the same runs (same designs: the campaign's own tasks)
    runs = result["runs"]
    tasks = camp.make_tasks(c, camp.expand(c))
    camp.prepare(c, tasks)
    task_of = {r["run"]: t for t in tasks for r in t.runs}
    groups: dict = {}
    for r in runs:
        groups.setdefault((r["controller"], r["record"]), []).append(r)
    rng = np.random.default_rng(0)
    serial, worst = {}, 0.0
    sample_bar = tqdm(total=len(groups) * args.sample, unit="run", file=sys.stderr, desc="serial sample")
    for key, members in groups.items():
        pick = [members[i] for i in sorted(rng.choice(len(members), size=min(args.sample, len(members)), replace=False))]
        times = []
        for r in pick:
            task = task_of[r["run"]]
            ctrl = camp._design(task, r["case"])
            plants = perturbed_set(BENCHMARK_PARAMS, c.axes.perturbed, r["seed"])
            params = BENCHMARK_PARAMS if r["plant"] == 0 else plants[r["plant"] - 1]
            spec = next(x for x in task.runs if x["run"] == r["run"])
            rec = task.records[spec["record_file"]].scaled(r["scale"])
            t1 = time.perf_counter()
            res = run_case(r["case"], ctrl, rec, rate_hz=r["rate_hz"], integrator=r["integrator"], params=params,
                           seed=r["seed"] + r["plant"])
            times.append(time.perf_counter() - t1)
            if r["error"] is None and not r["void"]:
                for k in ("J1", "J2", "J2_true", "J4", "J1_signed"):
                    v, w = res.criteria[k], r[k]
                    worst = max(worst, abs(v - w) / max(abs(v), 1e-3))
            sample_bar.update(1)
        serial[key] = {"sampled": len(pick), "s_per_run": float(np.mean(times)), "runs": len(members)}
    sample_bar.close()
    t_serial = sum(g["s_per_run"] * g["runs"] for g in serial.values())
    load1 = os.getloadavg()
    timing = {"campaign_file": str(Path(args.campaign).relative_to(ROOT)) if Path(args.campaign).is_relative_to(ROOT)
              else args.campaign,
              "runs": len(runs), "tasks": len(tasks), "workers": args.workers, "cpus": os.cpu_count(),
              "campaign_wall_s": t_campaign, "serial_estimate_s": t_serial, "speedup": t_serial / t_campaign,
              "serial_sample_runs": sum(g["sampled"] for g in serial.values()),
              "serial_per_group": {f"{k[0]} / {k[1]}": v for k, v in serial.items()},
              "criteria_serial_vs_campaign_max_rel": worst,
              "void": sum(bool(r["void"]) for r in runs), "failed": sum(r["error"] is not None for r in runs),
              "load_average_start": load0, "load_average_end": load1}
    (out_dir / "campaign_comparison_timing.json").write_text(json.dumps(timing, indent=2))
    print(f"{len(runs)} runs: campaign {t_campaign / 60:.1f} min on {args.workers} workers; the serial loop, "
          f"extrapolated from {timing['serial_sample_runs']} runs: {t_serial / 3600:.2f} h "
          f"({t_serial / t_campaign:.0f}x); criteria of the sampled runs within {worst:.1e} (relative)")
    print(f"load average {load0[0]:.1f} -> {load1[0]:.1f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
