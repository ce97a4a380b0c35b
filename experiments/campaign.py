"""Campaigns: many benchmark runs from one file, in batches, on Dask.

A controller is judged on campaigns: the virtual RTHS benchmark's 4 cases x (nominal + 20
perturbed plants) (Silva, Gomez, Maghareh, Dyke & Spencer, MSSP 135, 2020), then its 3 records,
then parameter studies.  A *campaign file* (TOML) names the axes; every combination is a run::

    [campaign]
    name = "fffb-rates"
    records_dir = "/work/shared/data/vrths-benchmark"   # where record files are (relative: to this file)
    model = "identify"          # or an identified model file (`rths identify --out`)
    batch_size = 84             # runs per task, at most

    [axes]
    records = ["elcentro.csv"]  # "elcentro": the built-in El Centro 1940; else a file (.csv, .AT2)
    scales = [0.4]
    cases = [1, 2, 3, 4]
    perturbed = 20              # perturbed plants per case, besides the nominal one
    seeds = [0]
    rates_hz = [4096]
    integrators = ["rk4"]
    controllers = ["pi-lead", {name = "model-based-fffb", label = "fffb-fixed", options = {adapt = false}},
                   {name = "model-based-fffb", sweep = {adapt_rate = [1e-3, 4e-3]}}]
    # or ["all"]: every single-actuator controller

The file is read and validated by :mod:`rths.config.campaign` (:func:`load_campaign`).  Runs are
grouped into *tasks*: runs of one controller design, rate and integrator, at most
``batch_size`` of them, in a fixed order; a task is one batched loop
(:func:`rths.experiments.vrths_batch.run_benchmark_batch`) when the controller has a batched form, else
its runs one after another.  The tasks, hence the results, depend on the file only: the same file
gives the same numbers on one worker, on N workers and on a cluster of the same kind of machine.
:func:`execute` runs them on a ``dask.distributed`` cluster (a ``LocalCluster`` on 127.0.0.1 by
default, or the scheduler at an address) and gathers one result per run; a run that fails is
recorded with its error, a void run with its reason.

Each run's randomness is its own, as in ``rths benchmark vrths``: the perturbed plants are
``perturbed_set(nominal, perturbed, seed)``, the noise seed is ``seed`` for the nominal plant and
``seed + i`` for perturbed plant ``i``.
"""

from __future__ import annotations

import inspect
import itertools
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rths.config.campaign import BUILTIN_RECORDS, Campaign, load_campaign, parse_campaign, record_path, variants
from rths.errors import UserError

__all__ = ["Campaign", "load_campaign", "parse_campaign", "expand", "make_tasks", "run_task", "execute",
           "summarise", "markdown_table", "CRITERIA_COLUMNS"]

#: the criteria a campaign reports for every run (as ``rths benchmark vrths``)
CRITERIA_COLUMNS = ("J1", "J1_signed", "J2", "J2_true", "J2_floor", "J3", "J4", "J5", "J6", "J7", "J8", "J9",
                    "peak_force_N")
#: identity fields of a run, in the order of the results
IDENTITY = ("run", "controller", "name", "options", "record", "scale", "case", "plant", "seed", "rate_hz",
            "integrator")


# ---------------------------------------------------------------------------------------------
# runs and tasks
# ---------------------------------------------------------------------------------------------
def _record_label(name: str) -> str:
    return Path(name).stem if name not in BUILTIN_RECORDS else name


def expand(c: Campaign) -> list[dict]:
    """Every run of the campaign, in the order of its results: its identity fields."""
    runs = []
    ax = c.axes
    for var, rate, integ, rec, scale, seed in itertools.product(variants(c), ax.rates_hz, ax.integrators,
                                                                ax.records, ax.scales, ax.seeds):
        for case in ax.cases:
            for plant in range(ax.perturbed + 1):
                runs.append({"run": len(runs), "controller": var["label"], "name": var["name"],
                             "options": var["options"], "record": _record_label(rec), "record_file": rec,
                             "scale": scale, "case": case, "plant": plant, "seed": seed, "rate_hz": rate,
                             "integrator": integ, "model": var["model"]})
    return runs


def _per_case(name: str) -> bool:
    """A controller whose design takes the case's numerical substructure (efc's ``k_pd``)."""
    from rths.controllers.base import CONTROLLERS

    return "k_pd" in inspect.signature(CONTROLLERS[name].__init__).parameters


@dataclass
class Task:
    """Runs of one design, rate and integrator, executed together (one batched loop if it can)."""

    index: int
    controller: dict
    rate_hz: float
    integrator: str
    runs: list
    records: dict = field(default_factory=dict)    # record file -> GroundMotion (unscaled)
    model: Any = None
    perturbed: int = 0


def make_tasks(c: Campaign, runs: list[dict]) -> list[Task]:
    """Group the runs into tasks of at most ``campaign.batch_size`` (the file alone decides)."""
    groups: dict[tuple, list[dict]] = {}
    for run in runs:
        key = (run["controller"], run["rate_hz"], run["integrator"])
        if _per_case(run["name"]) and "k_pd" not in run["options"]:
            key += (run["case"],)
        groups.setdefault(key, []).append(run)
    tasks = []
    size = c.campaign.batch_size
    for members in groups.values():
        for i in range(0, len(members), size):
            part = members[i:i + size]
            first = part[0]
            tasks.append(Task(index=len(tasks), controller={"label": first["controller"], "name": first["name"],
                                                             "options": first["options"], "model": first["model"]},
                              rate_hz=first["rate_hz"], integrator=first["integrator"], runs=part,
                              perturbed=c.axes.perturbed))
    return tasks


def _needs_model(name: str) -> bool:
    from rths.controllers.base import CONTROLLERS

    return bool(CONTROLLERS[name].needs_model)


def prepare(c: Campaign, tasks: list[Task], log: Callable[[str], None] = lambda m: None) -> None:
    """Load the records and the models the tasks need (here, once), and hand them to the tasks."""
    from rths.experiments.vrths import identify_nominal
    from rths.identification.siso import IdentifiedModel
    from rths.structures.ground_motion import load_record

    records = {}
    for rec in c.axes.records:
        try:
            records[rec] = load_record(rec if rec in BUILTIN_RECORDS else record_path(c, rec))
        except (OSError, ValueError) as exc:
            raise UserError(f"{c.source}: axes.records: {rec}: {exc}") from None
    models: dict = {}
    for task in tasks:
        task.records = {run["record_file"]: records[run["record_file"]] for run in task.runs}
        name, file = task.controller["name"], task.controller["model"] or (
            None if c.campaign.model == "identify" else c.campaign.model)
        if not _needs_model(name):
            continue
        key = ("file", str(c.path(file))) if file else ("identify", task.rate_hz)
        if key not in models:
            if file:
                models[key] = IdentifiedModel.load(str(c.path(file)))
            else:
                log(f"identifying the nominal plant at {task.rate_hz:g} Hz ...")
                models[key] = identify_nominal(1.0 / task.rate_hz)
        task.model = models[key]


# ---------------------------------------------------------------------------------------------
# a task, on a worker
# ---------------------------------------------------------------------------------------------
_DESIGNS: dict = {}   # per worker process: a design serves every task of its controller


def _design(task: Task, case: int):
    from rths.controllers.base import design_controller
    from rths.controllers.efc import pseudo_dynamic_stiffness
    from rths.structures.benchmark import vrths_case

    dt = 1.0 / task.rate_hz
    ctl = task.controller
    options = dict(ctl["options"])
    if _per_case(ctl["name"]) and "k_pd" not in options:
        part = vrths_case(case).partition
        num = part.numerical
        options["k_pd"] = pseudo_dynamic_stiffness(num.M, num.C, num.K, part.Gamma, dt)
    model = task.model
    key = (ctl["name"], json.dumps(options, sort_keys=True, default=str), task.rate_hz,
           None if model is None else json.dumps([model.num, model.den, model.delay_s], default=str))
    if key not in _DESIGNS:
        _DESIGNS[key] = design_controller(ctl["name"], dt, model=model, options=options)
    return _DESIGNS[key]


def _failed(run: dict, error: str) -> dict:
    out = {k: run[k] for k in IDENTITY}
    out.update(dict.fromkeys(CRITERIA_COLUMNS), void=None, steps=0, error=error)
    return out


def _done(run: dict, crit: dict, steps: int) -> dict:
    out = {k: run[k] for k in IDENTITY}
    out.update({k: crit.get(k) for k in CRITERIA_COLUMNS}, void=bool(crit["void"]), steps=int(steps), error=None)
    if crit["void"]:
        out["void_reason"] = crit.get("void_reason")
    return out


def run_task(task: Task) -> dict:
    """Run one task; every run's result (criteria, or its error), and how the task ran."""
    from rths.emulator import BENCHMARK_PARAMS, perturbed_set
    from rths.experiments.vrths import run_case
    from rths.experiments.vrths_batch import BenchmarkRun, batch_support, run_benchmark_batch

    t0 = time.perf_counter()
    try:
        ctrl = _design(task, task.runs[0]["case"])
    except Exception as exc:  # noqa: BLE001 - a controller that cannot be designed fails its runs, not the campaign
        return {"task": task.index, "results": [_failed(r, f"design failed: {type(exc).__name__}: {exc}")
                                                for r in task.runs],
                "batched": False, "wall_s": time.perf_counter() - t0}
    scaled, plants = {}, {}
    specs = []
    for run in task.runs:
        key = (run["record_file"], run["scale"])
        if key not in scaled:
            scaled[key] = task.records[run["record_file"]].scaled(run["scale"])
        if run["seed"] not in plants:
            plants[run["seed"]] = perturbed_set(BENCHMARK_PARAMS, task.perturbed, run["seed"])
        i = run["plant"]
        params = BENCHMARK_PARAMS if i == 0 else plants[run["seed"]][i - 1]
        specs.append(BenchmarkRun(run["case"], scaled[key], params, run["seed"] + i))
    note = None
    if batch_support(ctrl) is None:
        try:
            out = run_benchmark_batch(specs, ctrl, rate_hz=task.rate_hz, integrator=task.integrator)
            results = [_done(r, c, s) for r, c, s in zip(task.runs, out.criteria, out.steps)]
            return {"task": task.index, "results": results, "batched": True, "wall_s": time.perf_counter() - t0}
        except Exception as exc:  # noqa: BLE001 - keep every run: one by one, each with its own error if it has one
            note = f"batched loop failed ({type(exc).__name__}: {exc}); its runs ran one by one"
    results = []
    for run, spec in zip(task.runs, specs):
        try:
            res = run_case(spec.case, ctrl, spec.record, rate_hz=task.rate_hz, integrator=task.integrator,
                           params=spec.params, seed=spec.seed)
            results.append(_done(run, res.criteria, res.run.steps))
        except Exception as exc:  # noqa: BLE001 - any failure here is reported, not raised
            results.append(_failed(run, f"{type(exc).__name__}: {exc}"))
    out = {"task": task.index, "results": results, "batched": False, "wall_s": time.perf_counter() - t0}
    if note:
        out["note"] = note
    return out


# ---------------------------------------------------------------------------------------------
# execution
# ---------------------------------------------------------------------------------------------
def local_cluster(workers: int):
    """A ``LocalCluster`` of ``workers`` single-threaded worker processes, everything on 127.0.0.1
    (scheduler, workers and dashboard: the dashboard's default listens on every interface)."""
    import logging

    from distributed import LocalCluster

    for name in ("distributed", "bokeh", "tornado"):   # the cluster's own chatter (INFO) is not ours to show
        logging.getLogger(name).setLevel(logging.ERROR)
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)


def execute(c: Campaign, *, workers: int | None = None, scheduler: str | None = None,
            progress: Callable[[int, int], None] | None = None,
            log: Callable[[str], None] = lambda m: None) -> dict:
    """Run the campaign; the results of every run (in :func:`expand`'s order) and the execution.

    Parameters
    ----------
    workers : int, optional
        Worker processes of a ``LocalCluster`` on 127.0.0.1 (default: one per core); 0 runs the
        tasks in this process, without Dask.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) instead of a local cluster; its
        workers need rths installed (the same version).
    progress : callable, optional
        ``progress(runs_done, runs_total)`` as tasks finish.
    log : callable, optional
        Receives one-line notes (the dashboard's address, identification).
    """
    import os

    runs = expand(c)
    tasks = make_tasks(c, runs)
    prepare(c, tasks, log)
    t0 = time.perf_counter()
    done = 0
    outcomes: dict[int, dict] = {}

    def finished(task: Task, outcome: dict) -> None:
        nonlocal done
        outcomes[task.index] = outcome
        done += len(task.runs)
        if progress is not None:
            progress(done, len(runs))

    where: dict = {}
    if workers == 0 and scheduler is None:
        where = {"workers": 0, "in_process": True}
        for task in tasks:
            finished(task, run_task(task))
    else:
        from distributed import Client, as_completed

        cluster = None
        if scheduler is None:
            workers = workers or os.cpu_count() or 1
            cluster = local_cluster(workers)
            client = Client(cluster)
            where = {"workers": workers, "scheduler": "LocalCluster on 127.0.0.1"}
        else:
            try:
                client = Client(scheduler, timeout="5s")
            except OSError as exc:   # nothing answers there: the user's address, not a bug
                raise UserError(f"--scheduler {scheduler}: no Dask scheduler answered ({exc}); start one with "
                                "`dask scheduler`, or drop --scheduler to run on this machine") from None
            where = {"scheduler": scheduler, "workers": len(client.scheduler_info().get("workers", {}))}
        try:
            log(f"dask dashboard: {client.dashboard_link}")
            futures = {client.submit(run_task, task, key=f"rths-campaign-task-{task.index}-{time.time_ns()}",
                                     pure=False): task for task in tasks}
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    outcome = fut.result()
                except Exception as exc:  # noqa: BLE001 - a worker died, a task could not be shipped: its runs are recorded
                    outcome = {"task": task.index, "batched": False, "wall_s": None,
                               "results": [_failed(r, f"task failed: {type(exc).__name__}: {exc}") for r in task.runs]}
                finished(task, outcome)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    wall = time.perf_counter() - t0
    by_run = {}
    for outcome in outcomes.values():
        for res in outcome["results"]:
            by_run[res["run"]] = res
    results = [by_run.get(r["run"]) or _failed(r, "lost: no result came back") for r in runs]
    return {
        "campaign": {"name": c.campaign.name, "file": c.source, "batch_size": c.campaign.batch_size,
                     "axes": c.axes.model_dump(), "runs": len(runs), "tasks": len(tasks)},
        "execution": {**where, "wall_s": wall,
                      "tasks": [{"task": t.index, "controller": t.controller["label"], "runs": len(t.runs),
                                 **{k: outcomes[t.index].get(k) for k in ("batched", "wall_s", "note")
                                    if k in outcomes[t.index]}} for t in tasks]},
        "runs": results,
        "table": summarise(results),
    }


# ---------------------------------------------------------------------------------------------
# the table
# ---------------------------------------------------------------------------------------------
def summarise(results: list[dict]) -> list[dict]:
    """One row per controller, record, scale, seed, rate and integrator: the worst values over the
    cases, for the nominal plants and for the perturbed ones (as ``bench/controller_comparison.py``)."""
    rows: dict[tuple, dict] = {}
    for r in results:
        key = (r["controller"], r["record"], r["scale"], r["seed"], r["rate_hz"], r["integrator"])
        rows.setdefault(key, {"nominal": [], "perturbed": []})["nominal" if r["plant"] == 0 else "perturbed"].append(r)
    out = []
    for key, parts in rows.items():
        row = dict(zip(("controller", "record", "scale", "seed", "rate_hz", "integrator"), key))
        for kind, members in parts.items():
            ok = [m for m in members if m["error"] is None and not m["void"]]

            def worst(k, f=max, ok=ok):
                vals = [m[k] for m in ok if m[k] is not None and math.isfinite(m[k])]
                return f(vals) if vals else None

            row[kind] = {"runs": len(members), "void": sum(bool(m["void"]) for m in members),
                         "errors": sum(m["error"] is not None for m in members),
                         "J1_max": worst("J1"), "J1_signed_min": worst("J1_signed", min),
                         "J1_signed_max": worst("J1_signed"), "J2_max": worst("J2"), "J2_true_max": worst("J2_true"),
                         "J2_floor_max": worst("J2_floor"), "J4_max": worst("J4")}
        out.append(row)
    return out


def markdown_table(table: list[dict]) -> str:
    """The summary as a Markdown table (J1, J1_signed in ms; J2, J2_true, J4 in %)."""
    def f(v):
        return "-" if v is None else f"{v:.2f}"

    def rng(b):
        return "-" if b.get("J1_signed_min") is None else f"{b['J1_signed_min']:+.2f}..{b['J1_signed_max']:+.2f}"

    def count(b):
        if not b["runs"]:
            return "-"
        return f"{b['void']}/{b['runs']}" + (f" ({b['errors']} failed)" if b["errors"] else "")

    lines = ["| controller | record | void nom | J1 nom | J1_signed nom | J2 nom | J2_true nom | J4 nom | void pert "
             "| J1 pert | J1_signed pert | J2_true pert | J4 pert |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    empty = {"runs": 0, "void": 0, "errors": 0}
    for row in table:
        n, p = row.get("nominal") or empty, row.get("perturbed") or empty
        rec = row["record"] + (f" x{row['scale']:g}" if row["scale"] != 0.4 else "")
        lines.append(f"| {row['controller']} | {rec} | {count(n)} | {f(n.get('J1_max'))} | {rng(n)} | {f(n.get('J2_max'))} | "
                     f"{f(n.get('J2_true_max'))} | {f(n.get('J4_max'))} | {count(p)} | {f(p.get('J1_max'))} | {rng(p)} | "
                     f"{f(p.get('J2_true_max'))} | {f(p.get('J4_max'))} |")
    return "\n".join(lines) + "\n"
