"""``rths identify``: identify the transfer system and write a model file.

The procedure of Phillips & Spencer, *Model-based servo-hydraulic control for real-time hybrid
simulation*, NSEL report 028 (2011), section 6.2: excite the setup with band-limited white noise or
a chirp, estimate the command-to-displacement and command-to-force responses (Welch H1 with
coherence), fit a rational transfer function of the chosen orders, and write the JSON model file
that model-based controllers load (``--model``).  The setup is the emulated benchmark plant in this
process, or the nodes behind a CAN bus (``--bus``): identification through the wire, where the
actuator is.
"""

from __future__ import annotations

import argparse

from rths.cli.common import (
    FORMATTER,
    Progress,
    check_bus,
    check_output,
    parse_band,
    parse_pair,
    positive,
    rate,
    seed,
    written,
)
from rths.errors import UserError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify", help="identify the transfer system and write a model file", formatter_class=FORMATTER,
        description="Excite the transfer system, estimate its frequency response (Welch H1 with "
                    "coherence), fit a rational transfer function and write a model file for the "
                    "model-based controllers (Phillips & Spencer 2011, section 6.2).")
    p.add_argument("--bus", metavar="URL",
                   help="identify the nodes behind this CAN bus (virtual:NAME, udp:, socketcan:vcan0); an emulator "
                        "is started there unless --no-emulator (default: the emulated benchmark plant in this process)")
    p.add_argument("--no-emulator", action="store_true", help="with --bus: the nodes are already on the bus")
    p.add_argument("--seed", type=seed, default=0, help="seed of excitation and sensor noise")
    p.add_argument("--perturbed-seed", type=seed, default=None, metavar="S",
                   help="identify one perturbed benchmark plant drawn with this seed instead of the nominal one")
    p.add_argument("--signal", default="blwn", choices=["blwn", "chirp"], help="excitation")
    p.add_argument("--amplitude", type=positive("--amplitude", "m", upper=5e-3), default=0.4e-3,
                   help="command amplitude in m: RMS for blwn, peak for chirp")
    p.add_argument("--band", default="0.1,100", help="excitation band F0,F1 in Hz")
    p.add_argument("--duration", type=positive("--duration", "s", upper=3600.0), default=40.0, help="record length in s")
    p.add_argument("--orders", default="0,5", help="numerator,denominator orders")
    p.add_argument("--fit-band", default=None,
                   help="band F0,F1 of the fit, declared trusted (default: the excitation band from 0.25 Hz "
                        "to 80%% of its upper edge)")
    p.add_argument("--delay", action="store_true", help="also fit a pure delay")
    p.add_argument("--rate", type=rate, default=4096.0, help="sample rate in Hz")
    p.add_argument("--json", "--out", dest="json", required=True, metavar="FILE",
                   help="the model file to write (JSON; --out is the old name)")
    p.add_argument("--plot", metavar="FILE", help="save a PNG of data against fit")
    p.add_argument("--quiet", action="store_true", help="no progress (a bar on a terminal, a status line every 5 s otherwise)")
    p.set_defaults(func=run)


def _bands(args) -> tuple:
    band = parse_band(args.band, "--band", args.rate)
    orders = parse_pair(args.orders, "--orders", int)
    if not 0 <= orders[0] < orders[1] <= 12:
        raise UserError(f"--orders {args.orders}: give NUM,DEN with 0 <= NUM < DEN <= 12 (the benchmark plant is 0,5)")
    if args.fit_band:
        fit = parse_pair(args.fit_band, "--fit-band")
        if not band[0] <= fit[0] < fit[1] <= band[1]:
            raise UserError(f"--fit-band {args.fit_band}: must lie inside --band {args.band}")
    else:
        fit = (max(0.25, band[0]), 0.8 * band[1])
        if not fit[0] < fit[1]:
            raise UserError(f"--band {args.band}: too narrow for the default fit band (0.25 Hz to 80 %% of F1); "
                            "give --fit-band")
    segments = int(args.duration * args.rate) // int(round(args.rate))
    if segments < 8:
        raise UserError(f"--duration {args.duration:g} s gives {segments} one-second Welch segments; "
                        "give at least 8 s (the default 40 s averages 79)")
    return band, orders, fit


def run(args) -> int:
    from rths.emulator import BENCHMARK_PARAMS, perturbed_set
    from rths.sites.lab.identification import identify

    band, orders, fit_band = _bands(args)
    out = check_output(args.json, "--json")
    plot = check_output(args.plot, "--plot", ".png")
    check_bus(args.bus)
    if args.no_emulator and not args.bus:
        raise UserError("--no-emulator goes with --bus (the nodes behind that bus are identified)")
    dt = 1.0 / args.rate
    params = BENCHMARK_PARAMS
    if args.perturbed_seed is not None:
        params = perturbed_set(BENCHMARK_PARAMS, 1, args.perturbed_seed)[0]
    if args.bus:
        from rths.sites.lab.can_setup import open_can_setup

        setup = open_can_setup(args.bus, params=params, dt=dt, seed=args.seed, spawn_emulator=not args.no_emulator)
    else:
        from rths.emulator.setup import benchmark_setup

        setup = benchmark_setup(params=params, dt=dt, seed=args.seed, noise=True, quantize=True)
    bar = Progress("rths identify", 0, unit="sample", desc="identification", quiet=args.quiet)
    try:
        res = identify(setup, dt=dt, signal_kind=args.signal, amplitude=args.amplitude, band_hz=band,
                       duration_s=args.duration, orders=orders, fit_band_hz=fit_band, delay=args.delay,
                       seed=args.seed, progress=lambda k, n: bar.update(k, total=n))
    finally:
        bar.close()
        setup.close()
    model = res.model
    model.meta["setup"] = args.bus or "benchmark (in process)"
    if args.perturbed_seed is not None:
        model.meta["perturbed_seed"] = args.perturbed_seed
    model.save(out)
    print(f"model x/u: num {model.num}")
    print(f"           den {model.den}")
    print(f"DC gain {model.dc_gain():.4f}, equivalent delay 0.5-5 Hz {1e3 * model.delay_estimate_s():.2f} ms"
          + (f", pure delay {1e3 * model.delay_s:.2f} ms" if args.delay else ""))
    sp = model.specimen
    print(f"specimen m {sp['m']:.2f} kg, c {sp['c']:.1f} N s/m, k {sp['k']:.4g} N/m; "
          f"noise x {model.noise_rms['x']:.3g} m, f {model.noise_rms['f']:.3g} N")
    print(f"fit band {fit_band[0]:g}-{fit_band[1]:g} Hz: max error {model.meta['fit_max_error_db']:.2f} dB, "
          f"{model.meta['fit_max_error_deg']:.2f} deg")
    written(out)
    if plot:
        from rths.analysis.plots import plot_identification

        plot_identification(res, plot)
        written(plot)
    return 0
