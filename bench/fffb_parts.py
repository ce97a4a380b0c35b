"""Benchmark: what each part of ``model-based-fffb`` buys toward the issue-7 goal.

The goal (El Centro and Morgan Hill x0.4, four cases, the nominal and 20 perturbed plants, one
design): ``J2_true`` <= 0.5 % nominal and <= 1.0 % perturbed, ``|J1_signed|`` <= 0.25 ms, no void.

Designs compared, all from the one identified nominal model:

* ``fixed``: the design before issue 7 (``adapt=False``, the LQG defaults);
* ``fixed, slow estimator``: the same with the ten times slower Kalman filter of the adaptive
  design (``process_rms`` = 3e-5 m), to separate the feedback's part;
* ``robust``: the LQG weights chosen by :func:`rths.controllers.robust.robust_lqg_design` over
  the benchmark's uncertainty set around the model's fitted physical parameters (design seed
  2020, a design trajectory of the case-1 structure under band-limited white noise; never the
  evaluation plants or records);
* ``adaptive, fast estimator`` and ``adaptive`` (the default): the online adaptation of the
  feedforward, with the original and with the slow estimator.

The three fixed designs are linear: their ``J2_true`` and ``J1_signed`` on every plant are
predicted in the frequency domain (:func:`rths.controllers.robust.predicted_tracking_error`,
the run's own ``x_d``), and the worst predicted run of each is confirmed by a real benchmark
run.  The adaptive designs are not linear: their figures come from the real campaigns of
``bench/controller_comparison.py`` (``--adaptive JSON`` and ``--adaptive-fast JSON``).

    python bench/fffb_parts.py --adaptive part_fffb.json --adaptive-fast variant_adapt_fast.json

Writes ``bench/results/controller_comparison_fffb_parts.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
DATA = Path("/work/shared/data/vrths-benchmark")
RECORDS = ("elcentro", "morganhill")
CASES = (1, 2, 3, 4)
DT = 1.0 / 4096
GOAL = (0.5, 1.0, 0.25)


def design_trajectory(seconds: float = 40.0, rms: float = 0.5e-3, seed: int = 2020) -> np.ndarray:
    """Floor-1 displacement of the case-1 reference structure under band-limited white noise.

    Followed by 6 s of rest, so that the response has died out and the prediction's periodic
    extension is exact.
    """
    from rths.identification.siso import band_limited_white_noise
    from rths.structures.benchmark import vrths_case
    from rths.structures.response import exact_response

    case = vrths_case(1)
    ref = case.partition.reference
    ag = np.concatenate([band_limited_white_noise(1.0, (0.1, 20.0), seconds, DT, seed), np.zeros(int(6.0 / DT))])
    x = exact_response(ref.M, ref.C, ref.K, -ref.M @ case.iota, ag, DT)[:, 0]
    return x * rms / np.std(x)


def predicted_campaign(ctrl, xds: dict, plants: list) -> dict:
    """Predicted J2_true and J1_signed of a linear design on every record, case and plant."""
    from rths.analysis.criteria import signed_tracking_delay
    from rths.controllers.robust import _Grids

    out = {}
    for key, xd in xds.items():
        grids = _Grids(xd, DT)
        c = grids.controller(ctrl)
        rows = []
        for params in plants:
            pl = grids.plant(params)
            rows.append({"J2_true": grids.error(pl, c, 1.6e-5),
                         "J1_signed": 1e3 * signed_tracking_delay(xd, grids.truth(pl, c), DT)})
        out[key] = rows
    return out


def summary_of_predictions(pred: dict) -> dict:
    nom = [rows[0] for rows in pred.values()]
    pert = [r for rows in pred.values() for r in rows[1:]]
    j1 = [r["J1_signed"] for r in nom + pert]
    return {"void": 0, "runs": len(nom) + len(pert), "J2_true_nominal_max": max(r["J2_true"] for r in nom),
            "J2_true_perturbed_max": max(r["J2_true"] for r in pert),
            "J1_signed_min": min(j1), "J1_signed_max": max(j1)}


def summary_of_campaign(path: Path, label: str | None = None) -> dict:
    data = json.loads(Path(path).read_text())["controllers"]
    entry = data[label] if label else next(iter(data.values()))
    nom, pert, void = [], [], 0
    for rname in RECORDS:
        for runs in entry["runs"][rname].values():
            rows = [runs["nominal"]] + runs["perturbed"]
            void += sum(bool(r.get("void")) for r in rows)
            nom += [runs["nominal"]] if not runs["nominal"].get("void") else []
            pert += [r for r in runs["perturbed"] if not r.get("void")]
    j1 = [r["J1_signed"] for r in nom + pert]
    return {"void": void, "runs": len(RECORDS) * len(CASES) * 21,
            "J2_true_nominal_max": max(r["J2_true"] for r in nom),
            "J2_true_perturbed_max": max(r["J2_true"] for r in pert),
            "J1_signed_min": min(j1), "J1_signed_max": max(j1)}


def meets(s: dict) -> bool:
    return (s["void"] == 0 and s["J2_true_nominal_max"] <= GOAL[0] and s["J2_true_perturbed_max"] <= GOAL[1]
            and -GOAL[2] <= s["J1_signed_min"] and s["J1_signed_max"] <= GOAL[2])


def markdown(rows: list[dict], meta: dict) -> str:
    lines = ["# What each part of model-based-fffb buys (issue 7)", "",
             f"El Centro and Morgan Hill x0.4, cases 1-4, nominal + 20 perturbed plants (seed 0) each: "
             f"{rows[0]['summary']['runs']} runs per design, one design from the identified nominal model. "
             f"Goal: J2_true <= {GOAL[0]} % nominal, <= {GOAL[1]} % perturbed, |J1_signed| <= {GOAL[2]} ms, "
             "no void. Fixed designs are linear: predicted on every run (frequency domain, the run's own x_d), "
             "worst run confirmed by a real benchmark run (in brackets). Adaptive designs: real runs.", "",
             "| design | options | J2_true nominal max % | J2_true perturbed max % | J1_signed range ms | void | goal |",
             "|---|---|---|---|---|---|---|"]
    for row in rows:
        s = row["summary"]
        conf = row.get("confirmed")
        pert = f"{s['J2_true_perturbed_max']:.2f}" + (f" ({conf['J2_true']:.2f})" if conf else "")
        lines.append(f"| {row['design']} | {row['options_text']} | {s['J2_true_nominal_max']:.2f} | {pert} | "
                     f"{s['J1_signed_min']:+.2f}..{s['J1_signed_max']:+.2f} | {s['void']}/{s['runs']} | "
                     f"{'met' if meets(s) else 'not met'} |")
    lines += ["", f"Robust design: {meta['robust']['text']}", ""]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=str(RESULTS / "controller_comparison_model.json"))
    ap.add_argument("--adaptive", help="controller_comparison JSON of model-based-fffb (default options)")
    ap.add_argument("--adaptive-fast", help="controller_comparison JSON of the adaptive design with process_rms=3e-4")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)

    from rths.controllers.model_based import ModelBasedFFFB
    from rths.controllers.robust import physical_parameters, robust_lqg_design
    from rths.emulator import BENCHMARK_PARAMS, perturbed_set
    from rths.experiments.vrths import run_case
    from rths.identification.siso import IdentifiedModel
    from rths.structures.ground_motion import load_record

    t0 = time.perf_counter()
    model = IdentifiedModel.load(args.model)
    fitted = physical_parameters(model)
    print(f"physical parameters fitted to the identified model: {fitted}")
    robust = robust_lqg_design(model, design_trajectory(), DT)
    print(f"robust LQG weights: {robust['options']} (predicted on the design set: nominal "
          f"{robust['nominal']:.3f} %, worst {robust['worst']:.3f} %)")
    designs = [("fixed (before issue 7)", {"adapt": False}),
               ("fixed, slow estimator", {"adapt": False, "process_rms": 3e-5}),
               ("robust LQG weights over the uncertainty set", {"adapt": False, **robust["options"]})]
    plants = [BENCHMARK_PARAMS] + perturbed_set(BENCHMARK_PARAMS, 20, 0)
    records = {r: load_record(DATA / f"{r}.csv").scaled(0.4) for r in RECORDS}
    xds = {}
    base = ModelBasedFFFB(DT, model=model, adapt=False)
    for rname, rec in records.items():  # each run's own x_d (it depends on the plant very little)
        for case in CASES:
            xds[f"{rname} case {case}"] = run_case(case, base, rec).run.xd
    rows = []
    for name, options in designs:
        ctrl = ModelBasedFFFB(DT, model=model, **options)
        pred = predicted_campaign(ctrl, xds, plants)
        summary = summary_of_predictions(pred)
        key, i = max(((k, j) for k in pred for j in range(1, len(plants))), key=lambda kj: pred[kj[0]][kj[1]]["J2_true"])
        rname, _, case = key.partition(" case ")
        real = run_case(int(case), ctrl, records[rname], params=plants[i], seed=i).criteria
        rows.append({"design": name, "options": options, "summary": summary, "how": "predicted",
                     "confirmed": {"run": f"{key}, perturbed plant {i - 1}", "J2_true": real["J2_true"],
                                   "J1_signed": real["J1_signed"], "predicted": pred[key][i]["J2_true"]},
                     "options_text": ", ".join(f"{k}={v}" for k, v in options.items())})
        print(f"{name}: {summary}; worst run {key} plant {i - 1}: predicted {pred[key][i]['J2_true']:.3f}, "
              f"real {real['J2_true']:.3f}", flush=True)
    for name, path, options in (("adaptive, fast estimator", args.adaptive_fast, {"adapt": True, "process_rms": 3e-4}),
                                ("adaptive (the default)", args.adaptive, {})):
        if path:
            rows.append({"design": name, "options": options, "summary": summary_of_campaign(Path(path)), "how": "real",
                         "options_text": ", ".join(f"{k}={v}" for k, v in options.items()) or "defaults"})
    meta = {"model": args.model, "fitted_parameters": {k: float(v) for k, v in vars(fitted).items()},
            "robust": {"options": robust["options"], "design_nominal": robust["nominal"],
                       "design_worst": robust["worst"],
                       "text": (f"weights {robust['options']} minimise max(J_nominal/0.5, J_worst/1.0) over the "
                                f"fitted nominal plant and 100 plants of the benchmark's distribution around it "
                                f"(predicted there: nominal {robust['nominal']:.2f} %, worst {robust['worst']:.2f} %)")},
            "wall_s": time.perf_counter() - t0}
    out = Path(args.out)
    (out / "controller_comparison_fffb_parts.json").write_text(json.dumps({"meta": meta, "designs": rows}, indent=1))
    md = markdown(rows, meta)
    (out / "controller_comparison_fffb_parts.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
