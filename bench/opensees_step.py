"""Cost of one step of an OpenSees numerical substructure, and the largest real-time model.

Measures, in one run:

1. the per-step cost (``step(k, r)``: apply the measured force, ``analyze(1, dt)``, read the trial
   and the response) of :class:`rths.structures.opensees.OpenSeesSubstructure` for the virtual
   RTHS benchmark's case 1 (``examples/opensees_case1.py``), against the built-in
   :class:`rths.structures.substructure.IntegratedSubstructure` with the same integrator
   (Newmark, average acceleration) on the same model, and where the OpenSees step's time goes;
   with rths's default analysis (Newton, BandGeneral) and with the one a linear model can use
   (``algorithm('Linear', '-factorOnce')``);
2. the cheapest correct way to change the measured-force load every step: ``updateParameter`` on
   a ``loadAtNode`` parameter (what rths does) against removing and re-adding the load pattern,
   both checked to give the same response;
3. the largest model whose step stays within half of a 1024 Hz budget (488 us): shear buildings
   (one DOF per floor) and 2D elastic moment frames (three DOFs per node) of growing size, with
   the default analysis and with the linear fast path.  "Within" means the median step; the 99th
   percentile is printed too (on a loaded machine it is the neighbours' time, not OpenSees's).

Prints the figures and writes ``bench/results/opensees_step.json``.  Run it with ``nice -n 10`` on
a shared machine and re-run on a quiet one.

    python bench/opensees_step.py [--steps N] [--quick]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import platform
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from rths.structures.benchmark import vrths_case
from rths.structures.ground_motion import elcentro
from rths.structures.integrators import make_integrator
from rths.structures.opensees import OpenSeesSubstructure, import_opensees
from rths.structures.substructure import IntegratedSubstructure

ROOT = Path(__file__).resolve().parents[1]
CASE1 = ROOT / "examples" / "opensees_case1.py"
BUDGET_US = 1e6 / 1024 / 2        # half of a 1024 Hz step
DT_CASE1 = 1 / 4096
DT_RT = 1 / 1024
NEWMARK = {"name": "Newmark", "gamma": 0.5, "beta": 0.25}


def _quiet():
    return contextlib.redirect_stderr(io.StringIO())


def step_times_us(sub, n: int, forces: np.ndarray) -> np.ndarray:
    """Wall time of each of ``n`` steps (us), after a reset and 50 warm-up steps."""
    sub.reset()
    step = sub.step
    for k in range(1, 51):
        step(k, forces[k])
    out = np.empty(n)
    clock = time.perf_counter
    for i, k in enumerate(range(51, 51 + n)):
        t0 = clock()
        step(k, forces[k])
        out[i] = clock() - t0
    return out * 1e6


def stats(us: np.ndarray) -> dict:
    return {"p50": round(float(np.median(us)), 2), "p99": round(float(np.percentile(us, 99)), 2),
            "mean": round(float(us.mean()), 2)}


def per_call_us(fn, n: int) -> float:
    """Best of 5 repeats of ``n`` calls, us per call."""
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


# --------------------------------------------------------------------------------------- case 1
def case1_costs(steps: int, tmp: Path) -> dict:
    case = vrths_case(1)
    num = case.numerical
    ag = elcentro().scaled(0.4).resampled(4096).accel[:steps + 60]
    forces = 2000.0 * np.random.default_rng(0).standard_normal(ag.size)
    out = {}
    builtin = IntegratedSubstructure(make_integrator("newmark", num.M, num.C, num.K, DT_CASE1),
                                     case.load(ag), case.Gamma)
    out["builtin_newmark_us"] = stats(step_times_us(builtin, steps, forces))
    linear = tmp / "case1_linear.py"
    linear.write_text(CASE1.read_text() + "\nops.algorithm('Linear', '-factorOnce')\n")
    for label, script in (("opensees_default_us", CASE1), ("opensees_linear_factor_once_us", linear)):
        with _quiet(), OpenSeesSubstructure(script, [(1, 1)], DT_CASE1, ground_motion=ag, integrator=NEWMARK,
                                            record=[(2, 1), (3, 1)], interface_mass=case.me) as sub:
            out[label] = stats(step_times_us(sub, steps, forces))
            if label == "opensees_default_us":
                out["breakdown_us"] = breakdown(sub, steps)
    return out


def breakdown(sub, n: int) -> dict:
    """Per call: the pieces of one OpenSees step (the model is advanced as it goes)."""
    ops = import_opensees()
    sub.reset()
    k = [0]

    def analyze():
        k[0] += 1
        ops.analyze(1, sub.dt)

    return {
        "updateParameter": round(per_call_us(lambda: ops.updateParameter(sub._params[0], -10.0), n), 3),
        "analyze(1, dt)": round(per_call_us(analyze, max(100, n // 5)), 3),
        "nodeDisp": round(per_call_us(lambda: ops.nodeDisp(1, 1), n), 3),
        "trial and response read (3 DOFs)": round(per_call_us(sub._read_trial, n), 3),
    }


# ------------------------------------------------------------------------------- load updating
LOAD_SDOF = """
import openseespy.opensees as ops
ops.wipe(); ops.model("basic", "-ndm", 1, "-ndf", 1)
ops.node(0, 0.0); ops.fix(0, 1); ops.node(1, 0.0); ops.mass(1, 100.0)
ops.uniaxialMaterial("Elastic", 1, 4.0e4, 80.0)
ops.element("zeroLength", 1, 0, 1, "-mat", 1, "-dir", 1)
ops.timeSeries("Constant", 1)
ops.constraints("Plain"); ops.numberer("Plain"); ops.system("BandGeneral")
ops.test("NormDispIncr", 1e-10, 10); ops.algorithm("Linear"); ops.integrator("Newmark", 0.5, 0.25)
"""


def load_update_costs(n: int) -> dict:
    """updateParameter against remove-and-re-add, on the same SDOF with the same forces."""
    ops = import_opensees()
    forces = 100.0 * np.sin(np.arange(n) * 0.05)

    def build(parameter: bool):
        with _quiet():
            exec(LOAD_SDOF, {})  # noqa: S102 - the bench's own model text
            ops.pattern("Plain", 1, 1)
            ops.load(1, 0.0)
            if parameter:
                ops.parameter(1, "loadPattern", 1, "loadAtNode", 1, 1)
            ops.analysis("Transient")

    def by_parameter(f):
        ops.updateParameter(1, f)

    def by_pattern(f):
        ops.remove("loadPattern", 1)
        ops.pattern("Plain", 1, 1)
        ops.load(1, f)

    out, paths = {}, {}
    for label, parameter, update in (("updateParameter", True, by_parameter),
                                     ("remove and re-add the pattern", False, by_pattern)):
        build(parameter)
        x = []
        for f in forces[:200]:
            update(float(f))
            ops.analyze(1, 0.01)
            x.append(ops.nodeDisp(1, 1))
        paths[label] = np.array(x)
        build(parameter)
        it = iter(np.tile(forces, 6).tolist())
        out[label] = round(per_call_us(lambda: update(next(it)), n), 3)  # noqa: B023 - called within this iteration
    a, b = paths.values()
    out["same_response"] = bool(np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(a)))
    with _quiet():
        ops.wipe()
    return out


# ------------------------------------------------------------------------------ growing models
def shear_building_script(n: int) -> str:
    return textwrap.dedent(f"""
        import openseespy.opensees as ops
        n = {n}
        ops.wipe(); ops.model("basic", "-ndm", 1, "-ndf", 1)
        ops.node(0, 0.0); ops.fix(0, 1)
        ops.uniaxialMaterial("Elastic", 1, 2.0e7)
        for i in range(1, n + 1):
            ops.node(i, 0.0); ops.mass(i, 1000.0)
            ops.element("zeroLength", i, i - 1, i, "-mat", 1, "-dir", 1)
        ops.rayleigh(0.5, 0.0, 0.0, 1.0e-3)
    """)


def frame_script(storeys: int, bays: int) -> str:
    return textwrap.dedent(f"""
        import openseespy.opensees as ops
        storeys, bays, h, L = {storeys}, {bays}, 3.0, 6.0
        ops.wipe(); ops.model("basic", "-ndm", 2, "-ndf", 3)
        ops.geomTransf("Linear", 1)
        tag = 0
        for s in range(storeys + 1):
            for b in range(bays + 1):
                node = 1000 * s + b
                ops.node(node, b * L, s * h)
                if s == 0:
                    ops.fix(node, 1, 1, 1)
                else:
                    ops.mass(node, 5000.0, 5000.0, 1.0)
                    tag += 1
                    ops.element("elasticBeamColumn", tag, node - 1000, node, 0.02, 2.0e11, 3.0e-4, 1)
                    if b:
                        tag += 1
                        ops.element("elasticBeamColumn", tag, node - 1, node, 0.01, 2.0e11, 4.0e-4, 1)
        ops.rayleigh(0.3, 0.0, 0.0, 2.0e-3)
    """)


def growing_models(tmp: Path, steps: int, quick: bool) -> dict:
    """Median step of growing models, with the default analysis and with the linear fast path
    (``algorithm('Linear', '-factorOnce')``, for a model its user knows to be linear); a series
    stops once a model takes 20 budgets."""
    shear = [3, 10, 30, 100, 200, 300, 500, 1000, 3000, 10000]
    frames = [(3, 1), (5, 2), (10, 3), (15, 3), (20, 3), (20, 4), (30, 6), (40, 8), (60, 10)]
    if quick:
        shear, frames = [3, 30, 300], [(3, 1), (10, 3)]
    fast_path = "\nops.algorithm('Linear', '-factorOnce')\n"
    series = [("shear_building", [(shear_building_script(n), n, (n, 1)) for n in shear]),
              ("frame_2d", [(frame_script(s, b), f"{s}x{b}", (1000 * s, 1)) for s, b in frames])]
    out = {}
    for kind, models in series:
        for variant, extra in (("default", ""), ("linear_factor_once", fast_path)):
            rows = out[f"{kind}_{variant}"] = []
            for text, size, interface in models:
                script = tmp / f"{kind}_{size}_{variant}.py"
                script.write_text(text + extra)
                forces = 1000.0 * np.random.default_rng(1).standard_normal(steps + 60)
                with _quiet(), OpenSeesSubstructure(script, [interface], DT_RT, n_steps=steps + 60,
                                                    integrator=NEWMARK) as sub:
                    us = step_times_us(sub, steps, forces)
                    ops = import_opensees()  # equations are numbered once the analysis has run
                    ndof = sum(len([d for d in ops.nodeDOFs(nd) if d >= 0]) for nd in ops.getNodeTags())
                row = {"size": size, "dofs": ndof, **stats(us)}
                rows.append(row)
                print(f"  {kind:15s} {variant:18s} {size!s:>6s} {ndof:5d} DOFs  step p50 "
                      f"{row['p50']:8.1f} us  p99 {row['p99']:8.1f} us  "
                      f"{'within' if row['p50'] <= BUDGET_US else 'over'} {BUDGET_US:.0f} us")
                if row["p50"] > 20 * BUDGET_US:
                    break
            fits = [r for r in rows if r["p50"] <= BUDGET_US]
            out[f"largest_{kind}_{variant}_within_budget"] = max(fits, key=lambda r: r["dofs"]) if fits else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000, help="timed steps per model")
    ap.add_argument("--quick", action="store_true", help="fewer model sizes")
    args = ap.parse_args()
    import_opensees()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        print("case 1 (3 DOFs), Newmark, one step (us):")
        case1 = case1_costs(args.steps, tmp)
        for key, value in case1.items():
            print(f"  {key:32s} {value}")
        print("changing the measured-force load (us per update):")
        loads = load_update_costs(args.steps)
        for key, value in loads.items():
            print(f"  {key:32s} {value}")
        print(f"growing models at 1024 Hz, default analysis (half budget {BUDGET_US:.0f} us):")
        sizes = growing_models(tmp, max(200, args.steps // 10), args.quick)
    ratio = case1["opensees_default_us"]["p50"] / case1["builtin_newmark_us"]["p50"]
    print(f"OpenSees / built-in per step (case 1, p50): {ratio:.1f}x")
    for key, best in sizes.items():
        if key.startswith("largest_"):
            print(f"{key}: {best}")
    out = {"case1": case1, "opensees_over_builtin_p50": round(ratio, 2), "load_update_us": loads,
           "growing_models_1024Hz": sizes, "budget_us": round(BUDGET_US, 1), "steps": args.steps,
           "python": platform.python_version(), "numpy": np.__version__,
           "openseespy": _openseespy_version(),
           "note": "taken on a shared 2-core machine under load (nice -n 10); re-run on a quiet one"}
    path = ROOT / "bench" / "results" / "opensees_step.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


def _openseespy_version() -> str:
    from importlib.metadata import version

    return version("openseespy")


if __name__ == "__main__":
    main()
