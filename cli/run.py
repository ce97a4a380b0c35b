"""``rths run``: one command runs a whole distributed hybrid test.

It starts every site as its own process (the numerical site, the experimental site with its CAN
master, the emulated lab's actuator controllers), joins them as the coordinator (propose ->
validate -> execute), shows progress, prints a summary and writes the run directory::

    runs/<test>-<UTC time>/
        test.toml         the resolved test definition every site ran
        model.json        the model the experimental site identified (model-based controllers)
        numerical.log, experimental.log, emulator.log
        numerical.mcap, experimental.mcap   each site's recording
        summary.json      the outcome, the criteria, the loop's figures, the sites
        *.png             the analysis of the recordings

With several labs each lab's files carry its site id (``experimental.A.log``, ``experimental.A.mcap``,
``emulator.A.log``, ``model.A.json``), the criteria have an ``interfaces`` entry per lab, and the
tracking figures are drawn per interface (``tracking.A.png``).

Exit status: 0 completed, 1 aborted or void (the reason is printed and in the summary), 2 a user
mistake (before anything starts).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from rths.cli.common import check_folder, nonnegative, port, positive, rate
from rths.cli.launch import connect, coordinator_endpoints, start_sites, stop
from rths.errors import UserError

__all__ = ["register", "run", "start_sites"]


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run a whole hybrid test: every site as its own process",
        description="Run a distributed hybrid test from a test definition (default: benchmark case 1, "
                    "El Centro x0.4, model-based-fffb, the emulator behind udp: CAN, in real time). "
                    "The flags override the test file.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("test", nargs="?", metavar="TEST.toml", help="test definition (default: the built-in default test)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_const", const="lockstep", dest="mode",
                      help="each step waits for its measurement (deterministic)")
    mode.add_argument("--realtime", action="store_const", const="realtime", dest="mode",
                      help="the experimental site holds a fixed-rate clock")
    p.add_argument("--rate", type=rate, metavar="HZ", help="loop rate (test.rate_hz)")
    p.add_argument("--case", type=int, metavar="N", help="vRTHS benchmark case 1..4 (structure.case)")
    p.add_argument("--controller", metavar="NAME", help="controller (see `rths controllers`)")
    p.add_argument("--record", metavar="R", help="ground motion: 'elcentro' or a .AT2 / .csv file")
    p.add_argument("--scale", type=positive("--scale", upper=10), metavar="S", help="ground-motion scale factor")
    p.add_argument("--duration", type=positive("--duration", "s"), metavar="S", help="keep the first S seconds of the record")
    p.add_argument("--policy", choices=["realtime", "continuous", "predicted"],
                   help="time-scale policy of a real-time test (link.policy; implies --realtime): realtime, "
                        "continuous (simulation time advances as data arrives) or predicted (Smith predictor)")
    p.add_argument("--rt", choices=["auto", "fifo", "off"],
                   help="real-time scheduling of the sites' loops (realtime.mode): auto (SCHED_FIFO where the "
                        "system allows it), fifo (refuse to run without it) or off")
    p.add_argument("--force", action="store_true",
                   help="run a real-time coupling the pre-test check refuses (to confirm the prediction)")
    p.add_argument("--wan-delay-ms", type=nonnegative("--wan-delay-ms", "ms", 10000), metavar="MS",
                   help="put an emulated WAN between the numerical and the experimental site: its round trip "
                        "(split equally between the directions)")
    p.add_argument("--wan-jitter-ms", type=nonnegative("--wan-jitter-ms", "ms", 10000), metavar="MS",
                   help="standard deviation of the emulated round trip")
    p.add_argument("--wan-loss", type=nonnegative("--wan-loss", upper=0.9), metavar="P",
                   help="datagram loss probability (the sites then talk udp/)")
    p.add_argument("--wan-profile", metavar="FILE",
                   help="a WAN profile (TOML/JSON, rths.bus.link_model.WanProfile) for each direction")
    p.add_argument("--live", action="store_true",
                   help="serve the run to the Foxglove app on ws://127.0.0.1 (a port of its own; the layout "
                        "file is printed)")
    p.add_argument("--live-port", type=port("--live-port"), default=0, metavar="N",
                   help="the live view's port (0: any free one)")
    p.add_argument("--json", metavar="FILE", help="also write the summary here")
    p.add_argument("--check", action="store_true", help="validate the test definition, print it resolved, and exit")
    p.add_argument("--runs-dir", default="runs", metavar="DIR", help="where run directories are made")
    p.add_argument("--attach", action="store_true",
                   help="start no processes: coordinate sites already started with `rths site` (on this or "
                        "other machines), reached at the test's [sites] listen endpoints or --connect")
    p.add_argument("--connect", action="append", metavar="EP",
                   help="with --attach: a site's zenoh endpoint, repeatable (default: the test's [sites] listen entries)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--inject", metavar="SCENARIO@S", action="append",
                   help="dry run of a fault, S seconds after the test starts running: kill:SITE, stop:SITE (SITE = "
                        "numerical, experimental, emulator), cut:link, spike:link, can:drop, can:corrupt, can:flood, "
                        "can:reboot, can:silence, diverge; summary.json says when it was detected and how the "
                        "actuators ended (repeatable: several faults in one run)")
    p.set_defaults(func=run, mode=None)


def _definition(args):
    from rths.config.definition import apply_overrides, default_test, load_test

    defn = load_test(args.test) if args.test else default_test()
    if args.policy and args.mode == "lockstep":
        raise UserError("--policy is the time scale of a real-time test; drop --lockstep")
    mode = "realtime" if args.policy else args.mode
    return apply_overrides(defn, **{"test.mode": mode, "test.rate_hz": args.rate, "structure.case": args.case,
                                    "controller.name": args.controller, "record.name": args.record,
                                    "record.scale": args.scale, "test.duration_s": args.duration,
                                    "link.policy": args.policy, "link.force": True if args.force else None,
                                    "link.wan_delay_ms": args.wan_delay_ms, "link.wan_jitter_ms": args.wan_jitter_ms,
                                    "link.wan_loss": args.wan_loss, "link.wan_profile": args.wan_profile,
                                    "realtime.mode": getattr(args, "rt", None)})


def _check_scheduling(defn) -> None:
    """``realtime.mode = "fifo"`` on a system that refuses SCHED_FIFO: one line, before anything starts."""
    from rths.sites.loop.scheduling import fifo_allowed, how_to_allow

    if defn.realtime and defn.scheduling.mode == "fifo":
        top = max(defn.scheduling.priority.values())
        ok, why = fifo_allowed(top)
        if not ok:
            raise UserError(f"--rt fifo: SCHED_FIFO is not allowed here ({why}); {how_to_allow(top)}; "
                            "or run with --rt auto (normal priority where it is not allowed)")


def _check_output(path: str | None, flag: str) -> None:
    """An output file must be writable before anything runs (a typo must not lose a run)."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{flag} {path}: is a directory; give a file name")
    if not p.parent.exists():
        raise UserError(f"{flag} {path}: the directory {p.parent} does not exist")
    if not os.access(p.parent, os.W_OK):
        raise UserError(f"{flag} {path}: the directory {p.parent} is not writable")


def _run_dir(root: str, name: str) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path(root) / f"{name}-{stamp}"
    path, i = base, 1
    while path.exists():
        i += 1
        path = base.with_name(f"{base.name}-{i}")
    path.mkdir(parents=True)
    return path


class _Progress:
    """A progress bar on a terminal, status lines otherwise (and never with --quiet)."""

    #: the phases that report progress: (bar label, unit, status line)
    PHASES = {"running": ("run", "step", "step"), "identifying": ("identify", "sample", "identification sample")}

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.bar = None
        self._phase = None
        self._last = 0.0

    def __call__(self, site: str, state: str, body: dict) -> None:
        if self.quiet:
            return
        if state in self.PHASES and "k" in body:
            self._advance(state, int(body["k"]), int(body["n"]))
            return
        if state in ("running", "ready"):
            return
        self.close()
        extra = body.get("reason") or "; ".join(body.get("reasons", []))
        print(f"rths run: {site}: {state}" + (f" ({extra})" if extra else ""), file=sys.stderr, flush=True)

    def _advance(self, phase: str, k: int, n: int) -> None:
        label, unit, line = self.PHASES[phase]
        if phase != self._phase:
            self.close()
            self._phase, self._last = phase, 0.0
        if self.tty:
            if self.bar is None:
                from tqdm import tqdm

                self.bar = tqdm(total=n, unit=unit, unit_scale=True, file=sys.stderr, desc=label)
            self.bar.update(k - self.bar.n)
        elif time.monotonic() - self._last > 5.0:
            self._last = time.monotonic()
            print(f"rths run: {line} {k}/{n} ({100 * k / max(n, 1):.0f} %)", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self._phase = None


def _summary_text(summary: dict) -> str:
    crit, loop = summary["criteria"], summary["loop"]
    keys = [k for k in ("J1", "J1_signed", "J2", "J2_true", "J2_floor", "J3", "J4", "J5", "J6", "J7", "J8", "J9")
            if k in crit]

    def fmt(v):
        return f"{v:.3f}" if isinstance(v, (int, float)) and not isinstance(v, bool) else "-"

    timing = summary.get("timing")
    lines = [f"test {summary['test']} ({summary['mode']}): {summary['state'].upper()}"
             + (f", real time {timing['verdict'].upper()}" if timing else "")
             + (f": {summary['reason']}" if summary.get("reason") else "")]
    if timing and timing["verdict"] != "held":
        lines.append(f"  timing {timing['verdict']}: {timing['why']} (rths.analysis.timing)")
    if keys:
        lines.append("  " + "  ".join(f"{k} {fmt(crit.get(k))}" for k in keys) + "   (J1 ms, J2-J9 %)")
    tracking = summary.get("tracking") or {}
    if tracking and (summary.get("rates") or {}).get("ratio", 1) > 1:
        # one lab's criteria, or several labs' {site: criteria}
        per_lab = {"": tracking} if "tracking_rate_hz" in tracking else tracking
        for site, one in per_lab.items():
            keys_t = [k for k in ("J1", "J1_signed", "J2", "J2_true", "J2_floor", "J3") if k in one]
            lines.append(f"  tracking{' of ' + site if site else ''} at the lab's {one.get('tracking_rate_hz', 0):g} Hz: "
                         + "  ".join(f"{k} {fmt(one.get(k))}" for k in keys_t))
    for name, one in (crit.get("interfaces") or {}).items():   # several labs: each interface's tracking
        lines.append(f"    interface {name}: " + "  ".join(f"{k} {fmt(one.get(k))}" for k in
                                                          ("J1", "J1_signed", "J2", "J2_true", "J2_floor", "J3")))
    if isinstance(crit.get("peak_drift_m"), list):   # the MR damper building
        drifts = ", ".join(f"{1e3 * d:.2f}" for d in crit["peak_drift_m"])
        lines.append(f"  building ({crit.get('strategy')}): peak drifts {drifts} mm, normalised peak drift "
                     f"{fmt(crit.get('normalised_peak_drift'))} (uncontrolled = 1)")
    lat = loop.get("latency_us") or {}
    by = f" (as the {loop['steps_by']} site ran them)" if loop.get("steps_by") == "experimental" else ""
    what = ("trial delay after its scheduled send" if loop.get("latency_kind") == "one way" else "link round trip")
    lines.append(f"  steps {loop.get('steps', 0)}{by}, late targets {loop.get('late_targets', 0)}, predicted "
                 f"{loop.get('predicted_steps', 0)}, missed cycles {loop.get('missed_cycles', 0)}, {what} "
                 f"p50 {fmt(lat.get('p50'))} us p99 {fmt(lat.get('p99'))} us max {fmt(lat.get('max'))} us")
    for site, one in (loop.get("sites") or {}).items():
        lines.append(f"    {site}: {one.get('outcome')}, late targets {one.get('late_targets', 0)}, predicted "
                     f"{one.get('predicted_steps', 0)}, missed cycles {one.get('missed_cycles', 0)}")
    link = summary.get("link") or {}
    if link:
        lines.append(f"  link check: {link.get('advice')}" + ("  [forced]" if link.get("forced") else ""))
    rates = summary.get("rates") or {}
    if rates:
        lines.append(f"  rates: numerical site {rates['numerical_hz']:g} Hz, lab {rates['actuator_hz']:g} Hz"
                     + (f" ({rates['ratio']} periods per step)" if rates.get("ratio", 1) > 1 else ""))
    if loop.get("policy") and loop["policy"] != "lockstep":
        extra = f", {loop['slowdown']:.2f}x slower than real time" if loop.get("slowdown") else ""
        smith = loop.get("smith_model_error")
        extra += f", Smith model error {100 * smith:.1f} %" if isinstance(smith, float) and smith == smith else ""
        lines.append(f"  policy {loop['policy']}: held {loop.get('held_steps', 0)} steps{extra}")
    sec = summary.get("security")
    if sec:
        denied = "not counted ([security] audit = true counts them)" if sec.get("denied") is None else sec["denied"]
        lines.append(f"  security: refused {sec['refused']} peers, denied messages {denied}, duplicate certificates "
                     f"{sec['duplicates']}" + ("; see summary.json security.examples" if sec["examples"] else ""))
    rt = summary.get("realtime") or {}
    if rt:
        def got(g: dict) -> str:
            cpus = f" cpu {','.join(map(str, g['cpus']))}" if g.get("cpus") else ""
            return f"{g.get('policy')} {g.get('priority')}{cpus}" + (" (demoted)" if g.get("demoted") else "")

        lines.append("  scheduling: " + ", ".join(f"{site} {got(g)}" for site, g in rt.items()))
        refused = {g["why"] for g in rt.values() if "not allowed" in (g.get("why") or "")}
        lines += [f"  {why}" for why in sorted(refused)[:1]]
    lines.append(f"  run directory {summary['run_dir']}")
    return "\n".join(lines)


def _experiment(args) -> int | None:
    """``rths run`` of one of the seed's experiments (MR damper, shake table, multi-actuator):
    their own runner, in process; None when the definition is an RTHS of the distributed sites."""
    import tomllib

    from rths.experiments import experiment_kind, run_experiment

    if not args.test or not Path(args.test).is_file():
        return None
    try:
        data = tomllib.loads(Path(args.test).read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        return None   # load_test names the problem
    kind = experiment_kind(data)
    if kind is None:
        return None
    if getattr(args, "inject", None):
        raise UserError(f"--inject: {args.test} is a {kind} experiment run in one process; fault injection needs the "
                        "distributed sites (an RTHS test definition)")
    if args.check:
        print(f"rths run --check: {args.test} is a {kind} experiment (rths benchmark {kind} checks it as it runs)",
              file=sys.stderr)
        return 0
    _check_output(args.json, "--json")
    name = (data.get("test") or {}).get("name", kind)
    run_dir = _run_dir(args.runs_dir, str(name))
    t0 = time.monotonic()
    result = run_experiment(args.test, kind, run_dir)
    summary = {"test": name, "mode": "lockstep (one process: the experiment's own runner)", "experiment": kind,
               "state": "completed", "reason": None, "results": result, "wall_s": time.monotonic() - t0,
               "run_dir": str(run_dir)}
    text = json.dumps(summary, indent=2, default=str)
    (run_dir / "summary.json").write_text(text)
    if args.json:
        Path(args.json).write_text(text)
    print(f"experiment {kind} ({name}): completed in {summary['wall_s']:.1f} s; results in {run_dir}/summary.json")
    return 0


def run(args) -> int:
    from rths.config.definition import dump_toml
    from rths.config.multisite import site_ids
    from rths.sites.distributed.coordinator import Coordinator
    from rths.sites.distributed.experimental import check_experimental
    from rths.sites.distributed.numerical import check_numerical
    from rths.sites.lab.faults import parse_injection

    done = _experiment(args)
    if done is not None:
        return done
    defn = _definition(args)
    _check_scheduling(defn)
    _check_output(args.json, "--json")
    check_folder(args.runs_dir, "--runs-dir", create=not args.check)
    if not args.attach:   # every lab's CAN bus
        from rths.cli.common import check_bus
        from rths.config.multisite import lab_names, lab_view

        for lab in lab_names(defn):
            ex = lab_view(defn, lab).experimental
            if ex.setup == "can":
                check_bus(ex.bus, "experimental.bus" if lab is None else f"experimental.{lab}.bus")
    injections = [parse_injection(text) for text in args.inject or []]
    if args.live and args.live_port:
        _check_port_free(args.live_port)
    if defn.link.wan_profile:   # read now: a missing or wrong profile is no reason to start three processes
        from rths.bus.link_model import WanProfile

        try:
            WanProfile.load(defn.path(defn.link.wan_profile))   # names the flag and the problem
        except UserError:
            raise
        except (OSError, ValueError) as exc:
            raise UserError(f"--wan-profile {defn.link.wan_profile}: {exc}") from None
    if args.check:   # every site's section: the numerical model, and each lab against its limits
        from rths.config.multisite import lab_views

        _, reasons = check_numerical(defn)
        for site, view in lab_views(defn).items():
            reasons += [r if not defn.labs else f"{site}: {r}" for r in check_experimental(view)]
        if reasons:
            raise UserError("; ".join(reasons))
        print(dump_toml(defn))
        print(f"rths run --check: {args.test or 'the default test'} is valid", file=sys.stderr)
        return 0
    if args.connect and not args.attach:
        raise UserError("--connect is for --attach (coordinating sites started with `rths site`)")
    for injection in injections:
        _check_injection(injection, defn, args.attach)
    if injections:
        _check_injection_times(injections, defn)
    if not args.quiet:   # once everything is checked: the rates the sites will run at, and why
        print(f"rths run: rates: {defn.rates.text()}", file=sys.stderr, flush=True)
    from rths.sites.distributed.secure import merge_security, session_extra

    extra = session_extra(defn, "coordinator")
    run_dir = _run_dir(args.runs_dir, defn.test.name)
    relay = None
    n_sites = 1 + len(site_ids(defn))
    if args.attach:
        procs = {}
        endpoints = args.connect or [ep for ep in coordinator_endpoints(defn) if not ep.endswith(":0")]
        if len(endpoints) < n_sites and not defn.sites.router:
            raise UserError(f"--attach: give every site's endpoint (--connect tcp/HOST:PORT {n_sites} times, or "
                            "[sites] listen entries with ports in the test definition)")
    elif any(inj.kind in ("cut", "spike") for inj in injections):
        defn, procs, relay = start_sites(defn, run_dir, relay=True)
        endpoints = coordinator_endpoints(defn)
    else:
        defn, procs = start_sites(defn, run_dir)
        endpoints = coordinator_endpoints(defn)
    progress = _Progress(args.quiet)
    outcome = None
    session = coordinator = live = tap = None
    injectors: list = []
    actuators_probe = None
    t0 = time.monotonic()
    try:
        session = connect(endpoints, procs, run_dir, extra=extra, mode="client" if defn.sites.router else "peer")
        coordinator = Coordinator(defn, session, on_event=progress)
        if injections:
            injectors = _injectors(injections, defn, procs, coordinator, relay)
        if args.live:
            from rths.sites.recording.live import LAYOUT_PATH, LiveView, WireTap

            live = LiveView(args.live_port)
            tap = WireTap(session, defn.test.name, live, defn.dt, sites=site_ids(defn))
            print(f"rths run: live view on {live.url} (Foxglove: open connection, Foxglove WebSocket; layout "
                  f"{LAYOUT_PATH})", file=sys.stderr, flush=True)
        outcome = coordinator.run()
    except KeyboardInterrupt:
        if coordinator is not None:
            coordinator.command("abort", reason="interrupted")
        raise
    finally:
        progress.close()
        if injectors:   # the nodes' state first: a stopped site is continued only after
            actuators_probe = _probe_actuators(defn, procs, outcome, injectors[0])
            for injector in injectors:
                injector.close()
        if tap is not None:
            tap.close()
        if live is not None:
            live.close()
        if coordinator is not None:
            coordinator.close()
        if session is not None:
            session.close()
        codes = stop(procs)
        for r in (relay.values() if isinstance(relay, dict) else [relay] if relay is not None else []):
            r.stop()
    summary = {
        "test": defn.test.name, "mode": defn.test.mode, "rate_hz": defn.rate_hz, "rates": defn.rates.as_dict(),
        "state": outcome.state, "reason": outcome.reason, "timing": outcome.timing,
        "criteria": outcome.criteria, "tracking": outcome.tracking, "loop": outcome.loop,
        "sites": {name: {"pid": procs[name].pid, "exit_code": codes.get(name),
                         "log": f"{name}.log",
                         "mcap": f"{name}.mcap" if (run_dir / f"{name}.mcap").exists() else None,
                         "recording": (outcome.reports.get(name) or {}).get("recording"),
                         "final_state": (outcome.reports.get(name) or {}).get("outcome")
                         or ("stopped" if name.partition(".")[0] in ("emulator", "wan") else None)}
                  for name in procs},
        **_lab_reports(defn, outcome, actuators_probe),
        "link": outcome.link,
        "k_exp": outcome.k_exp,
        "realtime": _realtime(outcome, run_dir),
        "accepted": outcome.accepted,
        "events": outcome.events,
        "security": merge_security(outcome.reports),
        "wall_s": time.monotonic() - t0,
        "run_dir": str(run_dir),
    }
    if injectors:
        rows = [_injection_summary(inj.injection, inj, outcome, actuators_probe) for inj in injectors]
        summary["inject"] = rows[0]
        if len(rows) > 1:
            summary["injections"] = rows
    text = json.dumps(summary, indent=2, default=str)
    (run_dir / "summary.json").write_text(text)
    if args.json:
        Path(args.json).write_text(text)
    _analyze(run_dir, args.quiet)
    print(_summary_text(summary))
    return 0 if outcome.state == "completed" else 1


def _realtime(outcome, run_dir: Path) -> dict:
    """What each site's loop thread got (its scheduling), each emulator's from its file
    (``emulator.realtime.json``, or ``emulator.<lab>.realtime.json`` with several labs)."""
    out = dict(outcome.realtime)
    for emu in sorted(run_dir.glob("emulator*.realtime.json")):
        try:
            out[emu.name.removesuffix(".realtime.json")] = json.loads(emu.read_text())
        except (OSError, ValueError):
            pass
    return out


def _lab_reports(defn, outcome, probe) -> dict:
    """What each lab reported of its actuators at the end: ``actuators``, ``rest``, ``energy``,
    ``can`` (with several labs each is ``{site: ...}``)."""
    from rths.config.multisite import site_ids

    out = {}
    probes = (probe or {}) if defn.labs else {"experimental": probe}
    for field in ("actuators", "rest", "energy", "can"):
        values = {site: (outcome.reports.get(site) or {}).get(field) for site in site_ids(defn)}
        if field == "actuators":   # a lab that did not report: its nodes' state read over its bus
            for site, state in values.items():
                if state is None and probes.get(site):
                    values[site] = f"{probes[site]['state']} (read from the nodes; the {site} site did not report)"
        out[field] = values if defn.labs else values["experimental"]
    return out


def _node_ids(defn) -> list[int]:
    from rths.emulator.host import node_ids
    from rths.sites.distributed.experimental import emulator_config

    return node_ids(emulator_config(defn))


def _check_injection(injection, defn, attach: bool) -> None:
    """A scenario this run can carry out, or a one-line refusal before anything starts."""
    from rths.config.multisite import lab_view

    name = injection.name
    if attach and injection.kind in ("kill", "stop", "cut", "spike"):
        raise UserError(f"--inject {name}: with --attach the sites are not this run's processes")
    at_lab = injection.target != "numerical"
    if defn.labs and at_lab and injection.lab is None:
        raise UserError(f"--inject {name}: this test has several labs ({', '.join(defn.labs)}); name the one it "
                        f"strikes ({injection.scenario}{'.' if injection.kind in ('kill', 'stop') else ':'}"
                        f"{next(iter(defn.labs))})")
    if injection.lab is not None and not defn.labs:
        raise UserError(f"--inject {name}: this test has one experimental site; drop the lab's name")
    if injection.lab is not None and injection.lab not in defn.labs:
        raise UserError(f"--inject {name}: no lab {injection.lab!r}; the labs are {', '.join(defn.labs)}")
    ex = lab_view(defn, injection.lab).experimental
    if injection.kind == "can" and ex.setup != "can":
        raise UserError(f"--inject {name}: the lab's experimental setup is emulated in process; "
                        "set experimental.setup = \"can\"")
    if injection.target == "emulator" and not (ex.setup == "can" and ex.emulator):
        raise UserError(f"--inject {name}: this run starts no emulator process")
    if injection.target == "drop" and not ex.emulator:
        raise UserError(f"--inject {name}: the emulator host drops the frames; this run starts none")


def _injectors(injections, defn, procs, coordinator, relay) -> list:
    """One running :class:`rths.sites.lab.faults.Injector` per scenario, with its lab's link and bus."""
    from rths.config.multisite import lab_view, site_id
    from rths.sites.lab.faults import Injector

    out = []
    for inj in injections:
        view = lab_view(defn, inj.lab)
        ex = view.experimental
        nodes = (ex.nodes or _node_ids(view)) if ex.setup == "can" else []
        link = relay.get(site_id(inj.lab)) if isinstance(relay, dict) else relay
        out.append(Injector(inj, procs, coordinator, relay=link, bus_url=ex.bus, node_ids=nodes).start())
    return out


def _check_port_free(port: int) -> None:
    """The live view's port must be free on 127.0.0.1 before the sites start (it was found taken
    only once the test ran)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise UserError(f"--live-port {port}: cannot listen on 127.0.0.1:{port} ({exc.strerror or exc}); "
                            "choose another port, or 0 for any free one") from None


def _check_injection_times(injections, defn) -> None:
    """A fault after the test's end would never happen, and the summary would say the run rode
    through it: refused before anything starts."""
    from rths.sites.distributed.numerical import check_numerical

    model, _ = check_numerical(defn)
    if model is None:
        return   # the proposal names what is wrong with the numerical side
    length = model.n_steps * defn.dt
    for inj in injections:
        if inj.at_s >= length:
            raise UserError(f"--inject {inj.scenario}@{inj.at_s:g}: the test lasts {length:g} s; give a time "
                            "within it (or a longer test: --duration)")


def _probe_actuators(defn, procs: dict, outcome, injector) -> dict | None:
    """After a fault: the nodes' device state, read over the bus (the lab's operator console),
    when the emulator is still up.  When the experimental site is dead the nodes are watched until
    their set-point watchdog has put them out of ACTIVE (or 5 s); returns ``{"state", "after_s"}``
    (seconds from the injection) or None; with several labs ``{site: ...}``."""
    from rths.config.multisite import lab_names, lab_view, site_id

    out = {}
    for lab in lab_names(defn):
        suffix = "" if lab is None else f".{lab}"
        out[site_id(lab)] = _probe_lab(lab_view(defn, lab), procs.get("emulator" + suffix), procs.get(site_id(lab)),
                                       site_id(lab), outcome, injector)
    return out if defn.labs else out["experimental"]


def _probe_lab(view, emu, exp, site: str, outcome, injector) -> dict | None:
    if emu is None or emu.poll() is not None or view.experimental.setup != "can":
        return None
    from rths.sites.lab.faults import CanFaultInjector, wait_until

    # the experimental site ramps and holds before it leaves: read the states after that
    if exp is not None and outcome is not None and site in outcome.reports:
        wait_until(lambda: exp.poll() is not None, 15.0)
    try:
        console = CanFaultInjector(view.experimental.bus, view.experimental.nodes or _node_ids(view))
    except Exception:  # noqa: BLE001 - the probe is a convenience of the report
        return None
    try:
        end = time.monotonic() + 5.0
        while True:
            states = set(console.states().values())
            if "ACTIVE" not in states or time.monotonic() > end:
                break
            time.sleep(0.05)
    finally:
        console.close()
    t_inj = getattr(injector, "injected_at", None)
    after = None if t_inj is None else round(injector.coordinator.elapsed() - t_inj, 3)
    return {"state": ",".join(sorted(states)), "after_s": after}


def _injection_summary(injection, injector, outcome, probe) -> dict:
    """The scenario, when it was injected and detected, and by whom (coordinator clock, s); when
    each lab began its soft stop (HOLD, then the ramp to rest)."""
    site = "experimental" if injection.lab is None else f"experimental.{injection.lab}"
    out = {"scenario": injection.name, "at_s": injection.at_s, "detail": getattr(injector, "detail", None),
           "error": getattr(injector, "error", None), "injected_at_s": None, "detected_at_s": None,
           "detection_s": None, "detected_by": None, "device_state_after": probe}
    t_inj = getattr(injector, "injected_at", None)
    if t_inj is None or outcome is None:
        return out
    out["injected_at_s"] = round(t_inj, 4)
    out["injected_unix"] = getattr(injector, "injected_unix", None)   # to find it in the recordings' log times
    t0 = (outcome.reports.get(site) or {}).get("clock_t0_unix")
    if t0 is not None and out["injected_unix"] is not None:
        out["test_time_s"] = round(out["injected_unix"] - t0, 4)   # since the lab's clock started
    out["site_stopped_s"] = None   # the struck lab began its soft stop (HOLD, ramp to rest)
    stopped: dict = {}
    for t, who, state, detail in outcome.events:
        if who in ("coordinator", "injector") or state not in ("stopping", "finished", "gone") or t < t_inj - 1e-3:
            continue
        if state == "finished" and outcome.state == "completed":
            continue
        if out["detected_at_s"] is None:
            out["detected_at_s"], out["detection_s"] = t, round(max(0.0, t - t_inj), 4)
            out["detected_by"] = f"{who}: {detail}" if detail else who
        if who.startswith("experimental") and state in ("stopping", "finished") and who not in stopped:
            stopped[who] = round(max(0.0, t - t_inj), 4)
    out["site_stopped_s"] = stopped.get(site)
    if len(stopped) > 1 or (stopped and site not in stopped):
        out["sites_stopped_s"] = stopped
    late = (outcome.loop or {}).get("late_data") or {}
    if out["detected_at_s"] is None and outcome.state == "completed":
        out["detected_by"] = "not a fault that ends the test" + (f" (late data: {late})" if late else "")
    return out


def _analyze(run_dir: Path, quiet: bool) -> None:
    """Plots of the recordings into the run directory (a failure here never fails the run)."""
    try:
        from rths.sites.recording.analyze import analyze

        analyze(run_dir, plots_dir=run_dir)
    except Exception as exc:  # noqa: BLE001 - the run is recorded; the plots are a convenience
        if not quiet:
            print(f"rths run: the analysis plots failed ({exc}); run `rths analyze {run_dir}`", file=sys.stderr)
