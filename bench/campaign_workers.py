"""Campaign throughput against the number of Dask workers on this machine.

One campaign (``model-based-fffb`` on the built-in El Centro 1940 record x0.4, its first
``--seconds`` s, 4 cases x 21 plants x 2 seeds = 168 runs, tasks of ``--batch`` runs) run in this
process without Dask and then on a ``LocalCluster`` (127.0.0.1) of 1..N single-threaded workers.
Throughput is runs per second of wall time, the cluster's start and each worker's controller
design included.  The results must be the same for every N (checked).  Writes
``bench/results/campaign_workers.json`` and ``campaign_workers.png``.

    nice -n 10 python bench/campaign_workers.py [--max-workers 4] [--seconds 20] [--batch 21]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def campaign(seconds: float, batch: int, tmp: Path):
    import numpy as np

    from rths.experiments.campaign import parse_campaign
    from rths.structures.ground_motion import elcentro

    gm = elcentro()
    n = int(seconds / gm.dt)
    path = tmp / "elcentro_part.csv"
    np.savetxt(path, np.column_stack([np.arange(n) * gm.dt, gm.accel[:n]]), delimiter=",",
               header="time_s,accel_m_per_s2", comments="")
    data = {"campaign": {"name": "workers", "records_dir": str(tmp), "batch_size": batch},
            "axes": {"records": [path.name], "cases": [1, 2, 3, 4], "perturbed": 20, "seeds": [0, 1],
                     "controllers": ["model-based-fffb"]}}
    return parse_campaign(data, "workers.toml", base_dir=tmp)


def main(argv=None) -> int:
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--max-workers", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--batch", type=int, default=21)
    ap.add_argument("--out", default=str(HERE / "results" / "campaign_workers.json"))
    args = ap.parse_args(argv)

    from rths.experiments import campaign as camp

    with tempfile.TemporaryDirectory() as tmp:
        c = campaign(args.seconds, args.batch, Path(tmp))
        runs = len(camp.expand(c))
        rows = []
        reference = None
        for workers in [0] + list(range(1, args.max_workers + 1)):
            camp._DESIGNS.clear()   # each configuration designs its controllers itself
            print(f"{workers} workers ...", file=sys.stderr, flush=True)
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            out = camp.execute(c, workers=workers)
            wall = time.perf_counter() - t0
            same = reference is None or out["runs"] == reference
            reference = reference or out["runs"]
            task_s = sum(t["wall_s"] or 0.0 for t in out["execution"]["tasks"])
            rows.append({"workers": workers, "wall_s": wall, "runs_per_s": runs / wall, "task_s": task_s,
                         "same_results": same, "load_average": load})
            print(f"  {workers} workers: {wall:.1f} s, {runs / wall:.2f} runs/s, results the same: {same}")
    steps = int(args.seconds * 4096)
    out = {"campaign": {"controller": "model-based-fffb", "record": "elcentro (built in), first "
                        f"{args.seconds:g} s x0.4", "runs": runs, "steps_per_run": steps, "batch_size": args.batch,
                        "tasks": runs // args.batch},
           "cpus": os.cpu_count(), "rows": rows}
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")
    plot(rows, Path(args.out).with_suffix(".png"), out["campaign"])
    return 0


def plot(rows, path: Path, meta) -> None:
    from rths.analysis.plots import _figure, save_figure

    fig, ax = _figure(1, size=(6.5, 4.0))
    a = ax[0, 0]
    dask = [r for r in rows if r["workers"] > 0]
    w = [r["workers"] for r in dask]
    a.plot(w, [r["runs_per_s"] for r in dask], "o-", label="measured (LocalCluster, 127.0.0.1)")
    one = dask[0]["runs_per_s"]
    a.plot(w, [one * n for n in w], "--", color="0.5", label="linear from 1 worker")
    a.axhline(rows[0]["runs_per_s"], color="C2", lw=1, label="in this process, no Dask")
    a.axvline(os.cpu_count(), color="r", lw=0.8, ls=":", label=f"{os.cpu_count()} cores")
    a.set_xlabel("workers (one thread each)")
    a.set_ylabel("runs per second")
    a.set_xticks(w)
    a.set_title(f"{meta['controller']}: {meta['runs']} runs of {meta['steps_per_run']} steps, "
                f"tasks of {meta['batch_size']} (loaded machine)", fontsize=9)
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8)
    save_figure(fig, path)
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
