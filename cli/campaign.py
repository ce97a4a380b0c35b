"""``rths campaign``: many benchmark runs from one campaign file, batched, on Dask."""

from __future__ import annotations

import argparse
import json
import re
import sys

from rths.cli.common import FORMATTER, Progress, check_output, nonnegative_int, written
from rths.errors import UserError

_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://\S+$")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "campaign", help="run a campaign file: many benchmark runs, batched, on Dask", formatter_class=FORMATTER,
        description="Run every combination of a campaign file's axes (records, scales, cases, perturbed plants, "
                    "seeds, rates, integrators, controllers and their options) as batched lockstep loops on a "
                    "dask.distributed cluster: a LocalCluster on 127.0.0.1 by default, or an existing scheduler. "
                    "Prints the table (worst values over the cases, nominal and perturbed plants); a run that "
                    "fails is recorded with its error. Exit 1 if a run failed. See "
                    "examples/campaign_controller_comparison.toml.")
    p.add_argument("file", metavar="CAMPAIGN.toml", help="the campaign file")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=nonnegative_int("--workers"), default=None, metavar="N",
                       help="worker processes of a LocalCluster on 127.0.0.1 (default: one per core; 0: in this "
                            "process, without Dask)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (its workers need rths installed)")
    p.add_argument("--records-dir", metavar="DIR", help="folder of the record files (overrides campaign.records_dir)")
    p.add_argument("--json", metavar="FILE", help="write every run's result and the table as JSON")
    p.add_argument("--table", metavar="FILE.md", help="write the table as Markdown")
    p.add_argument("--quiet", action="store_true", help="no progress (a bar on a terminal, a status line every 5 s otherwise)")
    p.set_defaults(func=run)


def _load(args):
    from rths.experiments.campaign import load_campaign, parse_campaign

    if args.records_dir is None:
        return load_campaign(args.file)
    from pathlib import Path

    from rths.config.loader import read_toml_file

    p = Path(args.file)   # read the raw table, override records_dir, validate once
    data = read_toml_file(p, "campaign")
    if not Path(args.records_dir).is_dir():
        raise UserError(f"--records-dir {args.records_dir}: no such directory")
    data.setdefault("campaign", {})["records_dir"] = str(Path(args.records_dir).resolve())
    return parse_campaign(data, str(p), base_dir=p.resolve().parent)


def _reach(address: str, timeout: float = 3.0) -> None:
    """A scheduler that answers at ``tcp://HOST:PORT``, before any plant is identified."""
    import socket

    host, _, port = address.removeprefix("tcp://").rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except (OSError, ValueError) as exc:
        raise UserError(f"--scheduler {address}: no Dask scheduler answered ({exc}); start one with `dask scheduler`, "
                        "or drop --scheduler to run on this machine") from None


def run(args) -> int:
    from rths.experiments.campaign import execute, markdown_table

    campaign = _load(args)
    json_path = check_output(args.json, "--json")
    table_path = check_output(args.table, "--table", ".md")
    if args.scheduler is not None and not _ADDRESS.match(args.scheduler):
        raise UserError(f"--scheduler {args.scheduler!r}: give a scheduler address like tcp://HOST:8786")
    if args.scheduler is not None and args.scheduler.startswith("tcp://"):
        _reach(args.scheduler)
    if args.workers != 0 or args.scheduler:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise UserError("rths campaign runs on dask.distributed, which is not installed: "
                            "pip install 'rths[campaign]' (or run with --workers 0)") from None
    bar = Progress(f"rths campaign {campaign.campaign.name}", 0, unit="run", desc=campaign.campaign.name,
                   quiet=args.quiet)

    def progress(done, total):
        bar.update(done, total=total)

    def log(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr, flush=True)

    try:
        result = execute(campaign, workers=args.workers, scheduler=args.scheduler, progress=progress, log=log)
    finally:
        bar.close()
    table = markdown_table(result["table"])
    print(table, end="")
    runs = result["runs"]
    failed = [r for r in runs if r["error"] is not None]
    ex = result["execution"]
    print(f"{len(runs)} runs in {result['campaign']['tasks']} tasks, {ex['wall_s']:.1f} s wall "
          f"({ex.get('workers')} workers); {sum(bool(r['void']) for r in runs)} void, {len(failed)} failed")
    for r in failed[:5]:
        print(f"  failed: run {r['run']} ({r['controller']}, {r['record']}, case {r['case']}, plant {r['plant']}): "
              f"{r['error']}")
    if json_path:
        json_path.write_text(json.dumps(result, indent=1))
        written(json_path)
    if table_path:
        table_path.write_text(table)
        written(table_path)
    return 1 if failed else 0
