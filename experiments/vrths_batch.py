"""The virtual RTHS benchmark for many runs in one batched loop (:func:`rths.sites.loop.batch.run_batched`).

:func:`run_benchmark_batch` is :func:`rths.experiments.vrths.run_case` for a list of runs (a case, a
scaled record, a transfer-system plant and a noise seed each) that share one designed controller,
one rate and one integrator: the same numerical substructures, setups, reference responses and
criteria, built once per case and per plant and stepped together.  Each run's criteria equal those
of its own ``run_case`` to round-off; :func:`batch_support` says when a controller and a setup can
go this way (otherwise run them one by one).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from rths.controllers.base import Controller
from rths.emulator import BENCHMARK_PARAMS
from rths.experiments.vrths import CaseResult
from rths.structures.benchmark import reference_response

__all__ = ["BenchmarkRun", "BatchOutcome", "run_benchmark_batch", "batch_support"]


@dataclass(frozen=True, eq=False)
class BenchmarkRun:
    """One run of the benchmark: case 1..4, the scaled record, the plant and the noise seed.

    Runs that share a record should share the :class:`~rths.structures.ground_motion.GroundMotion`
    object (it is resampled once).
    """

    case: int
    record: object
    params: object = None
    seed: int = 0


@dataclass
class BatchOutcome:
    """Criteria of every run (in the order given), the kept runs' :class:`CaseResult`, the loop's time."""

    criteria: list
    steps: list
    kept: dict
    wall_s: float
    loop_s: float


def batch_support(controller) -> str | None:
    """None when ``controller`` can run a batch, else why not (a name or a designed controller)."""
    from rths.controllers.base import CONTROLLERS, available
    from rths.controllers.batch import can_batch

    if isinstance(controller, str):
        available()
        cls = CONTROLLERS.get(controller)
        return None if cls is not None and cls.batchable else f"controller {controller!r} has no batched form"
    return None if can_batch(controller) else f"controller {controller.name!r} has no batched form"


def run_benchmark_batch(runs: Sequence[BenchmarkRun], controller: Controller, *, rate_hz: float = 4096.0,
                        integrator: str = "rk4", noise: bool = True, quantize: bool = True,
                        keep: Sequence[int] = (), chunk: int = 8192,
                        progress: Callable[[int, int], None] | None = None) -> BatchOutcome:
    """Run the benchmark runs in one batched loop; their criteria as ``run_case`` gives them.

    Parameters
    ----------
    runs : sequence of BenchmarkRun
    controller : Controller
        One design for every run (copied and batched here; the object is not changed).
    rate_hz, integrator, noise, quantize
        As :func:`rths.experiments.vrths.run_case`.
    keep : sequence of int
        Indices (into ``runs``) whose whole record is kept: ``BatchOutcome.kept[i]`` is a
        :class:`CaseResult` like ``run_case``'s.
    chunk, progress
        As :func:`rths.sites.loop.batch.run_batched`.
    """
    from rths.controllers.batch import batch_controller
    from rths.emulator.batch import BatchSetup
    from rths.emulator.setup import benchmark_setup
    from rths.emulator.transfer_system import LinearTransferSystem
    from rths.sites.loop.batch import run_batched
    from rths.structures.batch import BatchGroundMotion, BatchReference, BatchSubstructure
    from rths.structures.benchmark import vrths_case
    from rths.structures.integrators import make_integrator

    t0 = time.perf_counter()
    if not runs:
        raise ValueError("run_benchmark_batch needs at least one run")
    dt = 1.0 / float(rate_hz)
    nominal = BENCHMARK_PARAMS
    # runs of one case next to each other: they share the integrator's transition matrix
    order = sorted(range(len(runs)), key=lambda i: runs[i].case)
    cases, integrators, ags, records = {}, {}, [], {}
    infl, setups, structures = [], [], []
    ref_cache: dict = {}
    plants: dict = {}
    for i in order:
        run = runs[i]
        if run.case not in cases:
            bc = cases[run.case] = vrths_case(run.case)
            num = bc.partition.numerical
            integrators[run.case] = make_integrator(integrator, num.M, num.C, num.K, dt)
        bc = cases[run.case]
        part = bc.partition
        if id(run.record) not in records:
            records[id(run.record)] = run.record.resampled(rate_hz).accel
        ags.append(records[id(run.record)])
        infl.append(-part.reference.M @ bc.iota)
        params = run.params if run.params is not None else nominal
        if params not in plants:   # the exact discretisation once per plant (a nominal plant serves every case)
            plants[params] = LinearTransferSystem(params, dt)
        setups.append(benchmark_setup(params=params, dt=dt, seed=run.seed, noise=noise, quantize=quantize,
                                      transfer_system=plants[params]))
        key = (run.case, params)
        if key not in ref_cache:
            g = part.Gamma[:, 0]
            num = part.numerical
            ref_cache[key] = (num.M + params.me * np.outer(g, g), num.C + params.ce * np.outer(g, g),
                              num.K + params.ke * np.outer(g, g), -part.reference.M @ bc.iota)
        structures.append(ref_cache[key])
    gamma = cases[runs[order[0]].case].partition.Gamma[:, 0]
    dof = int(np.flatnonzero(gamma)[0])
    gm = BatchGroundMotion(ags)
    numerical = BatchSubstructure([integrators[runs[i].case] for i in order], gm, np.array(infl), dof=dof)
    reference = BatchReference(structures, gm, dt)
    position = {i: p for p, i in enumerate(order)}
    res = run_batched(numerical, BatchSetup(setups), batch_controller(controller, len(runs)),
                      reference=reference, keep=[position[i] for i in keep], chunk=chunk, progress=progress)
    criteria = [res.run_criteria(position[i]) for i in range(len(runs))]
    kept = {}
    for i in keep:
        run, hr = runs[i], res.records[position[i]]
        params = run.params if run.params is not None else nominal
        x_ref = reference_response(cases[run.case], params, records[id(run.record)], dt)[: hr.steps]
        kept[i] = CaseResult(case=run.case, run=hr, x_reference=x_ref, criteria=criteria[i])
    return BatchOutcome(criteria=criteria, steps=[int(res.steps[position[i]]) for i in range(len(runs))],
                        kept=kept, wall_s=time.perf_counter() - t0, loop_s=res.wall_s)
