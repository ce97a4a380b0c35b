"""Multi-actuator control: MIMO model-based FFFB against decentralised SISO control.

Three benchmark actuators on the three floors of a small frame, coupled through it
(:mod:`rths.experiments.multi_actuator`).  In one run: the transfer-matrix identification
(one actuator at a time, 20 s each), both controller designs from that one model, and per
actuator J1, J2, J2_true, J3 of

  * the tracking test of the reference building's floor displacements (El Centro x0.2),
  * the hybrid simulation (numerical floor masses in the loop),
  * the tracking test with the frame softening by its cumulative drift (Phillips & Spencer 2011, §7.1),

the decentralised baseline measured in the same run on the same test and noise sequence; plus a
short check through a virtual CAN bus and the controllers' cost per step.  Goal: MIMO gives a
lower J2_true than decentralised control on every actuator.  Prints the table and writes
``bench/results/multi_actuator.json`` and ``bench/results/multi_actuator_*.png``.

    OPENBLAS_NUM_THREADS=1 nice -n 10 python bench/multi_actuator.py [--duration S] [--seed N]

(One BLAS thread: on a 2-core machine shared with other jobs, a threaded QR of the fit was
100-200 times slower than a single-threaded one.)
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import timeit
from dataclasses import replace
from pathlib import Path

import numpy as np

from rths.experiments.multi_actuator import MultiActuatorTest, format_table, run_can_check, run_multi_actuator_benchmark
from rths.experiments.multi_actuator_plots import save_all

RESULTS = Path(__file__).resolve().parent / "results"


def step_cost_us(controller, n: int = 20000) -> float:
    xd, xm, fm = np.full(3, 1e-3), np.zeros(3), np.zeros(3)
    controller.reset()
    return timeit.timeit(lambda: controller.step(xd, xm, fm), number=n) / n * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="cut the record after S seconds (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(RESULTS / "multi_actuator.json"))
    args = ap.parse_args(argv)
    test = replace(MultiActuatorTest(), duration_s=args.duration, seed=args.seed)
    records: dict = {}
    result = run_multi_actuator_benchmark(test, progress=lambda m: print(f"... {m}", file=sys.stderr, flush=True),
                                          records=records)
    from rths.controllers.base import make_controller

    result["controller_step_us"] = {
        key: step_cost_us(make_controller(name, test.dt, model=records["model"], shaping_hz=test.shaping_hz))
        for key, name in result["controllers"].items()}
    result["can"] = run_can_check(test, records["model"], url="virtual:bench-multi-actuator", duration_s=1.0)
    result["machine"] = {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                         "note": "2-core VM shared with other jobs: timings are noisy"}
    print(format_table(result))
    print(f"closed-loop spectral radius (feedback on the true plant): {result['closed_loop_radius']}; "
          f"with model-based-fffb's default 25 Hz shaping: {result['closed_loop_radius_default_tuning']}")
    print(f"identification: {result['identification']}")
    print(f"controller step: {result['controller_step_us']} us; CAN check: {result['can']}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    for p in save_all(out.with_suffix(""), records, result):
        print(f"wrote {p}")
    print(f"wrote {out}; wall {result['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
