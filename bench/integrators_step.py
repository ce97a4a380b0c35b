"""Cost of one integrator step (microseconds per call, timeit), every scheme.

Budget (integrators brief): ``step`` for the 3-DOF benchmark structure about 3 us or less (the
whole 4096 Hz lockstep step has about 10 us in Python).  Each step is one small matrix-vector
product with the precomputed transition matrix.  Prints the figures and writes
``bench/results/integrators_step.json``.  Re-run on a quiet machine: the figures move with the
load of the other processes.

    python bench/integrators_step.py [--number N]
"""

from __future__ import annotations

import argparse
import json
import platform
import timeit
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from rths.structures.integrators import INTEGRATORS, make_integrator

DT = 1 / 4096
KR = np.array([[26054883.879604, -23133938.877108, 5937035.463339],
               [-23133938.877108, 32560774.18638, -14419970.777237],
               [5937035.463339, -14419970.777237, 9267275.506224]])


def benchmark_structure(m: float = 1000.0, zeta: float = 0.05):
    """Benchmark case 1 (Silva et al. 2020): Mr = m I, modal damping zeta."""
    M = m * np.eye(3)
    w2, Phi = sla.eigh(KR, M)
    Pinv = Phi.T @ M
    return M, Pinv.T @ np.diag(2 * zeta * np.sqrt(w2)) @ Pinv, KR


def per_call_us(fn, number: int) -> float:
    """Best of 5 repeats, microseconds per call."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=20000, help="calls per repeat")
    number = ap.parse_args().number
    M, C, K = benchmark_structure()
    p, r = np.array([1.0, 2.0, 3.0]), np.array([10.0, 0.0, 0.0])
    results = {}
    for name in INTEGRATORS:
        it = make_integrator(name, M, C, K, DT)
        it.reset()
        results[name] = round(per_call_us(lambda: it.step(p, r), number), 3)  # noqa: B023 - called within this iteration
        print(f"{name:18s} {results[name]:6.2f} us/step   state {it.transition_matrix.shape}")
    out = {"dt_s": DT, "ndof": 3, "us_per_step": results, "number": number,
           "python": platform.python_version(), "numpy": np.__version__,
           "machine": platform.machine(),
           "note": "best of 5 repeats; re-run on a quiet machine"}
    path = Path(__file__).resolve().parent / "results" / "integrators_step.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
