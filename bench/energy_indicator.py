"""The energy stability indicator on the virtual RTHS benchmark: does it fire before the stroke limit?

For every case (1-4) and each El Centro record x0.4 (the built-in one, and the benchmark's own
``elcentro.csv`` when ``../shared/data/vrths-benchmark`` is there):

* ``none`` (no compensation: 20-25 ms of plant delay, the loop diverges on purpose): the time the
  indicator fires, the time the stroke limit is reached, the lead between them and the peak
  measured displacement when it fired;
* ``pi-lead`` and ``model-based-fffb`` (stable runs): whether it fired (a false alarm) and the
  largest loss factor it saw, against the threshold and the case's critical loss factor.

Also the cost of ``update()`` per sample, with the baseline of an empty method call measured in
the same run.  Prints a table, writes ``bench/results/energy_indicator.json`` and a figure
``bench/results/energy_indicator.png`` (case 1, built-in record: displacement, created energy and
loss factor against time, the firing and the stroke limit marked).

    python bench/energy_indicator.py [--threshold 0.2] [--window 1.0] [--no-plot]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from rths.analysis.energy import (
    DEFAULT_MIN_ENERGY,
    DEFAULT_THRESHOLD,
    DEFAULT_WINDOW,
    EnergyIndicator,
    critical_loss_factor,
    interface_energy,
)
from rths.controllers.base import design_controller
from rths.emulator import BENCHMARK_PARAMS
from rths.experiments.vrths import identify_nominal, run_case
from rths.structures.benchmark import vrths_case
from rths.structures.ground_motion import elcentro, read_csv

DT = 1 / 4096
OUT = Path(__file__).resolve().parent / "results"
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "vrths-benchmark" / "elcentro.csv"
STROKE = 7e-3


def _records() -> dict:
    recs = {"elcentro-builtin": elcentro().scaled(0.4)}
    for candidate in (SHARED, Path("/work/shared/data/vrths-benchmark/elcentro.csv")):
        if candidate.is_file():
            recs["elcentro-benchmark"] = read_csv(candidate).scaled(0.4)
            break
    else:
        print("benchmark record elcentro.csv not found beside the repository: built-in El Centro only")
    return recs


def _stream(run, args):
    """Feed a recorded run through the indicator sample by sample (it is causal: as online)."""
    ind = EnergyIndicator(DT, threshold=args.threshold, window=args.window, min_energy=args.min_energy)
    eta = np.empty(run.steps)
    update = ind.update
    for k, (xd, xm, fm) in enumerate(zip(run.xd.tolist(), run.xm.tolist(), run.fm.tolist())):
        update(k, xd, xm, fm)
        eta[k] = ind.loss_factor
    return ind, eta


def _critical(case: int) -> float:
    ref = vrths_case(case).partition.reference
    ke = np.zeros_like(ref.K)
    ke[0, 0] = BENCHMARK_PARAMS.ke
    return critical_loss_factor(ref.M, ref.C, ref.K, ke)


def cost_us(n: int = 50_000, repeats: int = 10) -> dict:
    """Microseconds per update() on a delayed sinusoid, and per empty method call (the baseline).

    The minimum over ``repeats`` passes, alternating the two, so that a loaded machine inflates
    neither figure more than the other."""
    t = np.arange(n) * DT
    w = 2 * math.pi * 3.61
    xs = list(zip((1e-3 * np.sin(w * t)).tolist(), (1e-3 * np.sin(w * (t - 0.02))).tolist(),
                  (1190.0 * np.sin(w * (t - 0.02))).tolist()))

    class Empty:
        def update(self, k, xd, xm, fm):  # noqa: ARG002 - the interface's signature
            return self

    objects = {"empty_call": Empty(), "update": EnergyIndicator(DT, threshold=10.0)}
    out = {name + "_us": math.inf for name in objects}
    for _ in range(repeats):
        for name, obj in objects.items():
            if isinstance(obj, EnergyIndicator):
                obj.reset()
            fn = obj.update
            t0 = time.perf_counter()
            for k, (a, b, c) in enumerate(xs):
                fn(k, a, b, c)
            out[name + "_us"] = min(out[name + "_us"], (time.perf_counter() - t0) / n * 1e6)
    out["update_minus_empty_us"] = out["update_us"] - out["empty_call_us"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD)
    ap.add_argument("--window", type=float, default=DEFAULT_WINDOW)
    ap.add_argument("--min-energy", type=float, default=DEFAULT_MIN_ENERGY)
    ap.add_argument("--no-plot", action="store_true")
    args = ap.parse_args()

    fffb = design_controller("model-based-fffb", DT, identify=identify_nominal)  # one design from the identified nominal plant
    results = {"threshold": args.threshold, "window_s": args.window, "min_energy_J": args.min_energy,
               "rate_hz": 1 / DT, "machine": platform.node(), "runs": []}
    figure_data = None
    print(f"threshold {args.threshold:g}, window {args.window:g} s, min energy {args.min_energy:g} J")
    print(f"{'record':<20} {'case':>4} {'controller':<17} {'void at s':>9} {'fired at s':>10} {'lead s':>7} "
          f"{'|xm| at fire mm':>15} {'max eta':>7} {'eta_crit':>8}")
    for rname, rec in _records().items():
        for case in (1, 2, 3, 4):
            crit = _critical(case)
            for cname in ("none", "pi-lead", "model-based-fffb"):
                controller = fffb if cname == "model-based-fffb" else cname
                run = run_case(case, controller, rec).run
                ind, eta = _stream(run, args)
                void_s = run.steps * DT if run.void else None
                fired_s = ind.fired_at * DT if ind.fired else None
                lead = (void_s - fired_s) if (void_s is not None and fired_s is not None) else None
                x_fire = float(np.max(np.abs(run.xm[: ind.fired_at + 1]))) if ind.fired else None
                full = np.arange(run.steps) >= ind.window_steps
                entry = {"record": rname, "case": case, "controller": cname, "void": run.void,
                         "void_reason": run.void_reason, "void_s": void_s, "fired": ind.fired, "fired_s": fired_s,
                         "lead_s": lead, "peak_xm_at_fire_mm": None if x_fire is None else x_fire * 1e3,
                         "peak_xm_mm": float(np.max(np.abs(run.xm))) * 1e3,
                         "max_loss_factor": float(eta[full].max()) if full.any() else None,
                         "critical_loss_factor": crit, "created_energy_J": ind.energy}
                results["runs"].append(entry)
                print(f"{rname:<20} {case:>4} {cname:<17} {f'{void_s:.3f}' if void_s is not None else '-':>9} "
                      f"{f'{fired_s:.3f}' if fired_s is not None else '-':>10} "
                      f"{f'{lead:.3f}' if lead is not None else '-':>7} "
                      f"{'%.2f' % (x_fire * 1e3) if x_fire is not None else '-':>15} "
                      f"{entry['max_loss_factor'] or 0:>7.3f} {crit:>8.3f}", flush=True)
                if rname == "elcentro-builtin" and case == 1 and cname in ("none", "pi-lead"):
                    figure_data = figure_data or {}
                    figure_data[cname] = (run, ind, eta)
    unstable = [r for r in results["runs"] if r["controller"] == "none"]
    stable = [r for r in results["runs"] if r["controller"] != "none"]
    results["summary"] = {
        "unstable_runs": len(unstable),
        "fired_before_the_limit": sum(1 for r in unstable if r["fired"] and r["void"] and r["lead_s"] > 0),
        "min_lead_s": min((r["lead_s"] for r in unstable if r["lead_s"] is not None), default=None),
        "max_peak_xm_at_fire_mm": max((r["peak_xm_at_fire_mm"] for r in unstable if r["fired"]), default=None),
        "stable_runs": len(stable),
        "false_alarms": sum(1 for r in stable if r["fired"]),
        "max_loss_factor_stable": max(r["max_loss_factor"] for r in stable),
    }
    results["cost"] = cost_us()
    s = results["summary"]
    print(f"\nunstable runs: {s['fired_before_the_limit']}/{s['unstable_runs']} fired before the stroke limit, "
          f"at least {s['min_lead_s']:.2f} s before it, at |x_m| <= {s['max_peak_xm_at_fire_mm']:.2f} mm")
    print(f"stable runs: {s['false_alarms']}/{s['stable_runs']} false alarms, largest loss factor "
          f"{s['max_loss_factor_stable']:.3f} (threshold {args.threshold:g})")
    c = results["cost"]
    print(f"update(): {c['update_us']:.2f} us per sample; an empty method call {c['empty_call_us']:.2f} us "
          f"(same run): {c['update_minus_empty_us']:.2f} us of work")
    OUT.mkdir(exist_ok=True)
    (OUT / "energy_indicator.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {OUT / 'energy_indicator.json'}")
    if not args.no_plot and figure_data:
        plot(figure_data, args, OUT / "energy_indicator.png")
        print(f"wrote {OUT / 'energy_indicator.png'}")


def plot(data: dict, args, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run, ind, eta = data["none"]
    t = run.t
    energy = interface_energy(run.xd, run.xm, run.fm)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax = axes[0]
    ax.plot(t, run.xd * 1e3, lw=0.8, label="x_d (numerical)")
    ax.plot(t, run.xm * 1e3, lw=0.8, label="x_m (measured)")
    for sign in (1, -1):
        ax.axhline(sign * STROKE * 1e3, color="k", ls=":", lw=0.8)
    ax.set_ylabel("displacement (mm)")
    ax.set_title("vRTHS case 1, El Centro x0.4, no compensation (unstable on purpose)")
    ax = axes[1]
    ax.plot(t, energy.created, label="created by the interface (cumulative)")
    ax.plot(t, energy.numerical, lw=0.8, label="delivered to the numerical substructure")
    ax.set_ylabel("energy (J)")
    ax = axes[2]
    ax.plot(t, eta, label="loss factor, no compensation")
    if "pi-lead" in data:
        stable_run, _, stable_eta = data["pi-lead"]
        n = min(len(stable_eta), len(t))
        ax.plot(stable_run.t[:n], stable_eta[:n], lw=0.8, label="loss factor, pi-lead (stable)")
    ax.axhline(args.threshold, color="r", ls="--", lw=0.8, label=f"threshold {args.threshold:g}")
    ax.set_ylabel(f"eta over {args.window:g} s")
    ax.set_xlabel("time (s)")
    ax.set_ylim(-0.2, 1.0)
    for ax in axes:
        if ind.fired:
            ax.axvline(ind.fired_at * DT, color="r", lw=1.0)
        if run.void:
            ax.axvline(run.steps * DT, color="k", lw=1.0)
        ax.legend(loc="upper left", fontsize=8)
    axes[0].text(ind.fired_at * DT if ind.fired else 0, STROKE * 1e3 * 0.8, " indicator fires", color="r", fontsize=8)
    axes[0].text(run.steps * DT, -STROKE * 1e3 * 0.9, " stroke limit", fontsize=8)
    axes[2].set_xlim(0, run.steps * DT + 0.5)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
