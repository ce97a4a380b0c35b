"""The nonlinear OpenSees example end to end, with its force-displacement loops.

Runs ``examples/opensees_steel_frame.toml`` (a three-storey steel moment frame with Steel02 fibre
columns in OpenSees, a first-storey specimen behind the emulated benchmark actuator, pi-lead,
El Centro x0.7 at 1024 Hz) through :func:`rths.sites.loop.hybrid.run_hybrid` in lockstep, as
``rths run --lockstep`` does, and records per step:

- the storey shear of the frame's first-storey columns (OpenSees ``eleForce``) against the
  first-storey drift: the Steel02 hysteresis of the numerical substructure;
- the measured actuator force against the measured displacement: the experimental substructure;
- the wall time of each OpenSees step, against the 977 us of a 1024 Hz real-time step.

Prints the figures and writes ``bench/results/opensees_steel_frame.json`` and
``bench/results/opensees_steel_frame_loops.png``.  Run it with ``nice -n 10`` on a shared machine;
the timings move with the load of the other processes.

    python bench/opensees_steel_frame.py [--seconds S]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np

from rths.analysis.criteria import nrms, tracking_delay
from rths.analysis.plots import save_figure
from rths.controllers import make_controller
from rths.emulator import BENCHMARK_PARAMS
from rths.emulator.setup import benchmark_setup
from rths.sites.loop.hybrid import run_hybrid
from rths.sites.loop.local import LocalSite
from rths.structures.ground_motion import load_record
from rths.structures.opensees import import_opensees
from rths.structures.opensees_spec import opensees_substructure

ROOT = Path(__file__).resolve().parents[1]
DEFINITION = ROOT / "examples" / "opensees_steel_frame.toml"
FIRST_STOREY_COLUMNS = (1, 2)   # element tags in the example script


class StoreyShear:
    """The numerical substructure, plus the first-storey shear and the cost of every step."""

    def __init__(self, sub, ops) -> None:
        self.sub, self.ops = sub, ops
        self.dt, self.n_steps, self.n_actuators, self.aux = sub.dt, sub.n_steps, sub.n_actuators, None
        self.shear: list[float] = []
        self.step_us: list[float] = []

    @property
    def response(self):
        return self.sub.response

    def _shear(self) -> float:
        # eleForce: the element's resisting forces in global axes; entry 3 is the top node's x
        return sum(self.ops.eleForce(tag)[3] for tag in FIRST_STOREY_COLUMNS)

    def reset(self):
        trial = self.sub.reset()
        self.shear, self.step_us = [self._shear()], []
        return trial

    def step(self, k, r):
        t0 = time.perf_counter()
        trial = self.sub.step(k, r)
        self.step_us.append((time.perf_counter() - t0) * 1e6)
        self.shear.append(self._shear())
        return trial


def run(seconds: float | None):
    definition = tomllib.loads(DEFINITION.read_text())
    rate = float(definition["test"]["rate_hz"])
    dt = 1.0 / rate
    record = load_record(definition["record"]["name"]).scaled(definition["record"]["scale"])
    specimen = definition["experimental"]["specimen"]
    n_steps = None if seconds is None else int(seconds * rate)
    sub = opensees_substructure(definition["structure"], DEFINITION.parent, record, dt,
                                interface_mass=specimen["me"], n_steps=n_steps)
    numerical = StoreyShear(sub, import_opensees())
    setup = benchmark_setup(params=replace(BENCHMARK_PARAMS, **specimen), dt=dt, seed=0)
    site = LocalSite(make_controller(definition["controller"]["name"], dt), setup)
    try:
        result = run_hybrid(numerical, site)
    finally:
        sub.close()
    return definition, result, numerical


def loop_area(x: np.ndarray, f: np.ndarray) -> float:
    """Energy dissipated around a force-displacement path: the integral of f dx (J)."""
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))


def plot(result, numerical, path: Path) -> None:
    from matplotlib.figure import Figure

    drift = result.x_hybrid[:, 0]                   # floor 1 against the ground: storey drift
    shear = np.array(numerical.shear[:result.steps])
    t = result.t
    fig = Figure(figsize=(11.0, 7.5), constrained_layout=True)
    (a, b), (c, d) = fig.subplots(2, 2)
    a.plot(drift * 1e3, shear / 1e3, lw=0.6, color="C0")
    a.set(xlabel="first-storey drift (mm)", ylabel="column shear (kN)",
          title="numerical: first-storey Steel02 columns (OpenSees)")
    b.plot(result.xm * 1e3, result.fm / 1e3, lw=0.6, color="C1")
    b.set(xlabel="measured displacement (mm)", ylabel="measured force (kN)",
          title="experimental: first-storey specimen (emulated actuator)")
    for floor in (2, 1, 0):  # floor 1 last, on top
        c.plot(t, result.x_hybrid[:, floor] * 1e3, lw=0.6, label=f"floor {floor + 1}", color=f"C{floor}")
    c.set(xlabel="time (s)", ylabel="displacement (mm)", title="floor displacements (hybrid)")
    c.legend(loc="upper right")
    d.plot(t, result.xd * 1e3, lw=0.8, label="desired $x_d$")
    d.plot(t, result.xm * 1e3, lw=0.8, ls="--", label="measured $x_m$")
    k = int(np.argmax(np.abs(result.xd)))
    span = int(0.5 / result.dt)
    d.set_xlim(t[max(0, k - span)], t[min(result.steps - 1, k + span)])
    d.set(xlabel="time (s)", ylabel="displacement (mm)", title="actuator tracking near the peak")
    d.legend(loc="upper right")
    for ax in (a, b, c, d):
        ax.grid(alpha=0.3)
    save_figure(fig, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=None, help="run only the first S seconds")
    args = ap.parse_args()
    definition, result, numerical = run(args.seconds)
    if result.void:
        raise SystemExit(f"the run was void: {result.void_reason}")
    drift = result.x_hybrid[:, 0]
    shear = np.array(numerical.shear[:result.steps])
    steps_us = np.array(numerical.step_us)
    budget = 1e6 / definition["test"]["rate_hz"]
    xd, xm = result.xd, result.xm
    out = {
        "definition": str(DEFINITION.relative_to(ROOT)),
        "rate_hz": definition["test"]["rate_hz"], "steps": result.steps,
        "sim_s": result.steps * result.dt, "wall_s": result.wall_s,
        "peak_floor_displacement_mm": (np.max(np.abs(result.x_hybrid), axis=0) * 1e3).round(3).tolist(),
        "residual_floor_displacement_mm": (result.x_hybrid[-1] * 1e3).round(3).tolist(),
        "peak_first_storey_shear_kN": round(float(np.max(np.abs(shear))) / 1e3, 3),
        "first_storey_columns_dissipated_J": round(loop_area(drift, shear), 3),
        "specimen_loop_J": round(loop_area(xm, result.fm), 3),
        "peak_actuator_force_N": round(float(np.max(np.abs(result.fm))), 1),
        "tracking_J1_ms": round(tracking_delay(xd, xm, result.dt) * 1e3, 3),
        "tracking_J2_percent": round(nrms(xm - xd, xd), 3),
        "opensees_step_us": {"p50": round(float(np.percentile(steps_us, 50)), 1),
                             "p99": round(float(np.percentile(steps_us, 99)), 1),
                             "max": round(float(steps_us.max()), 1)},
        "real_time_budget_us": round(budget, 1),
        "python": platform.python_version(),
        "note": "lockstep run; step times taken on a shared 2-core machine under load",
    }
    for key, value in out.items():
        print(f"{key:36s} {value}")
    results = ROOT / "bench" / "results"
    results.mkdir(exist_ok=True)
    (results / "opensees_steel_frame.json").write_text(json.dumps(out, indent=2) + "\n")
    plot(result, numerical, results / "opensees_steel_frame_loops.png")
    print(f"wrote {results / 'opensees_steel_frame.json'} and opensees_steel_frame_loops.png")


if __name__ == "__main__":
    main()
