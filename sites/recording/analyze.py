"""``rths analyze RUN_DIR|FILE.mcap [--json FILE] [--plots DIR]``: the analysis of a run, from its files.

Reads every site's recording (:func:`rths.analysis.recording.read_recording`; a file cut short by
a killed site is recovered chunk by chunk and says so), merges them by step index, recomputes
the criteria (:func:`rths.analysis.recording.criteria_from_recording`) and draws tracking, error,
force-displacement, tracking frequency response and loop timing
(:func:`rths.analysis.recording_plots.plot_recording`).  The JSON written with ``--json`` holds
the same ``"criteria"`` object as the live run's ``summary.json`` (with several labs, its
``"interfaces"`` too: each lab's file names its lab and the actuator column it drove).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

__all__ = ["analyze", "analyze_main", "add_analyze_arguments"]


def analyze(source, *, plots_dir=None, numerical: str | None = None, experimental: str | None = None) -> dict:
    """Analyse a run directory or one recording; returns the JSON-ready result.

    ``{"source", "sites": {site: {"path", "complete", "chunks", "messages", "notes"}},
    "criteria": {...}, "plots": {name: path}, "notes": [...]}``; ``plots_dir`` None draws nothing.
    """
    from rths.analysis.recording import criteria_from_recording, read_recording

    rec = read_recording(source)
    out = {"source": str(rec.source), "sites": {}, "criteria": None, "plots": {}, "notes": rec.notes}
    for name, s in rec.sites.items():
        out["sites"][name] = {"path": str(s.path), "complete": s.complete, "chunks": s.chunks,
                              "messages": {k: int(v["k"].size) for k, v in s.streams.items()}
                              | ({"events": len(s.events)} if s.events else {}),
                              "notes": list(s.notes)}
    out["criteria"] = criteria_from_recording(rec, numerical=numerical, experimental=experimental)
    if plots_dir is not None:
        from rths.analysis.recording_plots import plot_recording

        out["plots"] = {k: str(v) for k, v in plot_recording(rec, plots_dir, numerical=numerical,
                                                             experimental=experimental).items()}
    return out


def add_analyze_arguments(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The ``rths analyze`` arguments."""
    ap.add_argument("source", help="a run directory (one .mcap per site) or one .mcap file")
    ap.add_argument("--json", default=None, metavar="FILE", help="write the criteria and what was read here")
    ap.add_argument("--plots", default=None, metavar="DIR",
                    help="folder for the PNG figures (default: the run directory, or the file's folder)")
    ap.add_argument("--no-plots", action="store_true", help="draw no figures")
    ap.add_argument("--numerical", default=None, help="name of the numerical site (default: found from the streams)")
    ap.add_argument("--experimental", default=None, help="name of the experimental site (default: found)")
    return ap


def _fmt(v) -> str:
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


def analyze_main(args) -> int:
    """``rths analyze``: print the criteria, write ``--json`` and the figures; returns the exit status."""
    from rths.errors import UserError

    src = Path(args.source)
    if not src.exists():
        raise UserError(f"{src}: no such run directory or recording")
    plots = None if args.no_plots else Path(args.plots) if args.plots else (src if src.is_dir() else src.parent)
    try:
        res = analyze(src, plots_dir=plots, numerical=args.numerical, experimental=args.experimental)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    for name, s in res["sites"].items():
        state = "complete" if s["complete"] else "recovered (no footer)"
        print(f"{name}: {s['path']} {state}, {s['chunks']} chunks, "
              + ", ".join(f"{k} {v}" for k, v in s["messages"].items()))
    for note in res["notes"]:
        print(f"note: {note}")
    crit = res["criteria"]
    print("  ".join(f"{k} {_fmt(v)}" for k, v in crit.items() if k not in ("void_reason", "interfaces")))
    for lab, one in (crit.get("interfaces") or {}).items():   # several labs: each interface's tracking
        print(f"  interface {lab}: " + "  ".join(f"{k} {_fmt(v)}" for k, v in one.items()))
    if crit.get("void"):
        print(f"void: {crit.get('void_reason')}")
    for name, p in res["plots"].items():
        print(f"{name}: {p}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
        print(f"wrote {args.json}")
    return 0
