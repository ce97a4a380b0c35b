"""Speed of the in-process lockstep benchmark loop at 4096 Hz.

Measures, in one run on one core:
  * a full benchmark run (case 1, built-in El Centro x0.4, pi-lead, noise and quantisation on,
    RK4) as a ratio to real time;
  * the baseline: python-control's ``forced_response`` of the equivalent LTI loop
    (:mod:`rths.analysis.lti`) for the same record;
  * where the time goes: microseconds per call of each component's ``step`` and the loop's own
    overhead.
Target (issue 2): at least 20x faster than real time.  Prints the figures and writes
``bench/results/lockstep_speed.json``.

    python bench/lockstep_speed.py [--seconds S] [--integrator rk4]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import timeit
from pathlib import Path

import numpy as np

from rths.analysis import lti
from rths.controllers import make_controller
from rths.emulator import BENCHMARK_PARAMS
from rths.experiments.vrths import default_setup, run_case
from rths.structures.benchmark import vrths_case
from rths.structures.ground_motion import GroundMotion, elcentro
from rths.structures.integrators import make_integrator

RATE = 4096.0


def per_call_us(fn, n=20000) -> float:
    return timeit.timeit(fn, number=n) / n * 1e6


def component_costs(integrator: str) -> dict:
    dt = 1 / RATE
    case = vrths_case(1)
    num = case.partition.numerical
    integ = make_integrator(integrator, num.M, num.C, num.K, dt)
    integ.reset()
    p = np.array([1.0, 2.0, 3.0])
    r = np.zeros(3)
    setup = default_setup(BENCHMARK_PARAMS, dt, seed=0)
    setup.reset()
    ctrl = make_controller("pi-lead", dt)
    ctrl.reset()
    return {
        "integrator_step_us": per_call_us(lambda: integ.step(p, r)),
        "setup_step_us": per_call_us(lambda: setup.step(1e-4)),
        "controller_step_us": per_call_us(lambda: ctrl.step(1e-4, 0.0, 0.0)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=None, help="truncate the record (default: whole record)")
    ap.add_argument("--integrator", default="rk4")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "lockstep_speed.json"))
    args = ap.parse_args()

    gm = elcentro().scaled(0.4)
    if args.seconds:
        gm = GroundMotion(dt=gm.dt, accel=gm.accel[: int(args.seconds / gm.dt)], name=gm.name, source=gm.source)
    sim_s = gm.duration

    res = run_case(1, "pi-lead", gm, rate_hz=RATE, integrator=args.integrator)
    loop_wall = res.run.wall_s
    steps = res.run.steps

    ag = gm.resampled(RATE).accel
    loop = lti.benchmark_loop(vrths_case(1), BENCHMARK_PARAMS, 1 / RATE)
    t0 = time.perf_counter()
    lti.simulate_loop(loop, ag)
    fr_wall = time.perf_counter() - t0

    costs = component_costs(args.integrator)
    per_step_us = loop_wall / steps * 1e6
    costs["loop_overhead_us"] = per_step_us - sum(costs.values())
    out = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "integrator": args.integrator,
        "rate_hz": RATE,
        "steps": steps,
        "sim_s": sim_s,
        "lockstep_wall_s": loop_wall,
        "lockstep_steps_per_s": steps / loop_wall,
        "lockstep_x_real_time": sim_s / loop_wall,
        "forced_response_wall_s": fr_wall,
        "forced_response_x_real_time": sim_s / fr_wall,
        "lockstep_vs_forced_response": fr_wall / loop_wall,
        "per_step_us": per_step_us,
        "breakdown_us": costs,
        "target_x_real_time": 20.0,
        "J2_pct": res.criteria["J2"],
    }
    print(f"lockstep: {steps} steps ({sim_s:.1f} s simulated) in {loop_wall:.2f} s = "
          f"{out['lockstep_x_real_time']:.1f}x real time, {per_step_us:.2f} us/step")
    print(f"python-control forced_response of the same LTI loop: {fr_wall:.2f} s = "
          f"{out['forced_response_x_real_time']:.1f}x real time "
          f"(lockstep is {out['lockstep_vs_forced_response']:.2f}x its speed)")
    print("where a step's time goes (us): " + ", ".join(f"{k[:-3]} {v:.2f}" for k, v in costs.items()))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
