"""``rths benchmark vrths``: the virtual RTHS benchmark (Silva et al. 2020) in lockstep."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rths.cli.common import (
    FORMATTER,
    Progress,
    add_record_arguments,
    check_bus,
    check_output,
    controller_name,
    load_scaled_record,
    nonnegative_int,
    parse_options,
    rate,
    seed,
    written,
)
from rths.errors import UserError

TABLE_KEYS = ("J1", "J1_signed", "J2", "J2_true", "J2_floor", "J3", "J4", "J5", "J6", "J7", "J8", "J9")


def register(sub: argparse._SubParsersAction) -> None:
    from rths.structures.integrators import INTEGRATORS

    p = sub.add_parser("benchmark", help="run a benchmark problem",
                       description="Run a benchmark problem and report its evaluation criteria.")
    bsub = p.add_subparsers(dest="problem", metavar="PROBLEM", required=True)
    v = bsub.add_parser(
        "vrths", help="the virtual RTHS benchmark of Silva et al. (2020)", formatter_class=FORMATTER,
        description="Run the four-case virtual RTHS benchmark (Silva, Gomez, Maghareh, Dyke & Spencer, MSSP "
                    "2020) in lockstep: integrator, outer-loop controller, emulated transfer system with CSI, "
                    "J1-J9 as the benchmark's released code computes them. J1 in ms, J2-J9 in %%. Exit 1 if a "
                    "nominal run is void.")
    v.add_argument("--controller", default="pi-lead", type=controller_name(), metavar="NAME",
                   help="controller (see `rths controllers`)")
    add_record_arguments(v)
    v.add_argument("--cases", default="1,2,3,4", help="comma-separated cases from 1..4")
    v.add_argument("--perturbed", type=nonnegative_int("--perturbed"), default=0, metavar="N",
                   help="also run N perturbed plants per case (the benchmark asks for >= 20)")
    v.add_argument("--seed", type=seed, default=0, help="seed of sensor noise and perturbations")
    v.add_argument("--rate", type=rate, default=4096.0, help="loop rate in Hz")
    v.add_argument("--integrator", default="rk4", choices=list(INTEGRATORS), metavar="NAME",
                   help="numerical-substructure integrator: " + ", ".join(INTEGRATORS))
    v.add_argument("--structure", metavar="TEST.toml",
                   help="take the numerical substructure from a test definition's [structure] table (an "
                        "OpenSees model of the case, e.g. examples/opensees_case1.toml); runs its case only")
    v.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="controller option, repeatable (e.g. --option realisation=trial; `rths controllers NAME` "
                        "lists them)")
    v.add_argument("--model", help="identified model file for model-based controllers "
                                   "(default: identify the nominal plant first, through --bus when given)")
    v.add_argument("--bus", metavar="URL",
                   help="run the transfer system behind a CAN wire (virtual:NAME, udp:, socketcan:vcan0)")
    v.add_argument("--json", metavar="FILE", help="write the results as JSON")
    v.add_argument("--plot", metavar="PNG", help="plot tracking and hybrid-vs-reference response of the nominal runs")
    v.add_argument("--quiet", action="store_true", help="no progress (a bar on a terminal, a status line every 5 s otherwise)")
    v.set_defaults(func=run)
    from rths.cli.mr_damper import add_benchmark_parser as add_mr_damper
    from rths.experiments import multi_actuator, shake_table

    add_mr_damper(bsub)
    t = bsub.add_parser("shake-table", help="shake-table acceleration tracking (Phillips & Spencer 2011, ch. 8)",
                        formatter_class=FORMATTER,
                        description="Acceleration tracking of an emulated uniaxial shake table with a bare "
                                    "platform, a two-storey building and a yielding storey: the displacement "
                                    "command against model-based control with multi-metric feedback, in one run.")
    shake_table.add_arguments(t)
    t.set_defaults(func=shake_table.main)
    m = bsub.add_parser("multi-actuator", help="MIMO against decentralised control: three actuators on a frame",
                        formatter_class=FORMATTER,
                        description="Three actuators drive the three floors of a frame specimen, coupled through it: "
                                    "identification of the 3x3 transfer system, MIMO model-based feedforward-feedback "
                                    "against decentralised SISO controllers on the same test, and a run with "
                                    "degrading specimen stiffness.")
    multi_actuator.add_arguments(m)
    m.set_defaults(func=_multi_actuator)


def _multi_actuator(args) -> int:
    """``rths benchmark multi-actuator``, its bus and outputs checked before its minutes of runs
    (the --can bus was opened only at the end)."""
    import math

    from rths.experiments import multi_actuator

    for flag, value in (("--scale", args.scale), ("--duration", args.duration)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise UserError(f"{flag} {value:g}: give a finite positive number")
    if args.seed is not None and not 0 <= args.seed < 2 ** 32:
        raise UserError(f"--seed {args.seed}: give an integer from 0 to 2**32 - 1")
    check_bus(args.can, "--can")
    for flag, path in (("--json", args.json), ("--save-model", args.save_model),
                       ("--plot", args.plot and args.plot + "_tracking.png")):
        check_output(path, flag)
    return multi_actuator.run_cli(args)


def parse_cases(text: str) -> list[int]:
    try:
        cases = [int(c) for c in text.split(",") if c.strip()]
    except ValueError:
        raise UserError(f"--cases must be comma-separated integers from 1..4, got {text!r}") from None
    bad = [c for c in cases if c not in (1, 2, 3, 4)]
    if bad or not cases:
        raise UserError(f"--cases must list benchmark cases from 1..4, got {text!r}")
    if len(set(cases)) != len(cases):
        raise UserError(f"--cases lists a case twice ({text!r}); give each once, e.g. 1,2,3,4")
    return cases


def _validate(args, cases=(1, 2, 3, 4)) -> None:
    from rths.structures.benchmark import vrths_case
    from rths.structures.integrators import check_stability

    if not args.structure:
        for case in cases:   # the numerical substructure's highest mode against the scheme's limit
            num = vrths_case(case).partition.numerical
            try:
                check_stability(args.integrator, num.M, num.C, num.K, 1.0 / args.rate)
            except ValueError as exc:
                raise UserError(f"--integrator {args.integrator} --rate {args.rate:g}, case {case}: {exc}") from None
    if args.model and not Path(args.model).is_file():
        raise UserError(f"--model {args.model}: no such file (write one with `rths identify`)")
    check_bus(args.bus)
    args.json_path = check_output(args.json, "--json")
    args.plot_path = check_output(args.plot, "--plot", ".png")


def format_table(result: dict) -> str:
    """The criteria as a fixed-width text table (nominal, and perturbed mean/max; min of J1_signed)."""
    head = f"{'case':<6}{'plant':<12}" + "".join(f"{k:>10}" for k in TABLE_KEYS) + f"{'Fpeak N':>10}  void"
    lines = [head, "-" * len(head)]

    def fmt(v):
        return f"{v:10.3f}" if isinstance(v, (int, float)) and v is not None else f"{'-':>10}"

    for case, entry in result["cases"].items():
        nom = entry["nominal"]
        lines.append(f"{case:<6}{'nominal':<12}" + "".join(fmt(nom.get(k)) for k in TABLE_KEYS)
                     + f"{nom['peak_force_N']:10.1f}  {'VOID: ' + nom.get('void_reason', '') if nom['void'] else 'no'}")
        pert = entry.get("perturbed")
        if pert:
            for stat in ("mean", "max"):
                lines.append(f"{'':<6}{'pert ' + stat:<12}" + "".join(fmt(pert[k][stat]) for k in TABLE_KEYS)
                             + f"{pert['peak_force_N'][stat] or 0:10.1f}  "
                             + (f"{pert['void']}/{pert['runs']}" if stat == "mean" else ""))
            # the signed delay can lead or lag: its range needs the minimum too
            lines.append(f"{'':<6}{'pert min':<12}" + "".join(
                fmt(pert[k].get("min")) if "min" in pert[k] else f"{'':>10}" for k in TABLE_KEYS))
    lines.append("J1, J1_signed in ms (J1_signed < 0: the measurement leads), J2-J9 in %; J2_true: on the "
                 "true actuator displacement ('-': unknown behind the wire)")
    lines.append(f"simulated {result['sim_s']:.1f} s in {result['wall_s']:.1f} s wall "
                 f"({result['sim_s'] / max(result['wall_s'], 1e-9):.1f}x real time)")
    return "\n".join(lines)


def _progress_bar(total: int, quiet: bool):
    """The cases as they finish: a bar on a terminal, status lines otherwise."""
    bar = Progress("rths benchmark vrths", total, unit="run", desc="vrths", quiet=quiet)

    def update(case, i, n, crit):
        bar.update(bar.done + 1, f"case {case} run {i + 1}/{n} J2 {crit.get('J2') or float('nan'):.2f} %")

    return update, bar.close


def run(args) -> int:
    from rths.experiments.vrths import run_benchmark

    cases = parse_cases(args.cases)
    options = parse_options(args.option)
    if options:   # typed as the controller declares them, before any run
        from rths.controllers.options import check_options

        options = check_options(args.controller, options)
    _validate(args, cases)
    numerical = None
    if args.structure:
        numerical, case = _structure_factory(args)
        if args.cases not in ("1,2,3,4", str(case)):
            raise UserError(f"--structure {args.structure} models case {case}; drop --cases or give --cases {case}")
        cases = [case]
    record = load_scaled_record(args, scale=False)
    setup_factory = None
    closers = []
    model = args.model
    if args.bus:
        from rths.sites.lab.can_setup import open_can_setup

        def setup_factory(params, dt, seed):
            # one emulator at a time: the previous run's setup (and its process) is done
            while closers:
                closers.pop().close()
            s = open_can_setup(args.bus, params=params, dt=dt, seed=seed, spawn_emulator=True)
            closers.append(s)
            return s

        if model is None and _needs_model(args.controller):
            model = _identify_over_bus(args.bus, 1.0 / args.rate, setup_factory)
    update, close = _progress_bar(len(cases) * (1 + args.perturbed), args.quiet)
    nominal = {} if args.plot else None
    try:
        result = run_benchmark(args.controller, record, record_name=args.record, scale=args.scale,
                               cases=cases, perturbed=args.perturbed, seed=args.seed, rate_hz=args.rate,
                               integrator=args.integrator, model=model, options=options,
                               setup_factory=setup_factory,
                               progress=update, nominal_results=nominal, numerical=numerical)
    finally:
        close()
        for s in closers:
            s.close()
        if numerical is not None:
            numerical.close()
    if args.bus:
        result["bus"] = args.bus
        result["model"] = "identified through the bus" if model is not None and args.model is None else args.model
    print(format_table(result))
    if args.json_path:
        args.json_path.write_text(json.dumps(result, indent=2))
        written(args.json_path)
    if args.plot_path:
        from rths.experiments.benchmark_plots import plot_benchmark

        plot_benchmark(nominal, args.plot_path, title=f"vrths: {args.controller}, {args.record} x{args.scale}")
        written(args.plot_path)
    return 1 if any(entry["nominal"]["void"] for entry in result["cases"].values()) else 0


class _OpenSeesCase:
    """The numerical substructure of ``--structure``: one OpenSees model, reused run after run
    (openseespy holds one domain per process; ``reset`` rebuilds it)."""

    def __init__(self, defn) -> None:
        self.defn = defn
        self.sub = None

    def __call__(self, case, ag, dt, params):  # noqa: ARG002 - the interface's signature
        from rths.structures.opensees_spec import opensees_substructure

        if self.sub is None:
            spec = self.defn.structure.model_dump(by_alias=True, exclude_none=True)
            self.sub = opensees_substructure(spec, self.defn.base_dir or ".", ag, dt, interface_mass=params.me)
        return self.sub

    def close(self) -> None:
        if self.sub is not None:
            self.sub.close()
            self.sub = None


def _structure_factory(args):
    from rths.config.definition import load_test

    defn = load_test(args.structure)
    if defn.structure.kind != "opensees":
        raise UserError(f"--structure {args.structure}: its [structure] is the built-in vrths case {defn.structure.case}; "
                        "--structure takes an OpenSees model (opensees = \"model.py\")")
    return _OpenSeesCase(defn), defn.structure.case


def _needs_model(name: str) -> bool:
    from rths.controllers.base import CONTROLLERS

    return bool(CONTROLLERS[name].needs_model)


def _identify_over_bus(url: str, dt: float, setup_factory):
    """The model the controller is designed from, identified through the CAN wire (the nominal
    plant behind it), as the experimental site of a test identifies its own plant."""
    from rths.emulator import BENCHMARK_PARAMS
    from rths.sites.lab.identification import identify_benchmark_plant

    print(f"identifying the transfer system through {url} ...", file=sys.stderr, flush=True)
    setup = setup_factory(BENCHMARK_PARAMS, dt, 12345)
    return identify_benchmark_plant(dt=dt, seed=12345, setup=setup)
