"""Cost of one step of the emulator's physics and setup (microseconds per call, timeit).

Budgets (issue 2 / emulator brief): ``LinearTransferSystem.step`` about 2 us for one actuator,
``EmulatedSetup.step`` about 4 us for the benchmark (one actuator, noise and quantisation on).
Prints the figures and writes ``bench/results/emulator_step.json``.  Re-run on a quiet machine:
the figures move with the load of the other processes.

    python bench/emulator_step.py [--number N]
"""

from __future__ import annotations

import argparse
import json
import platform
import timeit
from pathlib import Path

import numpy as np

from rths.emulator import BENCHMARK_PARAMS, PHYSICAL_ACTUATOR, LinearTransferSystem, PhysicalTransferSystem, benchmark_setup

DT = 1 / 4096


def per_call_us(fn, number: int) -> float:
    """Best of 5 repeats, microseconds per call."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=20000, help="calls per repeat")
    n = ap.parse_args().number
    lin1 = LinearTransferSystem(BENCHMARK_PARAMS, DT)
    lin3 = LinearTransferSystem([BENCHMARK_PARAMS] * 3, DT)
    phys1 = PhysicalTransferSystem(PHYSICAL_ACTUATOR, DT, substeps=8)
    phys3 = PhysicalTransferSystem([PHYSICAL_ACTUATOR] * 3, DT, substeps=8)
    setup_on = benchmark_setup()
    setup_off = benchmark_setup(noise=False, quantize=False)
    u3 = np.full(3, 1e-4)
    res = {
        "linear_1act_step_us": per_call_us(lambda: lin1.step(1e-4), n),
        "linear_3act_step_us": per_call_us(lambda: lin3.step(u3), n),
        "physical_1act_8sub_step_us": per_call_us(lambda: phys1.step(1e-4), max(n // 20, 100)),
        "physical_3act_8sub_step_us": per_call_us(lambda: phys3.step(u3), max(n // 200, 20)),
        "setup_benchmark_step_us": per_call_us(lambda: setup_on.step(1e-4), n),
        "setup_bare_step_us": per_call_us(lambda: setup_off.step(1e-4), n),
    }
    res["realtime_budget_us"] = DT * 1e6
    res["python"] = platform.python_version()
    res["machine"] = platform.machine()
    for k, v in res.items():
        print(f"{k:32s} {v:.2f}" if isinstance(v, float) else f"{k:32s} {v}")
    out = Path(__file__).parent / "results" / "emulator_step.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
