"""``rths benchmark mr-damper``: the MR damper experiments' command (:mod:`rths.experiments.mr_damper`)."""

from __future__ import annotations

from pathlib import Path

from rths.cli.common import controller_name
from rths.experiments.mr_damper.model import RATE_HZ
from rths.experiments.mr_damper.runs import load_record_by_name
from rths.experiments.mr_damper.studies import format_table, run_mr_damper_benchmark


def add_benchmark_parser(subparsers):
    """Add ``mr-damper`` to the ``rths benchmark`` sub-parsers; returns the parser.

    The handler is :func:`benchmark_command` (``set_defaults(func=...)``).
    """
    p = subparsers.add_parser(
        "mr-damper", help="MR damper: semi-active RTHS of a three-storey building, force tracking, CSI",
        description="RTHS of a three-storey building with a 200 kN MR damper at its first storey "
                    "(uncontrolled, passive-off, passive-on, clipped-optimal with and without command "
                    "shaping), the damper's force tracking, and the actuator's response across currents.")
    p.add_argument("--records", default="elcentro,kobe", help="comma-separated records (default elcentro,kobe)")
    p.add_argument("--record-dir", help="directory holding NAME.csv for each record (the benchmark's records)")
    p.add_argument("--scale", type=float, default=0.4, help="ground-motion scale factor (default 0.4)")
    p.add_argument("--rate", type=float, default=RATE_HZ, help=f"loop rate in Hz (default {RATE_HZ:g})")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    p.add_argument("--controller", default="model-based-fffb", type=controller_name(), metavar="NAME",
                   help="actuator controller (default model-based-fffb)")
    p.add_argument("--q-drift", type=float, default=None, help="LQR weight on the storey drifts (default 1)")
    p.add_argument("--no-reference", action="store_true", help="skip the ideal-actuator reference runs")
    p.add_argument("--no-force-tracking", action="store_true", help="skip the force-tracking exercise")
    p.add_argument("--no-csi", action="store_true", help="skip the control-structure interaction runs")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--plot", metavar="PREFIX", help="write PREFIX_*.png figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=benchmark_command)
    return p

def _check_args(args) -> list[str]:
    from rths.errors import UserError

    records = [r.strip() for r in args.records.split(",") if r.strip()]
    if not records:
        raise UserError(f"--records must name at least one record, got {args.records!r}")
    if not args.scale > 0:
        raise UserError(f"--scale must be positive, got {args.scale}")
    if not args.rate > 0:
        raise UserError(f"--rate must be a positive sample rate in Hz, got {args.rate}")
    if args.q_drift is not None and not args.q_drift > 0:
        raise UserError(f"--q-drift must be positive, got {args.q_drift}")
    if args.record_dir is not None and not Path(args.record_dir).is_dir():
        raise UserError(f"--record-dir {args.record_dir}: no such directory")
    for r in records:  # fail before the long runs
        try:
            load_record_by_name(r, args.record_dir)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    return records

def benchmark_command(args) -> int:
    """``rths benchmark mr-damper``: print the table, write JSON and plots."""
    import json
    import sys

    records = _check_args(args)
    histories: dict | None = {} if args.plot else None

    def progress(name, strategy, metrics):  # noqa: ARG001 - the caller's signature
        if not args.quiet:
            print(f"  {name} {strategy} done", file=sys.stderr, flush=True)

    result = run_mr_damper_benchmark(
        records, scale=args.scale, record_dir=args.record_dir, rate_hz=args.rate, seed=args.seed,
        controller=args.controller, lqg=None if args.q_drift is None else {"q_drift": args.q_drift},
        reference=not args.no_reference, force_tracking=not args.no_force_tracking, csi=not args.no_csi,
        histories=histories, progress=progress)
    print(format_table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.plot and histories is not None:
        from rths.experiments.mr_damper.plots import plot_all

        for path in plot_all(result, histories, args.plot):
            print(f"wrote {path}")
    return 0
