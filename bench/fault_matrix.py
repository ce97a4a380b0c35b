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

``--labs 2`` runs the test with two labs (the benchmark frame with its specimen at floor 1 in lab
A and a second one added at floor 2 in lab B, each behind its own ``udp:`` CAN bus and emulator:
five processes) and the faults of each site and each link (``kill:``/``stop:`` of the numerical
site and of each lab, ``cut:`` of each lab's link), into ``fault_matrix_labs.json`` and ``.md``:
every lab's actuators and ramp, and every site's MCAP read back.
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


#: the same test with two labs, each behind its own udp: bus and emulator
TWO_LABS = TEST.replace('[experimental]\nsetup = "can"\nbus = "udp:"\n',
                        '[experimental.A]\ninterface = [1]\nsetup = "can"\nbus = "udp:"\n\n'
                        '[experimental.B]\ninterface = [2]\nsetup = "can"\nbus = "udp:"\nseed = 1\n')
#: the two-lab matrix: each site killed and stopped, each lab's link cut
LAB_SCENARIOS = ("kill:numerical", "kill:experimental.A", "kill:experimental.B", "stop:numerical",
                 "stop:experimental.A", "stop:experimental.B", "cut:link:A", "cut:link:B")


def run_scenario(scenario: str, at: float, workdir: Path, *, realtime: bool = False, duration: float = 20.0,
                 labs: int = 1) -> dict:
    """One ``rths run --inject`` in a fresh process; the row of the matrix."""
    slug = scenario.replace(":", "-").replace(".", "-")
    test = workdir / f"{slug}.toml"
    template = TWO_LABS if labs == 2 else TEST
    test.write_text(template.format(slug=slug, mode="realtime" if realtime else "lockstep", duration=duration))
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
    rest = s.get("rest") or {}
    ramped = ({site: (r or {}).get("ramped") for site, r in rest.items()} if labs == 2 else rest.get("ramped"))
    row.update(state=s["state"], reason=s["reason"], actuators=s.get("actuators"),
               ramped=ramped, detection_s=inj.get("detection_s"),
               detected_by=inj.get("detected_by"), injected=inj.get("detail"), inject_error=inj.get("error"),
               steps=(s.get("loop") or {}).get("steps"), sites_stopped_s=inj.get("sites_stopped_s"))
    run_dir = Path(s["run_dir"])
    kept = {}
    sites = ("numerical", "experimental") if labs == 1 else ("numerical", "experimental.A", "experimental.B")
    for site in sites:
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
    tracebacks = [name for name in (*sites, "emulator", "emulator.A", "emulator.B")
                  if (run_dir / f"{name}.log").exists() and "Traceback" in (run_dir / f"{name}.log").read_text()]
    row["tracebacks"] = tracebacks + (["rths run"] if "Traceback" in proc.stderr else [])
    return row


def markdown_labs(rows: list[dict]) -> str:
    """The two-lab matrix: every lab's actuators and ramp, every site's MCAP."""
    lines = ["| scenario | detection | detected by | actuators A / B | ramp to rest A / B | run state | exit | "
             "MCAP daq steps num/A/B |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rec = r.get("recorded") or {}

        def steps(site, rec=rec):
            v = rec.get(site)
            return "-" if not v else str(v.get("daq_steps", "?")) + ("" if v.get("complete", True) else " (recovered)")

        det = r.get("detection_s")
        act = r.get("actuators") or {}
        ramp = r.get("ramped") or {}
        lab = ("experimental.A", "experimental.B")
        lines.append(f"| {r['scenario']} | {'-' if det is None else f'{det * 1e3:.0f} ms'} | "
                     f"{(r.get('detected_by') or '-').split(':')[0]} | {' / '.join(str(act.get(x) or '-') for x in lab)} | "
                     f"{' / '.join('yes' if ramp.get(x) else 'no' for x in lab)} | {r.get('state', '-')} | "
                     f"{r['exit_code']} | {'/'.join(steps(x) for x in ('numerical',) + lab)} |")
    return "\n".join(lines)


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
    ap.add_argument("--scenarios", default=None, help="comma-separated (default: every scenario of the matrix)")
    ap.add_argument("--at", type=float, default=2.0, help="seconds after the start")
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--labs", type=int, choices=(1, 2), default=1, help="the test's labs (2: the two-lab matrix)")
    ap.add_argument("--out", default=None, help="JSON file (default: bench/results/fault_matrix[_labs].json)")
    args = ap.parse_args(argv)
    scenarios = args.scenarios.split(",") if args.scenarios else list(SCENARIOS if args.labs == 1 else LAB_SCENARIOS)
    out = args.out or str(OUT / ("fault_matrix.json" if args.labs == 1 else "fault_matrix_labs.json"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in scenarios:
            row = run_scenario(scenario, args.at, Path(tmp), realtime=args.realtime, labs=args.labs)
            rows.append(row)
            print(json.dumps(row), flush=True)
    md = markdown(rows) if args.labs == 1 else markdown_labs(rows)
    print(md)
    result = {"machine": platform.node(), "cpus": os.cpu_count(), "load_avg_at_start": os.getloadavg(),
              "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "mode": "realtime" if args.realtime else "lockstep",
              "inject_at_s": args.at, "labs": args.labs, "rows": rows}
    Path(out).write_text(json.dumps(result, indent=2))
    Path(out).with_suffix(".md").write_text(md + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
