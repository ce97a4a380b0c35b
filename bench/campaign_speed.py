"""Speed of a benchmark campaign: the serial loop, the batched loop and python-control, in one run.

The campaign is the benchmark's own (Silva et al., MSSP 135, 2020): 4 cases x (nominal + 20
perturbed plants), ``model-based-fffb`` designed once from the identified nominal plant, the
benchmark's El Centro record x0.4 (the built-in El Centro 1940 record when
``/work/shared/data/vrths-benchmark`` is absent), RK4 at 4096 Hz, noise and quantisation on.
Measured side by side:

* serial: :func:`rths.experiments.vrths.run_case` run after run (today's loop); with
  ``--serial-runs N`` only N of the 84 runs are timed and the campaign time is extrapolated;
* batched: :func:`rths.experiments.vrths_batch.run_benchmark_batch`, all 84 runs in one loop (building
  the setups and references included);
* python-control: :func:`control.forced_response` of the same loop as one LTI system (the fixed
  design, ``adapt=False``, noise and quantisation off: the loop is then LTI) for one run of the
  same length, as :mod:`rths.analysis.lti` builds the pi-lead loop; it is checked against the
  lockstep loop first.

The criteria of every serially run plant are compared with the batched ones.  Goals (issue 13):
the batched campaign at least 10x faster than the serial one, and at least 5x faster per run than
``forced_response``.  Writes ``bench/results/campaign_speed.json``.

    nice -n 10 python bench/campaign_speed.py [--serial-runs 84] [--seconds S]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = Path("/work/shared/data/vrths-benchmark/elcentro.csv")
RATE = 4096.0
CONTROLLER = "model-based-fffb"


def fffb_loop(case, params, ctrl, dt):
    """The fixed model-based-fffb loop of one case as one python-control LTI system.

    ``u = P x_d + K_LQG (x_m - x_d)``: ``P`` the FIR of the backward-difference feedforward,
    ``K_LQG`` the designed feedback (``LQGFeedback.as_statespace``); structure and plant from
    :mod:`rths.analysis.lti`.  Inputs ``ag0, ag1``; outputs ``x1..x3, xm, fm, u``.
    """
    import control

    from rths.analysis import lti

    plant = control.sample_system(lti.benchmark_plant(params), dt, method="zoh")
    plant = control.ss(plant.A, plant.B, plant.C, plant.D, dt, inputs="u", outputs=["xm", "fm"], name="plant")
    structure = lti.numerical_substructure(case, dt)
    taps = ctrl.ff.taps
    den = [1.0] + [0.0] * (len(taps) - 1)
    ff = control.tf2ss(control.tf(taps, den, dt), inputs="x1", outputs="uff", name="ff")
    err = control.summing_junction(inputs=["xm", "-x1"], output="dev", dt=dt, name="deviation")
    k = ctrl.fb.as_statespace(dt)
    fb = control.ss(k.A, k.B, k.C, k.D, dt, inputs="dev", outputs="ufb", name="fb")
    total = control.summing_junction(inputs=["uff", "ufb"], output="u", dt=dt, name="command")
    return control.interconnect([structure, plant, ff, err, fb, total], inputs=["ag0", "ag1"],
                                outputs=["x1", "x2", "x3", "xm", "fm", "u"], dt=dt)


def forced_response_per_run(record, model, dt, repeats: int = 3) -> dict:
    """Seconds of one ``forced_response`` of the fixed fffb loop (case 1), and its check against
    the lockstep loop with the same design, noise and quantisation off."""
    from rths.analysis import lti
    from rths.controllers.base import design_controller
    from rths.emulator import BENCHMARK_PARAMS
    from rths.experiments.vrths import run_case
    from rths.structures.benchmark import vrths_case

    ctrl = design_controller(CONTROLLER, dt, model=model, options={"adapt": False})
    loop = fffb_loop(vrths_case(1), BENCHMARK_PARAMS, ctrl, dt)
    ag = record.resampled(RATE).accel
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ref = lti.simulate_loop(loop, ag)
        times.append(time.perf_counter() - t0)
    lock = run_case(1, ctrl, record, rate_hz=RATE, noise=False, quantize=False)
    scale = np.max(np.abs(ref["xm"]))
    return {"states": int(loop.nstates), "steps": int(ag.size), "seconds": float(np.median(times)),
            "repeats": repeats, "lockstep_agreement_rel": float(np.max(np.abs(lock.run.xm - ref["xm"])) / scale)}


def compare(serial: list[dict], batched: list[dict]) -> dict:
    """Largest difference per criterion between serial and batched runs: relative, and absolute."""
    out = {}
    for s, b in zip(serial, batched):
        for key, v in s.items():
            w = b.get(key)
            if isinstance(v, bool) or v is None or w is None:
                if v != w:
                    out.setdefault("mismatch", []).append(key)
                continue
            if isinstance(v, float):
                d = abs(v - w)
                e = out.setdefault(key, {"abs": 0.0, "rel": 0.0})
                e["abs"] = max(e["abs"], d)
                e["rel"] = max(e["rel"], d / max(abs(v), 1e-12))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--serial-runs", type=int, default=84,
                    help="runs of the serial loop to time (the campaign's 84: all; fewer: extrapolated)")
    ap.add_argument("--perturbed", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=None, help="keep the first S seconds of the record")
    ap.add_argument("--out", default=str(HERE / "results" / "campaign_speed.json"))
    args = ap.parse_args(argv)

    from rths.controllers.base import design_controller
    from rths.emulator import BENCHMARK_PARAMS, perturbed_set
    from rths.experiments.vrths import identify_nominal, run_case
    from rths.experiments.vrths_batch import BenchmarkRun, run_benchmark_batch
    from rths.structures.ground_motion import elcentro, load_record

    dt = 1.0 / RATE
    record = load_record(DATA) if DATA.is_file() else elcentro()
    name = DATA.stem if DATA.is_file() else "elcentro-builtin"
    if args.seconds:
        record = type(record)(dt=record.dt, accel=record.accel[: int(args.seconds / record.dt)], name=record.name)
    record = record.scaled(0.4)
    t0 = time.perf_counter()
    model = identify_nominal(dt)
    t_identify = time.perf_counter() - t0
    t0 = time.perf_counter()
    ctrl = design_controller(CONTROLLER, dt, model=model)
    t_design = time.perf_counter() - t0
    plants = perturbed_set(BENCHMARK_PARAMS, args.perturbed, 0)
    runs = [BenchmarkRun(case, record, p, s) for case in (1, 2, 3, 4)
            for p, s in [(BENCHMARK_PARAMS, 0)] + [(q, 1 + i) for i, q in enumerate(plants)]]
    load0 = os.getloadavg()

    print(f"batched: {len(runs)} runs in one loop ...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    outcome = run_benchmark_batch(runs, ctrl, rate_hz=RATE)
    t_batch = time.perf_counter() - t0

    n_serial = max(1, min(args.serial_runs, len(runs)))
    # spread the timed serial runs over the cases when only some are run
    pick = sorted(set(np.linspace(0, len(runs) - 1, n_serial).round().astype(int).tolist()))
    print(f"serial: {len(pick)} runs one after another ...", file=sys.stderr, flush=True)
    serial, t_serial_runs = [], 0.0
    for i in pick:
        run = runs[i]
        t0 = time.perf_counter()
        res = run_case(run.case, ctrl, record, rate_hz=RATE, params=run.params, seed=run.seed)
        t_serial_runs += time.perf_counter() - t0
        serial.append(res.criteria)
    serial_per_run = t_serial_runs / len(pick)
    t_serial = serial_per_run * len(runs)

    print("python-control forced_response ...", file=sys.stderr, flush=True)
    fr = forced_response_per_run(record, model, dt)
    load1 = os.getloadavg()
    batched_per_run = t_batch / len(runs)
    diffs = compare(serial, [outcome.criteria[i] for i in pick])
    out = {
        "machine": platform.processor() or platform.machine(), "python": platform.python_version(),
        "cpus": os.cpu_count(), "load_average_start": load0, "load_average_end": load1,
        "campaign": {"controller": CONTROLLER, "record": name, "scale": 0.4, "rate_hz": RATE, "cases": 4,
                     "plants_per_case": 1 + args.perturbed, "runs": len(runs), "steps_per_run": outcome.steps[0]},
        "identify_s": t_identify, "design_s": t_design,
        "serial": {"runs_timed": len(pick), "s_per_run": serial_per_run, "campaign_s": t_serial,
                   "extrapolated": len(pick) < len(runs)},
        "batched": {"campaign_s": t_batch, "loop_s": outcome.loop_s, "s_per_run": batched_per_run,
                    "us_per_step": outcome.loop_s / outcome.steps[0] * 1e6},
        "forced_response": fr,
        "speedup_vs_serial": t_serial / t_batch,
        "per_run_speedup_vs_forced_response": fr["seconds"] / batched_per_run,
        "goals": {"vs_serial": 10.0, "vs_forced_response": 5.0},
        "criteria_serial_vs_batched": diffs,
    }
    print(f"campaign of {len(runs)} runs x {outcome.steps[0]} steps ({name} x0.4, {CONTROLLER}, 4096 Hz)")
    print(f"  serial loop:   {serial_per_run:.2f} s/run -> {t_serial:.0f} s"
          + (f" (extrapolated from {len(pick)} runs)" if len(pick) < len(runs) else ""))
    print(f"  batched loop:  {t_batch:.1f} s ({batched_per_run:.3f} s/run, {out['batched']['us_per_step']:.0f} us "
          f"per step of all {len(runs)} runs): {out['speedup_vs_serial']:.1f}x the serial loop (goal 10x)")
    print(f"  forced_response of the fixed loop ({fr['states']} states): {fr['seconds']:.2f} s/run: the batched loop "
          f"is {out['per_run_speedup_vs_forced_response']:.1f}x faster per run (goal 5x)")
    worst = max((v["rel"] for k, v in diffs.items() if k != "mismatch"), default=0.0)
    print(f"  criteria, serial vs batched: largest relative difference {worst:.1e}"
          + (f"; MISMATCH in {diffs['mismatch']}" if "mismatch" in diffs else ""))
    print(f"  load average {load0[0]:.1f} -> {load1[0]:.1f} on {os.cpu_count()} cores")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
