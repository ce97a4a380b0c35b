"""Benchmark: the long-link policies through real processes (``rths run`` over the emulated WAN).

``bench/long_links.py`` simulates the link on the lab's clock in one process.  This runs the
whole distributed test: benchmark case 1, El Centro x0.4, ``model-based-fffb`` at 1024 Hz, the
numerical and the experimental site as processes over zenoh on 127.0.0.1 with the user-space
relay (``rths.sites.distributed.wan``) between them, the plant in the experimental site's process
(``setup = "emulated"``: on two cores the CAN emulator's own process leaves the loop too little
CPU at this rate, see the README).

Runs, in this order:

- ``local``: real time without the relay (the baseline, same run);
- ``realtime --force`` over 20 +/- 2 ms: the pre-test check refuses it, forced it must void;
- ``predicted`` over 20 +/- 2 ms and 60 +/- 10 ms, ``--rounds`` times each.

For each: the outcome, the criteria, the lab's late targets and held steps, the jitter buffer's
playout, the Smith predictor's model error, missed cycles.

    python bench/long_links_sites.py [--rounds 2] [--seconds S]

Prints the figures, writes ``bench/results/long_links_sites.json`` and
``bench/results/long_links_sites.png`` (J2 and J4 against the link's round trip).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
LINKS = {"20 +/- 2 ms": (20.0, 2.0), "60 +/- 10 ms": (60.0, 10.0)}
CRITERIA = ("J2", "J2_true", "J3", "J4", "J5", "J6", "J7", "J8", "J9")


def _test(tmp: Path, seconds: float | None) -> Path:
    path = tmp / "long_links_sites.toml"
    duration = f"duration_s = {seconds:g}\n" if seconds else ""
    path.write_text('[test]\nname = "long-links-sites"\nmode = "realtime"\nrate_hz = 1024\n' + duration +
                    '[controller]\nname = "model-based-fffb"\n[identification]\nduration_s = 20\n'
                    '[experimental]\nsetup = "emulated"\n')
    return path


def run_once(test: Path, tmp: Path, label: str, flags: list[str], i: int) -> dict:
    out = tmp / f"run{i}.json"
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "rths", "run", str(test), "--runs-dir", str(tmp), "--json", str(out),
                    "--quiet", *flags], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    s = json.loads(out.read_text())
    loop = s.get("loop") or {}
    steps = loop.get("steps") or 0
    late = loop.get("late_data") or {}
    crit = s.get("criteria") or {}
    link = s.get("link") or {}
    return {"run": label, "flags": flags, "state": s["state"], "reason": s.get("reason"), "steps": steps,
            "wall_s": time.monotonic() - t0,
            "round_trip_ms": (link.get("round_trip") or {}).get("p50_ms"),
            "round_trip_p99_ms": (link.get("round_trip") or {}).get("p99_ms"),
            "criteria": {k: crit.get(k) for k in CRITERIA} if crit and crit.get("J2") is not None else None,
            "late_targets_percent": 100.0 * (loop.get("predicted_steps") or 0) / max(1, steps),
            "held_steps": loop.get("held_steps"),
                "missed_cycles_percent": 100.0 * (loop.get("missed_cycles") or 0) / max(1, steps),
            "playout_ms": late.get("playout_ms"), "smith_model_error": loop.get("smith_model_error")}


def plot(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key in zip(axes, ("J2", "J4")):
        for r in runs:
            kind = r["run"].split()[0]
            if not r["criteria"] or r["criteria"].get(key) is None or kind not in ("local", "predicted"):
                continue
            x = r["round_trip_ms"] or 0.0
            style = {"local": ("k", "s", "local real time"), "predicted": ("C0", "o", "predicted")}[kind]
            ax.plot(x, r["criteria"][key], marker=style[1], color=style[0], ls="", label=style[2])
        handles, labels = ax.get_legend_handles_labels()
        ax.legend(dict(zip(labels, handles)).values(), dict(zip(labels, handles)).keys(), fontsize=8)
        ax.set_xlabel("measured round trip p50 (ms)")
        ax.set_ylabel(f"{key} (%)")
        ax.grid(alpha=0.3)
    fig.suptitle("case 1, El Centro x0.4, model-based-fffb, real processes (realtime --force voids at 20 ms)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=None, help="of the record (default: all of it)")
    ap.add_argument("--out", default=str(HERE / "results" / "long_links_sites.json"))
    args = ap.parse_args(argv)
    plan = [("local", [])]
    plan.append(("realtime --force 20 +/- 2 ms", ["--wan-delay-ms", "20", "--wan-jitter-ms", "2", "--force"]))
    for _ in range(args.rounds):
        for name, (d, j) in LINKS.items():
            plan.append((f"predicted {name}", ["--wan-delay-ms", f"{d:g}", "--wan-jitter-ms", f"{j:g}", "--policy", "predicted"]))
    runs = []
    with tempfile.TemporaryDirectory(prefix="rths-long-links-sites-") as tmp:
        test = _test(Path(tmp), args.seconds)
        for i, (label, flags) in enumerate(plan):
            print(f"  [{i + 1}/{len(plan)}] {label}", file=sys.stderr, flush=True)
            runs.append(run_once(test, Path(tmp), label, flags, i))
            r = runs[-1]
            print(f"    {r['state']}: J2 {(r['criteria'] or {}).get('J2')}, J4 {(r['criteria'] or {}).get('J4')}, "
                  f"late targets {r['late_targets_percent']:.2f} %, Smith error {r['smith_model_error']}, "
                  f"{r['reason'] or ''}", file=sys.stderr, flush=True)
    local = runs[0]["criteria"] or {}
    for r in runs[1:]:
        if r["criteria"] and local:
            r["minus_local"] = {k: round(r["criteria"][k] - local[k], 3) for k in CRITERIA
                                if r["criteria"].get(k) is not None and local.get(k) is not None}
    predicted = [r for r in runs if r["run"].startswith("predicted")]
    out = {"date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "cpus": os.cpu_count(),
           "load_avg_at_end": os.getloadavg(), "rate_hz": 1024, "case": 1, "record": "elcentro x0.4",
           "controller": "model-based-fffb", "setup": "emulated", "runs": runs,
           "predicted_completed": f"{sum(r['state'] == 'completed' for r in predicted)} of {len(predicted)}"}
    Path(args.out).write_text(json.dumps(out, indent=2))
    plot(runs, Path(args.out).with_suffix(".png"))
    print(f"\n{'run':<30} {'state':<10} {'J2':>6} {'J4':>6} {'late %':>7} {'playout':>8} {'Smith err':>9}")
    for r in runs:
        c = r["criteria"] or {}
        fmt = lambda v, f=".2f": format(v, f) if isinstance(v, (int, float)) else "-"   # noqa: E731
        print(f"{r['run']:<30} {r['state']:<10} {fmt(c.get('J2')):>6} {fmt(c.get('J4')):>6} "
              f"{r['late_targets_percent']:7.2f} {fmt(r['playout_ms'], '.1f'):>8} {fmt(r['smith_model_error'], '.3f'):>9}")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
