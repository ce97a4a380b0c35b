"""Benchmark: every registered controller on the virtual RTHS benchmark (Silva et al. 2020).

Four cases; the benchmark's El Centro, Kobe and Morgan Hill records from
``/work/shared/data/vrths-benchmark`` (the built-in El Centro 1940 record when that folder is
absent), scale 0.4; the nominal plant and ``--perturbed N`` perturbed plants per case
(``rths.emulator.perturbed_set``).  Runs go through the lead's runner
(:func:`rths.experiments.vrths.run_case`, :func:`rths.controllers.base.design_controller`).  Model-based and
adaptive controllers get one model identified from the nominal emulated plant (with its sensor
noise), and one design serves every case and every perturbed plant.

Goals for ``model-based-fffb`` (issue 7), El Centro and Morgan Hill, every case and every
perturbed run, one design: no void or unstable run, ``J2_true`` <= 0.5 % on the nominal plant and
<= 1.0 % on every perturbed plant, ``J1_signed`` within +/-0.25 ms.  ``J2_true`` is the tracking
error of the true actuator displacement (the sensor noise does not enter it); ``J1_signed`` is
the sub-sample lag, negative for a lead (:mod:`rths.analysis.criteria`).

    python bench/controller_comparison.py            # full: 3 records, 20 perturbed plants
    python bench/controller_comparison.py --quick    # El Centro only, 3 perturbed plants
                                                     # (model-based-fffb: 20)
    python bench/controller_comparison.py --controllers model-based-fffb --name fffb_full

Writes ``bench/results/controller_comparison.json`` and ``.md`` (the table) and, with
``--figures``, ``bench/results/model_based_fffb_tracking.png`` (the closed-loop tracking
``x_m/x_d`` of model-based-fffb on the true nominal and perturbed plants, python-control) and
``<name>_fffb_goals.png`` (J1_signed and J2_true of every model-based-fffb run against the goals).
Controllers that take ``k_pd`` (``efc``) get the pseudo-dynamic stiffness of each case's numerical
substructure (:func:`rths.controllers.efc.pseudo_dynamic_stiffness`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

DATA = Path("/work/shared/data/vrths-benchmark")
RESULTS = Path(__file__).resolve().parent / "results"
GOAL = "model-based-fffb"
#: records the goal is stated for (Kobe case 3 is beyond the stroke for some plants)
GOAL_RECORDS = ("elcentro", "morganhill", "elcentro-builtin")
#: the goal: J2_true (%) on nominal and perturbed plants, |J1_signed| (ms)
GOAL_J2_TRUE_NOMINAL, GOAL_J2_TRUE_PERTURBED, GOAL_J1_SIGNED = 0.5, 1.0, 0.25


def load_records(names):
    from rths.structures.ground_motion import elcentro, load_record

    out = {}
    for name in names:
        path = DATA / f"{name}.csv"
        if path.is_file():
            out[name] = load_record(path)
        elif name == "elcentro":
            print(f"{path} absent: using the built-in El Centro 1940 record", file=sys.stderr)
            out["elcentro-builtin"] = elcentro()
        else:
            print(f"skipping {name}: {path} absent", file=sys.stderr)
    return out


def case_options(name, case, dt):
    """Options a controller takes from the test definition of one case (``k_pd`` for efc)."""
    import inspect

    from rths.controllers.base import CONTROLLERS
    from rths.controllers.efc import pseudo_dynamic_stiffness
    from rths.structures.benchmark import vrths_case

    if "k_pd" not in inspect.signature(CONTROLLERS[name].__init__).parameters:
        return {}
    part = vrths_case(case).partition
    num = part.numerical
    return {"k_pd": pseudo_dynamic_stiffness(num.M, num.C, num.K, part.Gamma, dt)}


def run_controller(name, records, cases, n_perturbed, model, seed, scale, bar=None, options=None):
    """All runs of one controller: {record: {case: {"nominal": crit, "perturbed": [crit]}}}."""
    from rths.controllers.base import design_controller
    from rths.emulator import BENCHMARK_PARAMS, perturbed_set
    from rths.experiments.vrths import run_case

    dt = 1.0 / 4096
    t0 = time.perf_counter()
    designs = {}
    try:
        for case in cases:
            opts = {**(options or {}), **case_options(name, case, dt)}
            key = json.dumps(opts, sort_keys=True, default=str)
            if key not in designs:  # one design unless the test definition differs by case
                designs[key] = design_controller(name, dt, model=model, options=opts)
            designs[case] = designs[key]
    except Exception as exc:  # noqa: BLE001 - a controller that cannot be built is reported, not fatal
        return {"error": f"design failed: {type(exc).__name__}: {exc}"}
    plants = perturbed_set(BENCHMARK_PARAMS, n_perturbed, seed) if n_perturbed else []
    out = {}
    for rname, record in records.items():
        scaled = record.scaled(scale)
        out[rname] = {}
        for case in cases:
            ctrl = designs[case]
            runs = [(BENCHMARK_PARAMS, seed)] + [(p, seed + 1 + i) for i, p in enumerate(plants)]
            crits = []
            for params, run_seed in runs:
                try:
                    res = run_case(case, ctrl, scaled, params=params, seed=run_seed)
                    crit = dict(res.criteria.items())
                except Exception as exc:  # noqa: BLE001 - any failure here is reported, not raised
                    crit = {"void": True, "void_reason": f"error: {type(exc).__name__}: {exc}"}
                crits.append(crit)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix_str(f"{name} {rname} case {case}")
            out[rname][str(case)] = {"nominal": crits[0], "perturbed": crits[1:]}
    out["wall_s"] = time.perf_counter() - t0
    return out


def _values(rows, key):
    return [r.get(key) for r in rows if not r.get("void") and r.get(key) is not None]


def summarise(runs: dict) -> dict:
    """Worst figures over cases and plants, per record (and the range of J1_signed)."""
    out = {}
    for rname, per_case in runs.items():
        if not isinstance(per_case, dict):
            continue
        nom = [per_case[c]["nominal"] for c in per_case]
        pert = [p for c in per_case for p in per_case[c]["perturbed"]]

        def block(rows):
            def worst(key, f=max):
                vals = _values(rows, key)
                return f(vals) if vals else None

            return {"void": sum(bool(r.get("void")) for r in rows), "runs": len(rows),
                    "J1_max": worst("J1"), "J1_signed_min": worst("J1_signed", min),
                    "J1_signed_max": worst("J1_signed"), "J2_max": worst("J2"),
                    "J2_true_max": worst("J2_true"), "J2_floor_max": worst("J2_floor"),
                    "J4_max": worst("J4")}

        out[rname] = {"nominal": block(nom), "perturbed": block(pert)}
    return out


def goals(summary: dict) -> dict:
    """The issue's goals for one controller's summary, per record."""
    ok = {}
    for rname, s in summary.items():
        rows = [("nominal", s["nominal"], GOAL_J2_TRUE_NOMINAL)]
        if s["perturbed"]["runs"]:
            rows.append(("perturbed", s["perturbed"], GOAL_J2_TRUE_PERTURBED))
        ok[rname] = {
            "no_void": all(r["void"] == 0 for _, r, _ in rows),
            "J2_true_nominal_le_0.5": rows[0][1]["J2_true_max"] is not None
            and rows[0][1]["J2_true_max"] <= GOAL_J2_TRUE_NOMINAL,
            "J2_true_perturbed_le_1.0": all(r["J2_true_max"] is not None and r["J2_true_max"] <= lim
                                            for kind, r, lim in rows if kind == "perturbed"),
            "J1_signed_within_0.25ms": all(r["J1_signed_min"] is not None
                                           and -GOAL_J1_SIGNED <= r["J1_signed_min"]
                                           and r["J1_signed_max"] <= GOAL_J1_SIGNED for _, r, _ in rows),
        }
    return ok


def markdown(table: dict, meta: dict) -> str:
    def f(v, fmt="{:.2f}"):
        return "-" if v is None else fmt.format(v)

    def rng(r):
        if r["J1_signed_min"] is None:
            return "-"
        return f"{r['J1_signed_min']:+.2f}..{r['J1_signed_max']:+.2f}"

    lines = [
        "# Controller comparison on the virtual RTHS benchmark",
        "",
        f"Records: {', '.join(meta['records'])} (scale {meta['scale']}); cases {meta['cases']}; "
        f"{meta['perturbed']} perturbed plants per case ({meta['goal_perturbed']} for {GOAL}); "
        f"seed {meta['seed']}; {'quick run' if meta['quick'] else 'full run'}. "
        "Worst value over the cases (and over the perturbed plants); J1_signed as its range "
        "min..max. J1 and J1_signed in ms (J1_signed < 0: the measurement leads; the benchmark's "
        "J1 cannot show a lead), J2, J2_true and J4 in %. J2 is measured (it carries the sensor "
        "noise, about 1.5-3.4 %); J2_true is the tracking error of the true actuator displacement.",
        "",
        "| controller | record | void nom | J1 nom | J1_signed nom | J2 nom | J2_true nom | J4 nom "
        "| void pert | J1 pert | J1_signed pert | J2_true pert | J4 pert |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, entry in table.items():
        if "error" in entry:
            lines.append(f"| {name} | - | {entry['error']} |||||||||||")
            continue
        for rname, s in entry["summary"].items():
            n, p = s["nominal"], s["perturbed"]
            lines.append(
                f"| {name} | {rname} | {n['void']}/{n['runs']} | {f(n['J1_max'])} | {rng(n)} | "
                f"{f(n['J2_max'])} | {f(n['J2_true_max'])} | {f(n['J4_max'])} | {p['void']}/{p['runs']} | "
                f"{f(p['J1_max'])} | {rng(p)} | {f(p['J2_true_max'])} | {f(p['J4_max'])} |")
    if GOAL in table and "goals" in table[GOAL]:
        lines += ["", f"Goals for {GOAL} (no void, J2_true <= {GOAL_J2_TRUE_NOMINAL} % nominal and "
                      f"<= {GOAL_J2_TRUE_PERTURBED} % perturbed, |J1_signed| <= {GOAL_J1_SIGNED} ms; "
                      f"stated for {', '.join(r for r in GOAL_RECORDS if r in table[GOAL]['goals'])}):", ""]
        for rname, g in table[GOAL]["goals"].items():
            lines.append(f"- {rname}: " + ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in g.items()))
    lines += ["", "Void runs per record and case (of 1 nominal + the perturbed plants):", ""]
    for name, entry in table.items():
        cells = [(rname, case, [runs["nominal"]] + runs["perturbed"])
                 for rname, per_case in entry.get("runs", {}).items() for case, runs in per_case.items()]
        if cells and all(r.get("void") for _, _, rows in cells for r in rows):
            lines.append(f"- {name}: every run void")
            continue
        for rname, case, rows in cells:
            void = [r for r in rows if r.get("void")]
            if void:
                kinds = sorted({_limit_kind(r) for r in void})
                lines.append(f"- {name}, {rname} case {case}: {len(void)}/{len(rows)} void ({', '.join(kinds)})")
    return "\n".join(lines) + "\n"


def _limit_kind(crit: dict) -> str:
    """The limit a void run reached, e.g. 'stroke |x|' (from its void_reason)."""
    return crit.get("void_reason", "").split(": ", 1)[-1].split(" = ")[0]


def tracking_figure(model, path, n_perturbed=20, seed=0):
    """Closed-loop x_m/x_d of model-based-fffb's fixed design on the true plants (python-control).

    The linear part only (``adapt=False``): the online adaptation of the feedforward is not
    time-invariant and has no frequency response; it moves these curves toward 0 dB and 0 deg.
    """
    import control as ct

    from rths.analysis.plots import plot_frequency_responses
    from rths.controllers.base import make_controller
    from rths.emulator import BENCHMARK_PARAMS, LinearTransferSystem, perturbed_set

    dt = 1.0 / 4096
    ctrl = make_controller(GOAL, dt, model=model, adapt=False)
    taps = ctrl.ff.taps
    k = ctrl.fb.as_statespace(dt)
    f = np.logspace(-1, np.log10(40.0), 300)
    z = np.exp(2j * np.pi * f * dt)
    p_ff = sum(t * z ** (-i) for i, t in enumerate(taps))
    kz = np.array([complex(k(zi)) for zi in z])
    curves = {}
    # matplotlib leaves labels starting with "_" out of the legend: one entry for all perturbed
    plants = [("nominal", BENCHMARK_PARAMS)] + [(f"perturbed ({n_perturbed})" if i == 0 else f"_perturbed {i}", p)
                                                for i, p in enumerate(perturbed_set(BENCHMARK_PARAMS, n_perturbed, seed))]
    for label, params in plants:
        a, b, c, d = LinearTransferSystem(params, dt).continuous_state_space()
        g = ct.c2d(ct.ss(a, b, c[:1], d[:1]), dt, "zoh")
        gz = np.array([complex(g(zi)) for zi in z])
        # u = P x_d + K (y - x_d), y = G u  ->  y / x_d = G (P - K) / (1 - G K)
        curves[label] = (f, gz * (p_ff - kz) / (1 - gz * kz))
    return plot_frequency_responses(curves, path, f_lines=(3.61, 16.0),
                                    title=f"{GOAL}, fixed design (adapt=False): closed-loop x_m/x_d on "
                                          f"the true nominal and {n_perturbed} perturbed plants",
                                    magnitude_ylabel="|x_m/x_d| (dB)")


def goal_figure(entry: dict, path):
    """J1_signed and J2_true of every model-based-fffb run against the goals (one dot per run)."""
    from rths.analysis.plots import _figure, save_figure

    fig, ax = _figure(1, 2, size=(10.0, 4.0))
    for j, (rname, per_case) in enumerate(entry["runs"].items()):
        for case, runs in per_case.items():
            rows = [runs["nominal"]] + runs["perturbed"]
            ok = [r for r in rows if not r.get("void")]
            x = [int(case) + 0.25 * (j - 1) + 0.04 * np.random.default_rng(i).standard_normal() for i, _ in enumerate(ok)]
            label = rname if case == next(iter(per_case)) else None
            ax[0, 0].plot(x, [r["J1_signed"] for r in ok], "o", ms=3, color=f"C{j}", label=label)
            ax[0, 1].plot(x, [r["J2_true"] for r in ok], "o", ms=3, color=f"C{j}", label=label)
    for sgn in (1, -1):
        ax[0, 0].axhline(sgn * GOAL_J1_SIGNED, color="r", lw=1, label="goal" if sgn > 0 else None)
    ax[0, 1].axhline(GOAL_J2_TRUE_PERTURBED, color="r", lw=1, label="goal, perturbed")
    ax[0, 1].axhline(GOAL_J2_TRUE_NOMINAL, color="r", lw=1, ls="--", label="goal, nominal")
    ax[0, 0].set_ylabel("J1_signed (ms), < 0: leads")
    ax[0, 1].set_ylabel("J2_true (%)")
    for a in ax[0]:
        a.set_xlabel("case")
        a.set_xticks([1, 2, 3, 4])
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    ax[0, 0].set_title(f"{GOAL}: every run (nominal and perturbed)")
    return save_figure(fig, path)


def stroke_figure(record, rname: str, case: int, model, path, scale: float = 0.4):
    """Why a run is void: the reference floor-1 displacement against the +/-7 mm stroke.

    Plots the exact reference response (``rths.sites.lab.tracking``'s ``record`` trajectory) and the
    measured displacement of the nominal model-based-fffb run.  The stroke limit applies to the
    actuator's true displacement, which follows the *hybrid* response, not the reference: a
    reference beyond the stroke voids an accurate controller, while a controller that distorts
    the response (a lead adds damping to it) may stay inside the stroke.
    """
    from rths.analysis.plots import _figure, save_figure
    from rths.controllers.base import design_controller
    from rths.experiments.vrths import run_case
    from rths.sites.lab.tracking import trajectory

    dt = 1.0 / 4096
    scaled = record.scaled(scale)
    traj = trajectory("record", dt=dt, record=scaled, case=case)
    res = run_case(case, design_controller(GOAL, dt, model=model), scaled)
    fig, ax = _figure(1, size=(9.0, 4.0))
    a = ax[0, 0]
    a.plot(traj.t, 1e3 * traj.x, lw=1.0, label="reference floor-1 displacement (exact)")
    a.plot(np.arange(res.run.xm.size) * dt, 1e3 * res.run.xm, lw=0.7, label=f"x_m, {GOAL} (nominal plant)")
    for sgn in (1, -1):
        a.axhline(sgn * 7.0, color="r", lw=1, label="stroke limit 7 mm" if sgn > 0 else None)
    k = int(np.argmax(np.abs(traj.x)))
    a.annotate(f"{1e3 * traj.x[k]:.2f} mm at {k * dt:.2f} s", (k * dt, 1e3 * traj.x[k]),
               xytext=(10, 0), textcoords="offset points", fontsize=8)
    a.set_xlabel("time (s)")
    a.set_ylabel("displacement (mm)")
    a.set_title(f"{rname} x {scale}, case {case}: "
                + ("VOID: " + res.criteria.get("void_reason", "") if res.void else "not void"), fontsize=9)
    a.legend(fontsize=8, loc="lower right")
    a.grid(True, alpha=0.3)
    return save_figure(fig, path)


def rewrite_markdown(json_path) -> str:
    """Regenerate the Markdown table next to a results JSON (after a change of the table format)."""
    data = json.loads(Path(json_path).read_text())
    md = markdown(data["controllers"], data["meta"])
    Path(json_path).with_suffix(".md").write_text(md)
    return md


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="El Centro only, 3 perturbed plants (20 for model-based-fffb)")
    ap.add_argument("--perturbed", type=int, default=None, help="perturbed plants per case (default 20; quick 3)")
    ap.add_argument("--goal-perturbed", type=int, default=20, help=f"perturbed plants for {GOAL} (default 20)")
    ap.add_argument("--controllers", default=None, help="comma-separated names (default: all registered)")
    ap.add_argument("--cases", default="1,2,3,4")
    ap.add_argument("--scale", type=float, default=0.4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", help="identified model file (default: identify the nominal plant)")
    ap.add_argument("--figures", action="store_true", help="also draw the tracking figure of model-based-fffb")
    ap.add_argument("--out", default=str(RESULTS), help="results folder")
    ap.add_argument("--name", default="controller_comparison", help="base name of the result files")
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                    help="controller option for every listed controller (JSON values), repeatable")
    ap.add_argument("--label", default=None,
                    help="table name of the (single) controller, e.g. 'model-based-fffb (fixed)'")
    ap.add_argument("--records", default=None,
                    help="comma-separated benchmark records (default: elcentro,kobe,morganhill; quick: elcentro)")
    args = ap.parse_args(argv)

    from tqdm import tqdm

    from rths.controllers.base import CONTROLLERS, available
    from rths.identification.siso import IdentifiedModel
    from rths.sites.lab.identification import identify_benchmark_plant

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = args.controllers.split(",") if args.controllers else list(available())
    options = {}
    for item in args.option:
        key, _, value = item.partition("=")
        try:
            options[key] = json.loads(value)
        except json.JSONDecodeError:
            options[key] = value
    if args.label and len(names) != 1:
        raise SystemExit("--label names one controller: give exactly one in --controllers")
    cases = [int(c) for c in args.cases.split(",")]
    n_pert = args.perturbed if args.perturbed is not None else (3 if args.quick else 20)
    rec_names = args.records.split(",") if args.records else (
        ["elcentro"] if args.quick else ["elcentro", "kobe", "morganhill"])
    records = load_records(rec_names)
    if args.model:
        model = IdentifiedModel.load(args.model)
    else:
        model = identify_benchmark_plant(dt=1.0 / 4096, seed=12345)
        model.save(out_dir / "controller_comparison_model.json")
    meta = {"records": list(records), "scale": args.scale, "cases": cases, "perturbed": n_pert,
            "goal_perturbed": args.goal_perturbed, "seed": args.seed, "quick": args.quick,
            "options": options,
            "model": {"num": model.num, "den": model.den, "meta": model.meta}}
    total = sum(len(records) * len(cases) * (1 + (args.goal_perturbed if n == GOAL else n_pert)) for n in names)
    table = {}
    t0 = time.perf_counter()
    with tqdm(total=total, unit="run", file=sys.stderr, desc="comparison") as bar:
        for name in names:
            key = args.label or name
            if name not in CONTROLLERS:
                table[key] = {"error": "not registered"}
                continue
            runs = run_controller(name, records, cases, args.goal_perturbed if name == GOAL else n_pert,
                                  model, args.seed, args.scale, bar, options=options)
            if "error" in runs:
                table[key] = runs
                continue
            wall = runs.pop("wall_s")
            summary = summarise(runs)
            table[key] = {"summary": summary, "goals": goals(summary), "wall_s": wall, "runs": runs,
                          "controller": name, "options": options}
    meta["wall_s"] = time.perf_counter() - t0
    (out_dir / f"{args.name}.json").write_text(json.dumps({"meta": meta, "controllers": table}, indent=1))
    md = markdown(table, meta)
    (out_dir / f"{args.name}.md").write_text(md)
    print(md)
    if args.figures:
        p = tracking_figure(model, out_dir / "model_based_fffb_tracking.png", seed=args.seed)
        print(f"wrote {p}")
        if "runs" in table.get(GOAL, {}):
            p = goal_figure(table[GOAL], out_dir / f"{args.name}_fffb_goals.png")
            print(f"wrote {p}")
            for rname, per_case in table[GOAL]["runs"].items():
                for case, runs in per_case.items():
                    if any(r.get("void") for r in [runs["nominal"]] + runs["perturbed"]):
                        p = stroke_figure(records[rname], rname, int(case), model,
                                          out_dir / f"void_{rname}_case{case}.png", args.scale)
                        print(f"wrote {p}")
    print(f"wrote {out_dir / args.name}.json and .md in {meta['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
