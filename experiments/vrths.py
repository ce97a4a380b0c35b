"""The virtual RTHS benchmark (Silva et al. 2020) run in process, in lockstep.

One *case* is one of the four partitioned structures of the benchmark (Silva et al. 2020, §2) under one ground motion,
with one controller and one transfer-system plant (nominal or perturbed).  :func:`run_case` runs
it and evaluates J1-J9; :func:`run_benchmark` runs the cases, the perturbed plants, and builds
the JSON summary of ``rths benchmark vrths``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rths.analysis.criteria import CRITERIA
from rths.controllers.base import Controller, design_controller, make_controller
from rths.emulator import BENCHMARK_PARAMS
from rths.sites.loop.hybrid import HybridResult, run_hybrid
from rths.sites.loop.local import LocalSite
from rths.structures.benchmark import reference_response
from rths.structures.substructure import IntegratedSubstructure


@dataclass
class CaseResult:
    """One benchmark run: the lockstep record, the reference response and the criteria."""

    case: int
    run: HybridResult
    x_reference: np.ndarray
    criteria: dict

    @property
    def void(self) -> bool:
        return self.run.void


def default_setup(params, dt: float, seed: int, noise: bool = True, quantize: bool = True):
    """The in-process emulated benchmark setup (D/A, plant, sensors, A/D)."""
    from rths.emulator.setup import benchmark_setup

    return benchmark_setup(params=params, dt=dt, seed=seed, noise=noise, quantize=quantize)


def run_case(case: int, controller: Controller | str, record, *, rate_hz: float = 4096.0,
             integrator: str = "rk4", params=None, seed: int = 0, noise: bool = True,
             quantize: bool = True, setup=None, progress: Callable | None = None,
             numerical: Callable | None = None) -> CaseResult:
    """Run benchmark case ``case`` (1-4) and evaluate it.

    Parameters
    ----------
    case : int
        Benchmark case 1..4 (Silva et al. 2020).
    controller : Controller or str
        A designed controller (reset here) or a registered name.
    record : GroundMotion
        Ground motion, already scaled; resampled here to ``rate_hz`` by linear interpolation.
    params : ServoHydraulicParams, optional
        Transfer-system plant; the benchmark's nominal code values by default.
    setup : rths.seams.ExperimentalSetup, optional
        Replaces the in-process emulated setup (e.g. a CAN setup); ``params`` still defines the
        specimen used for the reference response.
    numerical : callable, optional
        ``numerical(case, ag, dt, params) -> NumericalSubstructure`` replaces the built-in model
        of the case's numerical substructure (e.g. an OpenSees model of it); ``integrator`` is
        then the factory's business.
    """
    from rths.structures.benchmark import vrths_case
    from rths.structures.integrators import make_integrator

    dt = 1.0 / float(rate_hz)
    bc = vrths_case(case)
    params = params if params is not None else BENCHMARK_PARAMS
    ag = record.resampled(rate_hz).accel
    part = bc.partition
    load = np.outer(ag, -part.reference.M @ bc.iota)
    num = part.numerical
    if isinstance(controller, str):
        controller = make_controller(controller, dt)
    if setup is None:
        setup = default_setup(params, dt, seed, noise=noise, quantize=quantize)
    if numerical is None:
        substructure = IntegratedSubstructure(make_integrator(integrator, num.M, num.C, num.K, dt), load, part.Gamma)
    else:
        substructure = numerical(case, ag, dt, params)
    run = run_hybrid(substructure, LocalSite(controller, setup), progress=progress)
    x_ref = reference_response(bc, params, ag, dt)[: run.steps]
    err = run.sensor_error
    if err is None and not run.void:  # the truth is behind the CAN wire: the setup may replay its noise
        err = setup.ideal_sensor_error(run.xd)
    return CaseResult(case=case, run=run, x_reference=x_ref, criteria=run.criteria(x_ref, err))


def identify_nominal(dt: float, seed: int = 12345):
    """Identify the nominal emulated benchmark plant (with its sensor noise) for model-based design
    (the ``identify`` of :func:`rths.controllers.base.design_controller` for the benchmark)."""
    from rths.sites.lab.identification import identify_benchmark_plant

    return identify_benchmark_plant(dt=dt, seed=seed)


def _stats(values: list[float], with_min: bool = False) -> dict:
    """Mean and max (and min) of the values that exist; None where none does."""
    arr = np.array([v for v in values if v is not None], dtype=float)
    keys = ("mean", "min", "max") if with_min else ("mean", "max")
    if arr.size == 0:
        return dict.fromkeys(keys)
    out = {"mean": float(arr.mean()), "max": float(arr.max())}
    if with_min:
        out["min"] = float(arr.min())
    return {k: out[k] for k in keys}


def run_benchmark(controller: str, record, *, record_name: str, scale: float, cases=(1, 2, 3, 4),
                  perturbed: int = 0, seed: int = 0, rate_hz: float = 4096.0, integrator: str = "rk4",
                  model=None, options: dict | None = None, setup_factory: Callable | None = None,
                  progress: Callable | None = None, nominal_results: dict | None = None,
                  numerical: Callable | None = None, batch: bool | None = None) -> dict:
    """Run ``rths benchmark vrths`` and return its JSON summary.

    One controller design serves every case and every perturbed plant: robustness to the
    perturbation is part of the test.  ``setup_factory(params, dt, seed)`` replaces the in-process
    emulated setup (used for ``--bus``).  ``nominal_results``, when given, receives the nominal
    :class:`CaseResult` of every case (for plots).  ``batch`` runs every case and plant in one
    batched loop (:mod:`rths.experiments.vrths_batch`; the criteria equal the serial runs' to
    round-off); by default it does when there are perturbed plants, the setup is the in-process
    emulation and the controller has a batched form, and otherwise runs them one by one.
    """
    from rths.emulator import perturbed_set

    dt = 1.0 / float(rate_hz)
    nominal = BENCHMARK_PARAMS
    ctrl = design_controller(controller, dt, model=model, options=options, identify=identify_nominal)
    scaled = record.scaled(scale)
    out = {"controller": controller, "options": dict(options or {}), "record": record_name, "scale": scale, "rate_hz": rate_hz,
           "integrator": integrator, "seed": seed, "cases": {}}
    t0 = time.perf_counter()
    sim_s = 0.0
    plants = perturbed_set(nominal, perturbed, seed) if perturbed else []
    runs = [(nominal, seed)] + [(p, seed + 1 + i) for i, p in enumerate(plants)]
    batched = None
    if (bool(perturbed) if batch is None else batch) and setup_factory is None and numerical is None:
        batched = _run_batched(ctrl, scaled, cases, runs, rate_hz, integrator, nominal_results is not None)
    for case in cases:
        results = []
        for i, (params, run_seed) in enumerate(runs):
            if batched is not None:
                crit, steps, res = batched[case][i]
            else:
                setup = setup_factory(params, dt, run_seed) if setup_factory else None
                res = run_case(case, ctrl, scaled, rate_hz=rate_hz, integrator=integrator,
                               params=params, seed=run_seed, setup=setup, numerical=numerical)
                crit, steps = res.criteria, res.run.steps
            sim_s += steps * dt
            results.append(crit)
            if i == 0 and nominal_results is not None:
                nominal_results[case] = res
            if progress is not None:
                progress(case, i, len(runs), crit)
        entry = {"nominal": results[0]}
        if plants:
            pert = results[1:]
            entry["perturbed"] = {"runs": len(pert), "void": int(sum(bool(r["void"]) for r in pert))}
            for key in CRITERIA + ("peak_force_N",):
                entry["perturbed"][key] = _stats([r.get(key) for r in pert], with_min=key == "J1_signed")
        out["cases"][str(case)] = entry
    out["wall_s"] = time.perf_counter() - t0
    out["sim_s"] = sim_s
    return out


def _run_batched(ctrl, record, cases, runs, rate_hz, integrator, keep_nominal: bool):
    """Every case and plant of :func:`run_benchmark` in one batched loop: ``{case: [(criteria,
    steps, CaseResult or None)]}``, or None when the controller has no batched form."""
    from rths.experiments.vrths_batch import BenchmarkRun, batch_support, run_benchmark_batch

    if batch_support(ctrl) is not None:
        return None
    specs = [BenchmarkRun(case, record, params, run_seed) for case in cases for params, run_seed in runs]
    keep = [j * len(runs) for j in range(len(cases))] if keep_nominal else []
    out = run_benchmark_batch(specs, ctrl, rate_hz=rate_hz, integrator=integrator, keep=keep)
    return {case: [(out.criteria[j * len(runs) + i], out.steps[j * len(runs) + i], out.kept.get(j * len(runs) + i))
                   for i in range(len(runs))] for j, case in enumerate(cases)}
