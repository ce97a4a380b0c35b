"""``rths simulate``: the all-numerical response of a structure (the RTHS reference)."""

from __future__ import annotations

import json

import numpy as np

from rths.cli.common import FORMATTER, add_record_arguments, check_output, load_scaled_record, rate, written
from rths.errors import UserError


def register(sub) -> None:
    from rths.structures.integrators import INTEGRATORS

    p = sub.add_parser(
        "simulate", help="all-numerical response of a structure to a ground motion", formatter_class=FORMATTER,
        description="Integrate the whole reference structure numerically (no experimental part) and "
                    "compare it with the exact solution of the linear model.")
    p.add_argument("--structure", default="vrths:1", help="structure spec, e.g. vrths:1 .. vrths:4")
    add_record_arguments(p)
    p.add_argument("--integrator", default="rk4", choices=list(INTEGRATORS), metavar="NAME",
                   help="integrator: " + ", ".join(INTEGRATORS))
    p.add_argument("--rate", type=rate, default=4096.0, help="integration rate in Hz")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.set_defaults(func=run)


def simulate(structure: str, record, integrator: str, rate_hz: float) -> dict:
    """Integrate the reference structure of ``structure`` under ``record`` (already scaled)."""
    from rths.structures.benchmark import structure_from_spec
    from rths.structures.integrators import make_integrator
    from rths.structures.response import exact_response

    case = structure_from_spec(structure)
    ref = case.partition.reference
    dt = 1.0 / rate_hz
    ag = record.resampled(rate_hz).accel
    load = np.outer(ag, -ref.M @ case.iota)
    integ = make_integrator(integrator, ref.M, ref.C, ref.K, dt)
    integ.reset(p0=load[0])
    zero = np.zeros(ref.ndof)
    x = np.empty((len(ag), ref.ndof))
    x[0] = integ.x
    for k in range(1, len(ag)):
        x[k] = integ.step(load[k], zero)
    exact = exact_response(ref.M, ref.C, ref.K, -ref.M @ case.iota, ag, dt)
    err = np.std(x - exact, axis=0) / np.std(exact, axis=0) * 100.0
    return {
        "structure": structure, "integrator": integrator, "rate_hz": rate_hz,
        "peak_disp_m": np.max(np.abs(x), axis=0).tolist(),
        "rms_disp_m": np.sqrt(np.mean(x**2, axis=0)).tolist(),
        "exact_peak_disp_m": np.max(np.abs(exact), axis=0).tolist(),
        "nrms_error_vs_exact_pct": err.tolist(),
    }


def run(args) -> int:
    from rths.structures.benchmark import structure_from_spec
    from rths.structures.integrators import check_stability

    out_path = check_output(args.json, "--json")
    ref = structure_from_spec(args.structure).partition.reference
    try:   # an integration beyond its stability limit is refused before it runs
        check_stability(args.integrator, ref.M, ref.C, ref.K, 1.0 / args.rate)
    except ValueError as exc:
        raise UserError(f"--integrator {args.integrator} --rate {args.rate:g}: {exc}") from None
    record = load_scaled_record(args)
    out = simulate(args.structure, record, args.integrator, args.rate)
    out.update(record=args.record, scale=args.scale)
    print(f"{args.structure} under {args.record} x{args.scale}, {args.integrator} at {args.rate:g} Hz")
    print(f"{'floor':<7}{'peak m':>12}{'rms m':>12}{'exact peak m':>14}{'NRMS err %':>12}")
    for i, (pk, rms, ex, e) in enumerate(zip(out["peak_disp_m"], out["rms_disp_m"],
                                             out["exact_peak_disp_m"], out["nrms_error_vs_exact_pct"])):
        print(f"{i + 1:<7}{pk:12.5f}{rms:12.5f}{ex:14.5f}{e:12.4f}")
    if out_path:
        out_path.write_text(json.dumps(out, indent=2, allow_nan=False))
        written(out_path)
    return 0
