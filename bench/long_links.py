"""Benchmark case 1 over long links: the pre-test check and the three time-scale policies.

In-process simulations of the link (:mod:`rths.sites.loop.link_sim`): the WAN model's delay
distributions applied to every message in a simulated clock, not real sockets.  For El Centro
x0.4 (the benchmark's own record), the ``model-based-fffb`` controller designed from an
identified model, and links of 5, 20 +/- 2, 60 +/- 10 and 150 +/- 30 ms of *round trip*
(each direction half the delay, jitter / sqrt(2), normal, seeded; zenoh's tcp link: in order):

* the critical delay of every benchmark case (ideal actuator, ``none``, ``pi``, ``pi-lead`` on
  the benchmark plant, ``model-based-fffb`` from its sampled impulse response), with the exact
  discrete-time check for ``pi-lead``;
* per link: the pre-test probe (round trip p50/p99), the predicted margin and the policy advice;
  plain ``realtime`` forced (goes unstable or void where the margin is negative);
  ``continuous`` (J4-J9 against the local lockstep run, the slowdown); ``predicted`` at 20 and
  60 ms (criteria against the local run, the Smith predictor's model error and margin);
* a figure: J2 and J4 against the link's round trip, per policy.

Writes ``bench/results/long_links.json`` and ``bench/results/long_links.png``.  The 150 ms
continuous run simulates about an hour of lab time and takes minutes; run it under
``nice -n 10`` on a shared machine.

    python bench/long_links.py [--seconds S] [--links 5,20,60,150] [--record PATH]
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from rths.analysis.criteria import evaluate
from rths.analysis.stability import (
    critical_delay,
    discrete_critical_delay,
    partition_margin,
    recommend_policy,
    sampled_lab,
    smith_loop,
    vrths_margin,
)
from rths.bus.link_model import WanProfile
from rths.controllers.base import design_controller
from rths.emulator import BENCHMARK_PARAMS
from rths.emulator.setup import benchmark_setup
from rths.emulator.transfer_system import LinearTransferSystem
from rths.experiments.vrths import identify_nominal
from rths.sites.loop.hybrid import run_hybrid
from rths.sites.loop.link_sim import continuous_pace, probe_round_trip, simulate_continuous, simulate_predicted, simulate_realtime
from rths.sites.loop.local import LocalSite
from rths.sites.loop.timescale import ModelLab, ModelPlant
from rths.structures.benchmark import reference_response, vrths_case
from rths.structures.ground_motion import read_csv
from rths.structures.integrators import make_integrator
from rths.structures.substructure import IntegratedSubstructure

DT = 1 / 4096
RECORD = Path("/work/shared/data/vrths-benchmark/elcentro.csv")
if not RECORD.exists():  # a clone next to the team's shared folder (../shared)
    RECORD = Path(__file__).resolve().parents[2] / "shared" / "data" / "vrths-benchmark" / "elcentro.csv"
LINKS = {5: (5.0, 0.0), 20: (20.0, 2.0), 60: (60.0, 10.0), 150: (150.0, 30.0)}
CONTINUOUS_RATIO = 16          # numerical step 1/256 s under continuous
CONTINUOUS_LIMIT = 0.8         # extrapolate up to 80 % of a step before holding
PREDICTED_AT = (20, 60)
J = ("J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9")


def _crit(c: dict) -> dict:
    """Criteria rounded for the JSON (None where undefined, e.g. a record of zeros)."""
    return {k: round(float(c[k]), 3) if math.isfinite(c[k]) else None for k in J if k in c}


def _minus(crit, base, keys):
    if crit is None:
        return None
    return {k: None if crit[k] is None or base[k] is None else round(crit[k] - base[k], 3) for k in keys}


def margins_table(model, ctrl) -> dict:  # noqa: ARG001 - the caller's signature
    """Critical round-trip link delay (ms) of every case for each lab model."""
    out = {}
    fffb_lab = sampled_lab(copy.deepcopy(ctrl), LinearTransferSystem(BENCHMARK_PARAMS, DT))
    for case in (1, 2, 3, 4):
        bc = vrths_case(case)
        row = {}
        for name in ("ideal", "none", "pi", "pi-lead"):
            m = vrths_margin(case, name, dt=DT)
            row[name] = {"link_delay_ms": m.link_delay_s * 1e3, "stable_at_zero": m.stable_at_zero,
                         "freq_hz": m.freq_hz}
        m = partition_margin(bc.numerical, bc.Gamma, fffb_lab, dt=DT)
        row["model-based-fffb"] = {"link_delay_ms": m.link_delay_s * 1e3, "stable_at_zero": m.stable_at_zero,
                                   "freq_hz": m.freq_hz}
        row["pi-lead_discrete_first_unstable_periods"] = discrete_critical_delay(case, "pi-lead", dt=DT)
        out[str(case)] = row
    return out


def numerical(bc, ag, h, integrator="rk4", specimen=None) -> IntegratedSubstructure:
    M, C, K = bc.numerical.M.copy(), bc.numerical.C.copy(), bc.numerical.K
    if specimen is not None:  # continuous: the specimen's mass and damping move to the model
        M[0, 0] += specimen["m"]
        C[0, 0] += specimen["c"]
    load = np.outer(ag, -bc.reference.M @ bc.iota)
    return IntegratedSubstructure(make_integrator(integrator, M, C, K, h), load, bc.Gamma)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=None, help="truncate the record (default: all of it)")
    ap.add_argument("--links", default="5,20,60,150", help="round trips (ms) among 5, 20, 60, 150")
    ap.add_argument("--record", default=str(RECORD))
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "long_links.json"))
    args = ap.parse_args()
    if not Path(args.record).exists():
        print(f"skipped: the benchmark's El Centro record {args.record} is absent (it lives in the team's shared "
              "data, not in the repository); pass --record PATH", file=sys.stderr)
        return 2
    links = [int(v) for v in args.links.split(",")]
    t_start = time.perf_counter()
    rec = read_csv(args.record).scaled(0.4)
    bc = vrths_case(1)

    model = identify_nominal(DT)
    ctrl = design_controller("model-based-fffb", DT, model=model)
    print("critical round-trip delay (ms) of each case, benchmark plant:")
    margins = margins_table(model, ctrl)
    for case, row in margins.items():
        print(f"  case {case}: " + ", ".join(f"{k} {v['link_delay_ms']:+.1f}" for k, v in row.items() if isinstance(v, dict))
              + f"; pi-lead discrete: first unstable at {row['pi-lead_discrete_first_unstable_periods']} periods")

    def record_at(h):
        ag = rec.resampled(1 / h).accel
        return ag if args.seconds is None else ag[: int(args.seconds / h)]

    ag1 = record_at(DT)
    xr1 = reference_response(bc, BENCHMARK_PARAMS, ag1, DT)
    h_c = CONTINUOUS_RATIO * DT
    ag_c = record_at(h_c)
    xr_c = reference_response(bc, BENCHMARK_PARAMS, ag_c, h_c)
    local = run_hybrid(numerical(bc, ag1, DT), LocalSite(ctrl, benchmark_setup(dt=DT, seed=0)))
    local_c = _crit(evaluate(DT, local.xd, local.xm, local.x_hybrid, xr1))
    print(f"local lockstep: {local_c}")

    true_lab = sampled_lab(copy.deepcopy(ctrl), LinearTransferSystem(BENCHMARK_PARAMS, DT))
    model_lab = sampled_lab(copy.deepcopy(ctrl), ModelPlant(model, DT))
    fffb_margin = partition_margin(bc.numerical, bc.Gamma, true_lab, dt=DT)
    smith = critical_delay(smith_loop(bc.numerical, bc.Gamma, true_lab, model_lab), w_range=(1e-2, 0.999 * math.pi / DT),
                           inherent_s=true_lab.sampling_delay(DT), name="smith")
    print(f"model-based-fffb: critical round trip {fffb_margin.link_delay_s * 1e3:.1f} ms; with the Smith predictor "
          f"on the identified model: {smith.link_delay_s * 1e3:.0f} ms")

    out_links = []
    for ms in links:
        rtt, jit = LINKS[ms]
        up = WanProfile.round_trip(rtt, jit, seed=10 * ms + 1)
        down = WanProfile.round_trip(rtt, jit, seed=10 * ms + 2)
        rt_probe, one_way, _ = probe_round_trip(up, down, n=4096, spacing_s=DT)
        pp_probe, _, _ = probe_round_trip(up, down, n=500, spacing_s=None)
        advice = recommend_policy(fffb_margin, rt_probe, step_s=h_c, extrapolation_limit=CONTINUOUS_LIMIT, smith=smith)
        entry = {"link": f"{rtt:g} +/- {jit:g} ms", "rtt_ms": rtt, "rtt_jitter_ms": jit,
                 "one_way": up.model_dump(include={"delay_ms", "jitter_ms"}),
                 "probe_rtt_stream": rt_probe.as_dict(), "probe_rtt_ping_pong": pp_probe.as_dict(),
                 "predicted_margin_ms": advice.margin_s * 1e3 if math.isfinite(advice.margin_s) else None,
                 "realtime_admissible": advice.realtime_ok, "allowed": list(advice.allowed), "advice": advice.text}
        print(f"\nlink {entry['link']}: probe p50 {rt_probe.p50_s * 1e3:.1f} p99 {rt_probe.p99_s * 1e3:.1f} ms -> {advice.text}")

        run = simulate_realtime(numerical(bc, ag1, DT), benchmark_setup(dt=DT, seed=0), ctrl, up, down)
        entry["realtime_forced"] = {"void": run.void, "void_reason": run.void_reason, "sim_s": run.sim_s,
                                    "criteria": None if run.void else _crit(run.criteria(xr1))}
        print(f"  realtime (forced): {'VOID: ' + run.void_reason if run.void else entry['realtime_forced']['criteria']}")

        pace = continuous_pace(pp_probe.p99_s, h_c, DT, CONTINUOUS_LIMIT)
        sp = model.specimen
        t0 = time.perf_counter()
        run = simulate_continuous(numerical(bc, ag_c, h_c, "cr", sp), benchmark_setup(dt=DT, seed=0), ctrl, up, down,
                                  pace, extrapolation_limit=CONTINUOUS_LIMIT, rate_forces=(sp["m"], sp["c"]))
        crit = None if run.void else _crit(run.criteria(xr_c))
        entry["continuous"] = {"void": run.void, "void_reason": run.void_reason, "pace_periods_per_step": pace,
                               "planned_slowdown": pace / CONTINUOUS_RATIO, "slowdown": run.slowdown,
                               "lab_s": run.lab_s, "criteria": crit, "counters": run.counters,
                               "wall_s": time.perf_counter() - t0,
                               "J4_J9_minus_local": _minus(crit, local_c, J[3:])}
        print(f"  continuous: slowdown {run.slowdown:.1f}x ({run.lab_s:.0f} s of lab time), {crit}")

        if ms in PREDICTED_AT:
            ml = ModelLab(copy.deepcopy(ctrl), model, DT)
            playout = one_way.p99_s + 0.002
            run = simulate_predicted(numerical(bc, ag1, DT), benchmark_setup(dt=DT, seed=0), ctrl, up, down, ml,
                                     playout_s=playout, extrapolate_s=0.01, hold_s=0.1)
            crit = None if run.void else _crit(run.criteria(xr1))
            entry["predicted"] = {"void": run.void, "void_reason": run.void_reason, "slowdown": run.slowdown,
                                  "criteria": crit, "counters": run.counters,
                                  "minus_local": _minus(crit, local_c, J),
                                  "late_events": run.events[:20]}
            print(f"  predicted: playout {playout * 1e3:.1f} ms, Smith model error "
                  f"{run.counters['smith_model_error'] * 100:.2f} %, late {run.counters['late']}, {crit}")
        out_links.append(entry)

    out = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
           "note": "in-process simulations of the link (WAN model in a simulated clock); figures taken on a loaded "
                   "2-core machine shared by many engineers",
           "case": 1, "record": Path(args.record).name, "scale": 0.4, "seconds": args.seconds,
           "controller": "model-based-fffb", "dt": DT, "continuous": {"step_s": h_c, "integrator": "cr",
                                                                      "extrapolation_limit": CONTINUOUS_LIMIT},
           "margins_ms_by_case": margins, "fffb_critical_rtt_ms": fffb_margin.link_delay_s * 1e3,
           "smith_critical_rtt_ms": None if not math.isfinite(smith.link_delay_s) else smith.link_delay_s * 1e3,
           "local": local_c, "links": out_links, "wall_s": time.perf_counter() - t_start}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"\nwrote {args.out}")
    plot(out, Path(args.out).with_suffix(".png"))
    return 0


def plot(out: dict, path: Path) -> None:
    """J2 and J4 against the link's round trip, per policy (a void run drawn as an x at the top)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key in zip(axes, ("J2", "J4")):
        top = 1.0
        series = {}
        for link in out["links"]:
            for pol, label in (("realtime_forced", "realtime (forced)"), ("continuous", "continuous"),
                               ("predicted", "predicted")):
                if pol in link:
                    c = link[pol]["criteria"]
                    y = None if c is None else c[key]
                    series.setdefault(label, []).append((link["rtt_ms"], y))
                    if y is not None:
                        top = max(top, y)
        for (label, pts), mk in zip(series.items(), ("o", "s", "^")):
            ok = [(x, y) for x, y in pts if y is not None]
            if ok:
                ax.plot(*zip(*ok), marker=mk, label=label)
            bad = [x for x, y in pts if y is None]
            if bad:
                ax.plot(bad, [top * 1.3] * len(bad), "x", ms=10, color="k",
                        label=f"{label}: void" if label.startswith("realtime") else None)
        if out["local"][key] is not None:
            ax.axhline(out["local"][key], color="grey", ls="--", label="local lockstep")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("link round trip (ms)")
        ax.set_ylabel(f"{key} (%)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("benchmark case 1, El Centro x0.4, model-based-fffb: policies over emulated links (simulated clock)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    raise SystemExit(main())
