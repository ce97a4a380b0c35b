"""The fault matrix: every ``rths run --inject`` scenario, run for real, and what it ended in.

Each scenario runs the same short distributed test (benchmark case 1, El Centro x0.4, ``pi-lead``,
the emulated node behind ``udp:`` CAN, three processes over zenoh on 127.0.0.1, lockstep unless
``--realtime``) with the fault injected ``--at`` seconds after the start.  For each: the exit code,
the run's final state and reason, the detection time (from the injection to the first site that
reported the fault, on the coordinator's clock), the actuators' final state (the experimental
site's report, or the nodes' state read over the bus when that site is dead), the ramp to rest,
and the data kept: the steps each site's MCAP file holds when read back, against the steps run.

    nice -n 10 python bench/fault_matrix.py [--scenarios kill:numerical,diverge] [--realtime]

Prints a table and writes ``bench/results/fault_matrix.json`` and ``fault_matrix.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rths.analysis.recording import read_site
from rths.sites.lab.faults import SCENARIOS

OUT = Path(__file__).resolve().parent / "results"

TEST = """
[test]
name = "fault-{slug}"
mode = "{mode}"
rate_hz = 1024
duration_s = {duration}

[controller]
name = "pi-lead"

[experimental]
setup = "can"
bus = "udp:"
"""


def run_scenario(scenario: str, at: float, workdir: Path, *, realtime: bool = False, duration: float = 20.0) -> dict:
    """One ``rths run --inject`` in a fresh process; the row of the matrix."""
    slug = scenario.replace(":", "-")
    test = workdir / f"{slug}.toml"
    test.write_text(TEST.format(slug=slug, mode="realtime" if realtime else "lockstep", duration=duration))
    out = workdir / f"{slug}.json"
    runs = workdir / "runs"
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "rths", "run", str(test), "--inject", f"{scenario}@{at}",
                           "--runs-dir", str(runs), "--json", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    wall = time.monotonic() - t0
    row = {"scenario": scenario, "exit_code": proc.returncode, "wall_s": round(wall, 2)}
    if not out.exists():
        row["error"] = (proc.stderr.strip().splitlines() or ["no summary"])[-1]
        return row
    s = json.loads(out.read_text())
    inj = s.get("inject") or {}
    row.update(state=s["state"], reason=s["reason"], actuators=s.get("actuators"),
               ramped=(s.get("rest") or {}).get("ramped"), detection_s=inj.get("detection_s"),
               detected_by=inj.get("detected_by"), injected=inj.get("detail"), inject_error=inj.get("error"),
               steps=(s.get("loop") or {}).get("steps"))
    run_dir = Path(s["run_dir"])
    kept = {}
    for site in ("numerical", "experimental"):
        path = run_dir / f"{site}.mcap"
        if not path.exists():
            kept[site] = None
            continue
        try:
            rec = read_site(path)
            k = rec.streams.get("daq", {}).get("k")
            kept[site] = {"daq_steps": int(len(k)) if k is not None else 0, "complete": rec.complete,
                          "notes": rec.notes[:2]}
        except (ValueError, OSError) as exc:
            kept[site] = {"error": str(exc)}
    row["recorded"] = kept
    tracebacks = [name for name in ("numerical", "experimental", "emulator")
                  if (run_dir / f"{name}.log").exists() and "Traceback" in (run_dir / f"{name}.log").read_text()]
    row["tracebacks"] = tracebacks + (["rths run"] if "Traceback" in proc.stderr else [])
    return row


def markdown(rows: list[dict]) -> str:
    lines = ["| scenario | detection | detected by | actuators | ramp to rest | run state | exit | MCAP daq steps num/exp |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rec = r.get("recorded") or {}

        def steps(site):
            v = rec.get(site)  # noqa: B023 - called within this iteration
            return "-" if not v else str(v.get("daq_steps", "?")) + ("" if v.get("complete", True) else " (recovered)")

        det = r.get("detection_s")
        by = (r.get("detected_by") or "-").split(":")[0]
        lines.append(f"| {r['scenario']} | {'-' if det is None else f'{det * 1e3:.0f} ms'} | {by} | "
                     f"{r.get('actuators') or '-'} | {'yes' if r.get('ramped') else 'no'} | {r.get('state', '-')} | "
                     f"{r['exit_code']} | {steps('numerical')}/{steps('experimental')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--at", type=float, default=2.0, help="seconds after the start")
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--out", default=str(OUT / "fault_matrix.json"))
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in args.scenarios.split(","):
            row = run_scenario(scenario, args.at, Path(tmp), realtime=args.realtime)
            rows.append(row)
            print(json.dumps(row), flush=True)
    md = markdown(rows)
    print(md)
    result = {"machine": platform.node(), "cpus": os.cpu_count(), "load_avg_at_start": os.getloadavg(),
              "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "mode": "realtime" if args.realtime else "lockstep",
              "inject_at_s": args.at, "rows": rows}
    Path(args.out).write_text(json.dumps(result, indent=2))
    Path(args.out).with_suffix(".md").write_text(md + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
