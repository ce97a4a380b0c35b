"""The MR damper experiments of issue 12: semi-active RTHS of a three-storey building, force
tracking, control-structure interaction.  ``rths benchmark mr-damper`` in script form.

Measures, in one run:
  * per record (the benchmark's El Centro and Kobe, x0.4) and strategy: peak storey drifts and
    absolute floor accelerations, the actuator's tracking J2, the damper's peak force; the
    baselines in the same run are the uncontrolled building (numerical) and passive-off; every
    strategy also runs with an ideal actuator (numerical reference) to show the RTHS's error;
  * the goals: semi-active below passive-off at every storey; command shaping below plain
    clipped-optimal (per storey, and on the benchmark's normalised peak drift);
  * the spread of the shaping comparison over sensor-noise seeds (``--seeds``);
  * the shaping comparison over the LQR drift weight (``--weights``): each law at its best weight
    (chosen on both records together) and at every common weight, with what decides it (the
    law's switching rate and dwell times against the driver's shaped transitions, the tracking
    of the desired force, the time at full current before the peaks);
  * the shaping comparison with the actuator's oil column stiffened (``--oil-column 10``): the
    same RTHS, the controller identified again, to show what the column's give under the shaped
    law's fast force changes costs;
  * force tracking (clipped, inverse model, inverse model + command shaping);
  * CSI: the actuator's delay at 0, 0.5, 1, 2.5 A and the tracking of model-based-fffb;
  * speed: simulated seconds per wall second of the RTHS runs.
Prints the table, writes ``bench/results/mr_damper.json`` and ``bench/results/mr_damper_*.png``.

    nice -n 10 python bench/mr_damper.py [--record-dir DIR] [--seeds 3] [--scale 0.4] [--weights 0.1,1,10]
    nice -n 10 python bench/mr_damper.py --driver-sweep 0.025,0.05,0.1

The records are read from ``--record-dir`` (default ``/work/shared/data/vrths-benchmark``, the
project's copy of the benchmark's records, as ``bench/controller_comparison.py``); the script
stops with a clear message where they are absent.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from rths.experiments import mr_damper as mr
from rths.experiments.mr_damper.plots import plot_all

HERE = Path(__file__).resolve().parent
DEFAULT_DIR = Path("/work/shared/data/vrths-benchmark")


def seed_spread(records, record_dir, scale: float, seeds: int, controller) -> dict:
    """Peak drifts of clipped-optimal with and without shaping for noise seeds 1..seeds-1."""
    out = {}
    for name in records:
        gm = mr.load_record_by_name(name, record_dir).scaled(scale)
        rows = []
        for seed in range(1, seeds):
            row = {"seed": seed}
            for strategy in ("clipped_optimal", "clipped_optimal_shaped"):
                res = mr.run_building(gm, strategy, controller=controller, seed=seed)
                row[strategy] = res.metrics["peak_drift_m"]
            rows.append(row)
            print(f"  seed {seed} {name} done", file=sys.stderr, flush=True)
        out[name] = rows
    return out


def driver_sweep(records, record_dir, scale: float, taus, out: Path) -> int:
    """Clipped-optimal with and without command shaping for other driver time constants."""
    from rths.emulator.mr_damper import LARGE_SCALE_DRIVER, CurrentDriver

    ctrl = mr.design_actuator_controller("model-based-fffb", 1.0 / mr.RATE_HZ)
    result = {"records": {}, "time_constants_s": list(taus)}
    for name in records:
        gm = mr.load_record_by_name(name, record_dir).scaled(scale)
        unc = np.array(mr.run_uncontrolled(gm).metrics["peak_drift_m"])
        rows = []
        for tau in taus:
            driver = CurrentDriver(tau, LARGE_SCALE_DRIVER.rated_current, LARGE_SCALE_DRIVER.setpoint_range)
            row = {"time_constant_s": tau, "ideal_actuator": {}, "void": {}}
            for strategy in ("clipped_optimal", "clipped_optimal_shaped"):
                res = mr.run_building(gm, strategy, controller=ctrl, driver=driver)
                row[strategy] = res.metrics["peak_drift_m"]
                # a void run's peaks are those before it stopped: flagged, never compared
                row["void"][strategy] = res.void_reason if res.void else None
                row["ideal_actuator"][strategy] = mr.run_numerical_reference(
                    gm, strategy, driver=driver).metrics["peak_drift_m"]
            a, b = np.array(row["clipped_optimal_shaped"]), np.array(row["clipped_optimal"])
            ia, ib = (np.array(row["ideal_actuator"][s]) for s in ("clipped_optimal_shaped", "clipped_optimal"))
            row["shaped_below_clipped_every_storey"] = (None if any(row["void"].values())
                                                        else bool(np.all(a < b)))
            row["normalised_peak_drift"] = {"clipped_optimal": float(np.max(b / unc)),
                                            "clipped_optimal_shaped": float(np.max(a / unc)),
                                            "ideal_clipped_optimal": float(np.max(ib / unc)),
                                            "ideal_clipped_optimal_shaped": float(np.max(ia / unc))}
            rows.append(row)
            nd = row["normalised_peak_drift"]
            print(f"{name} tau {tau * 1e3:.0f} ms: RTHS clipped {np.round(1e3 * b, 2)} mm, shaped {np.round(1e3 * a, 2)} mm "
                  f"(normalised {nd['clipped_optimal']:.3f} -> {nd['clipped_optimal_shaped']:.3f}); ideal actuator "
                  f"{np.round(1e3 * ib, 2)} -> {np.round(1e3 * ia, 2)} mm "
                  f"({nd['ideal_clipped_optimal']:.3f} -> {nd['ideal_clipped_optimal_shaped']:.3f})"
                  + "".join(f"; {s} VOID: {r}" for s, r in row["void"].items() if r), flush=True)
        result["records"][name] = rows
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


def benchmark_records(names: str, record_dir: str, script: str) -> list[str] | None:
    """The records of ``--records`` (comma-separated), or None after saying which are missing."""
    records = [r for r in names.split(",") if r]
    missing = [r for r in records if not (Path(record_dir) / f"{r}.csv").is_file()]
    if missing:
        print(f"{script}: the benchmark's records {missing} are not in {record_dir}; "
              f"give --record-dir with elcentro.csv and kobe.csv", file=sys.stderr)
        return None
    return records


def positive_floats(text: str) -> list[float]:
    """A comma-separated list of positive numbers (empty: none), as an argparse ``type``: a bad
    entry is argparse's one-line error and exit 2, before any run starts."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
    if not all(v > 0 and np.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: every value must be a positive number")
    return values


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record-dir", default=str(DEFAULT_DIR))
    ap.add_argument("--records", default="elcentro,kobe")
    ap.add_argument("--scale", type=float, default=0.4)
    ap.add_argument("--seeds", type=int, default=3, help="noise seeds for the shaping comparison (>= 1)")
    ap.add_argument("--weights", type=positive_floats, default="0.1,0.3,1,3,10,30",
                    help="LQR drift weights of the shaping comparison (comma-separated; empty: skip)")
    ap.add_argument("--oil-column", type=positive_floats, default="10",
                    help="oil-column stiffening factors of the shaping comparison (comma-separated; the "
                         "lab's actuator, 1, is the baseline; empty: skip)")
    ap.add_argument("--out", default=str(HERE / "results" / "mr_damper.json"))
    ap.add_argument("--driver-sweep", metavar="TAUS", type=positive_floats,
                    help="only compare clipped-optimal with and without shaping for these driver time "
                         "constants (s, comma-separated); writes mr_damper_driver_sweep.json")
    args = ap.parse_args(argv)
    records = benchmark_records(args.records, args.record_dir, "bench/mr_damper.py")
    if records is None:
        return 2
    if args.driver_sweep:
        return driver_sweep(records, args.record_dir, args.scale, args.driver_sweep,
                            Path(args.out).with_name("mr_damper_driver_sweep.json"))
    histories = {}
    t0 = time.perf_counter()

    def progress(name, strategy, metrics):  # noqa: ARG001 - the caller's signature
        print(f"  {name} {strategy} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    result = mr.run_mr_damper_benchmark(records, scale=args.scale, record_dir=args.record_dir,
                                        histories=histories, progress=progress)
    sim = sum(res.x.shape[0] * res.dt for key, res in histories.items()
              if isinstance(key, tuple) and len(key) == 2 and key[1] != "uncontrolled" and key[0] in records)
    wall = sum(res.wall_s for key, res in histories.items()
               if isinstance(key, tuple) and len(key) == 2 and key[1] != "uncontrolled" and key[0] in records)
    ref_wall = sum(res.wall_s for key, res in histories.items() if isinstance(key, tuple) and len(key) == 3)
    result["speed"] = {"rths_sim_s": sim, "rths_wall_s": wall, "rths_x_real_time": sim / wall,
                       "ideal_actuator_wall_s": ref_wall, "ideal_actuator_x_real_time": sim / max(ref_wall, 1e-9)}
    normalised = {name: {s: mr.normalised_peak_drift(entry, s) for s in entry if s != "uncontrolled"}
                  for name, entry in result["records"].items()}
    result["normalised_peak_drift"] = normalised
    if args.seeds > 1:
        ctrl = mr.design_actuator_controller("model-based-fffb", 1.0 / mr.RATE_HZ)
        spread = seed_spread(records, args.record_dir, args.scale, args.seeds, ctrl)
        for name, rows in spread.items():
            unc = np.array(result["records"][name]["uncontrolled"]["peak_drift_m"])
            for row in rows:
                a, b = np.array(row["clipped_optimal_shaped"]), np.array(row["clipped_optimal"])
                row["shaped_below_clipped_every_storey"] = bool(np.all(a < b))
                row["shaped_below_clipped_normalised_peak_drift"] = bool(np.max(a / unc) < np.max(b / unc))
        result["seed_spread"] = spread
    # the studies below rerun the shaping pair on the same records against the same baselines
    gms = {name: mr.load_record_by_name(name, args.record_dir).scaled(args.scale) for name in records}
    unc = {name: result["records"][name]["uncontrolled"]["peak_drift_m"] for name in records}
    if args.weights:
        ctrl = mr.design_actuator_controller("model-based-fffb", 1.0 / mr.RATE_HZ)
        done = {(name, law, 1.0): result["records"][name][law] for name in records for law in mr.SHAPING_PAIR}
        sweep = mr.weight_sweep(gms, args.weights, controller=ctrl, uncontrolled=unc, done=done, progress=progress)
        result["weight_sweep"] = sweep
        result["goals"].update(sweep["goals"])
    if args.oil_column:
        done = {(name, law): result["records"][name][law] for name in records for law in mr.SHAPING_PAIR}
        study = mr.oil_column_study(gms, [1.0] + [f for f in args.oil_column if f != 1.0], uncontrolled=unc,
                                    done=done, progress=progress)
        result["oil_column_study"] = study
        for key, goal in study["goals"].items():
            if key != "1":
                result["goals"][f"shaped_below_clipped_normalised_peak_drift_oil_column_x{key}"] = goal
    result["machine"] = {"python": platform.python_version(), "processor": platform.processor(),
                         "note": "2-core machine shared with other engineers: wall times are noisy"}
    print(mr.format_table(result))
    print("normalised peak drift (max over storeys of peak / uncontrolled): "
          + "; ".join(f"{n}: " + ", ".join(f"{s} {v:.3f}" for s, v in d.items() if v is not None)
                      for n, d in normalised.items()))
    if "weight_sweep" in result:
        sw = result["weight_sweep"]
        for name, entry in sw["records"].items():
            print(f"{name} normalised peak drift by q_drift: " + "; ".join(
                f"{a['q_drift']:g}: {a['normalised_peak_drift']:.3f} / {b['normalised_peak_drift']:.3f}"
                for a, b in zip(entry["clipped_optimal"], entry["clipped_optimal_shaped"])) + " (clipped / shaped)")
        print("best weights (both records together): " + ", ".join(
            f"{law} q_drift {b['q_drift']:g} (worst record {b['worst_normalised_peak_drift']:.3f})"
            for law, b in sw["best"].items()))
    if "oil_column_study" in result:
        st = result["oil_column_study"]
        for name, entry in st["records"].items():
            print(f"{name} normalised peak drift (J2_true) by oil column: " + "; ".join(
                f"x{key}: " + " / ".join(f"{m['normalised_peak_drift']:.3f} ({m['J2_true'] or float('nan'):.2f} %)"
                                         for m in (laws[law] for law in mr.SHAPING_PAIR))
                for key, laws in entry.items()) + " (clipped / shaped)")
    print(f"RTHS {result['speed']['rths_x_real_time']:.2f}x real time "
          f"(ideal-actuator reference {result['speed']['ideal_actuator_x_real_time']:.2f}x)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")
    for path in plot_all(result, histories, out.with_suffix("")):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
