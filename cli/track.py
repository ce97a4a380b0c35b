"""``rths track``: a tracking test of one controller on the emulated benchmark setup.

Phillips & Spencer, *Model-based servo-hydraulic control for real-time hybrid simulation*, NSEL
report 028 (2011), sections 6.4-6.5.

Runs a predefined trajectory (sine, chirp, band-limited white noise, or the floor-1 response of the
reference structure to a ground motion) through the setup with the controller and reports the
time-domain errors (NRMS, peak, delay) and the frequency-domain tracking ``x_m / x_d``
(magnitude, phase, equivalent delay), optionally with a plot.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rths.cli.common import (
    FORMATTER,
    add_record_arguments,
    check_output,
    controller_name,
    load_scaled_record,
    parse_band,
    positive,
    rate,
    seed,
    show_progress,
    written,
)
from rths.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:

    p = sub.add_parser(
        "track", help="tracking test of a controller on a predefined trajectory", formatter_class=FORMATTER,
        description="Run a predefined desired displacement through the emulated benchmark setup with "
                    "a controller (Phillips & Spencer 2011, sections 6.4-6.5); report NRMS/peak error, delay "
                    "and the x_m/x_d frequency response. Exit 1 if the run is void.")
    p.add_argument("--controller", default="pi-lead", type=controller_name(), metavar="NAME",
                   help="controller (see `rths controllers`)")
    p.add_argument("--signal", default="sine", choices=["sine", "chirp", "blwn", "record"], help="trajectory")
    p.add_argument("--amplitude", type=positive("--amplitude", "m", upper=7e-3), default=1.0e-3,
                   help="m: peak for sine/chirp, RMS for blwn")
    p.add_argument("--freq", type=positive("--freq", "Hz"), default=2.0, help="sine frequency in Hz")
    p.add_argument("--band", default="0.1,20", help="chirp/blwn band F0,F1 in Hz")
    p.add_argument("--duration", type=positive("--duration", "s", upper=3600.0), default=20.0, help="length in s")
    add_record_arguments(p, duration=False)
    p.add_argument("--case", type=int, default=1, choices=[1, 2, 3, 4], help="structure for --signal record")
    p.add_argument("--model", help="identified model file for model-based controllers "
                                   "(default: identify the nominal plant first)")
    p.add_argument("--perturbed-seed", type=seed, default=None, metavar="S",
                   help="run on one perturbed benchmark plant drawn with this seed")
    p.add_argument("--seed", type=seed, default=0, help="seed of sensor noise and of blwn")
    p.add_argument("--rate", type=rate, default=4096.0, help="loop rate in Hz")
    p.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    p.add_argument("--plot", metavar="FILE", help="save a PNG of the test")
    p.add_argument("--quiet", action="store_true", help="no progress bar (it shows only on a terminal anyway)")
    p.set_defaults(func=run)


def _validate(args) -> None:
    if args.model and not Path(args.model).is_file():
        raise UserError(f"--model {args.model}: no such file (write one with `rths identify`)")
    args.json_path = check_output(args.json, "--json")
    args.plot_path = check_output(args.plot, "--plot", ".png")
    band = parse_band(args.band, "--band", args.rate)
    if args.signal == "sine" and not args.freq < 0.5 * args.rate:
        raise UserError(f"--freq {args.freq:g} Hz is above the Nyquist frequency {0.5 * args.rate:g} Hz of --rate")
    args.band_hz = band


def run(args) -> int:
    from rths.controllers.base import design_controller
    from rths.emulator import BENCHMARK_PARAMS, perturbed_set
    from rths.emulator.setup import benchmark_setup
    from rths.experiments.vrths import identify_nominal
    from rths.sites.lab.tracking import run_tracking, tracking_metrics, trajectory

    _validate(args)
    dt = 1.0 / args.rate
    band = args.band_hz
    record = None
    if args.signal == "record":
        record = load_scaled_record(args)
    traj = trajectory(args.signal, dt=dt, amplitude=args.amplitude, freq_hz=args.freq, band_hz=band,
                      duration_s=args.duration, seed=args.seed, record=record, case=args.case)
    ctrl = design_controller(args.controller, dt, model=args.model, identify=identify_nominal)
    params = BENCHMARK_PARAMS
    if args.perturbed_seed is not None:
        params = perturbed_set(BENCHMARK_PARAMS, 1, args.perturbed_seed)[0]
    setup = benchmark_setup(params=params, dt=dt, seed=args.seed, noise=True, quantize=True)
    res = run_tracking(ctrl, setup, traj, progress=show_progress(args.quiet))
    metrics, fr = tracking_metrics(res, traj.band_hz, sine_hz=args.freq if args.signal == "sine" else None)
    out = {"controller": args.controller, "signal": args.signal, "rate_hz": args.rate,
           "seed": args.seed, "perturbed_seed": args.perturbed_seed, "metrics": metrics,
           "frequency_response": fr.band(traj.band_hz).to_dict()}
    line = (f"{args.controller} on {args.signal}: NRMS {metrics['nrms_percent']:.3f} %"
            + (f" (floor {metrics['nrms_floor_percent']:.3f} %)" if "nrms_floor_percent" in metrics else "")
            + f", peak {metrics['peak_percent']:.3f} %, delay {metrics['delay_ms']:.3f} ms")
    print(line)
    if "equivalent_delay_ms" in metrics:
        print(f"x_m/x_d over {traj.band_hz[0]:g}-{traj.band_hz[1]:g} Hz: mean {metrics['magnitude_db_mean']:+.3f} dB, "
              f"max |mag| {metrics['magnitude_db_max_abs']:.3f} dB, max |phase| {metrics['phase_deg_max_abs']:.2f} deg, "
              f"equivalent delay {metrics['equivalent_delay_ms']:.3f} ms")
    if "sine_hz" in metrics:
        print(f"at {metrics['sine_hz']:g} Hz: {metrics['sine_magnitude_db']:+.3f} dB, "
              f"{metrics['sine_phase_deg']:+.2f} deg, delay {metrics['sine_delay_ms']:.3f} ms")
    if res.void:
        print(f"VOID: {res.void_reason}")
    if args.json_path:
        args.json_path.write_text(json.dumps(out, indent=2))
        written(args.json_path)
    if args.plot_path:
        from rths.analysis.plots import plot_tracking

        plot_tracking(res.t, res.xd, res.xm, fr, args.plot_path, band_hz=traj.band_hz,
                      title=f"{args.controller}: {args.signal} tracking")
        written(args.plot_path)
    return 1 if res.void else 0
