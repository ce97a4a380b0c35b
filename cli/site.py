"""``rths site numerical|experimental|emulator``: one site of a test, for sites on different machines.

``rths run`` starts all three on one machine; to span two labs, start each where it belongs with
the same test definition and the endpoints between them (the experimental site listens, the
numerical site connects to it, the coordinator connects to both)::

    lab A$ rths site experimental --test test.toml --listen tcp/0.0.0.0:7447
    lab A$ rths site emulator --test test.toml          # or real CiA 408 nodes on the bus
    lab B$ rths site numerical --test test.toml --listen tcp/0.0.0.0:7448 --connect tcp/LAB_A:7447
    lab B$ rths run test.toml --attach --connect tcp/LAB_A:7447 --connect tcp/127.0.0.1:7448

A test with several labs (``[experimental.<lab>]``) starts each lab's site and emulator with
``--name LAB``; with ``[sites] router`` every site connects out to the router instead.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

from rths.cli.common import positive
from rths.errors import UserError

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser(
        "site", help="run one site of a test (numerical, experimental or emulator)",
        description="Run one site of a test as its own process: the numerical substructure, the "
                    "experimental site (controller, CAN master, limits), or the emulated lab's actuator "
                    "controllers. `rths run` starts all of them on one machine.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("role", choices=["numerical", "experimental", "emulator"], help="which site")
    p.add_argument("--test", required=True, metavar="TEST.toml", help="the test definition (the same file at every site)")
    p.add_argument("--listen", action="append", metavar="EP",
                   help="zenoh endpoint to listen on, repeatable (default: the test's [sites] entry)")
    p.add_argument("--connect", action="append", metavar="EP",
                   help="zenoh endpoint to connect to, repeatable (default: the test's [sites] entry; "
                        "the numerical site connects to the experimental site's)")
    p.add_argument("--run-dir", metavar="DIR", help="where the site writes its recording and model (default: none)")
    p.add_argument("--name", metavar="LAB",
                   help="experimental or emulator: which lab of a test with several experimental sites "
                        "([experimental.LAB] in the test definition)")
    p.add_argument("--spawn-emulator", action="store_true",
                   help="experimental: start the emulator behind the bus too (rths run starts it separately)")
    p.add_argument("--start-timeout", type=positive("--start-timeout", "s"), default=60.0, metavar="S",
                   help="seconds to wait for the peers at start")
    p.set_defaults(func=run)


def _interrupt(signum, frame):  # noqa: ARG001
    raise KeyboardInterrupt


def _endpoints(args, defn, role: str) -> tuple[list[str], list[str]]:
    from rths.bus.zenoh import check_endpoint
    from rths.config.multisite import lab_view, lab_views

    if defn.sites.router:   # every site connects out to the router; none listens
        if args.listen or args.connect:
            raise UserError(f"{role}: the test's sites connect to the router {', '.join(defn.sites.router)} "
                            "([sites] router); drop --listen/--connect")
        return [], list(defn.sites.router)
    mine = getattr(lab_view(defn, args.name).sites if role == "experimental" else defn.sites, role)
    listen = args.listen if args.listen else list(mine.listen)
    connect = args.connect if args.connect else list(mine.connect)
    if role == "numerical" and not connect:   # every lab's listen endpoint
        connect = [ep for view in lab_views(defn).values() for ep in view.sites.experimental.listen[:1]
                   if not ep.endswith(":0")]
        if len(connect) < len(lab_views(defn)):
            raise UserError("numerical: give --connect tcp/HOST:PORT of every experimental site "
                            "(or [sites.experimental] listen with a port in the test definition)")
    for ep in listen:
        check_endpoint(ep, field="--listen")
    for ep in connect:
        check_endpoint(ep, field="--connect")
    if any(ep.endswith(":0") for ep in listen) and role == "experimental":
        raise UserError("experimental: --listen needs a port (tcp/HOST:PORT) so the other sites can connect")
    return listen, connect


def run(args) -> int:
    from rths.config.definition import load_test

    defn = load_test(args.test)
    # stop cleanly on SIGTERM (rths run ends its sites this way): the finally blocks put the
    # actuators in HOLD and close the recording
    signal.signal(signal.SIGTERM, _interrupt)
    logging.getLogger("rths").setLevel(logging.INFO)
    # The loop shares the GIL with the recorder's writer thread and zenoh's callbacks: at the
    # default 5 ms switch interval a waking loop can wait a whole interval for a busy writer, which
    # is five periods at 1024 Hz.  At 100 us the writer gives the GIL back within a tenth of one.
    sys.setswitchinterval(defn.scheduling.switch_interval_us * 1e-6)
    from rths.cli.common import check_folder
    from rths.config.multisite import lab_view

    run_dir = check_folder(args.run_dir, "--run-dir")   # created when missing
    if args.name is not None and args.role == "numerical":
        raise UserError("--name names a lab (experimental or emulator); the numerical site serves every lab")
    lab = defn if args.role == "numerical" else lab_view(defn, args.name)
    if lab.experimental.setup == "can" and args.role in ("emulator", "experimental"):
        from rths.cli.common import check_bus

        check_bus(lab.experimental.bus, f"experimental.{args.name}.bus" if args.name else "experimental.bus")
    if args.role == "emulator":
        return _emulator(lab, run_dir, args.name)
    from rths.bus.zenoh import size_runtime

    size_runtime(defn.scheduling.zenoh_runtime)   # before the session opens
    listen, connect = _endpoints(args, defn, args.role)
    # zenoh's own log (its refusals among it) into this site's log, before any session opens
    from rths.bus.zenoh_log import AUDIT_FILTER, DEFAULT_FILTER, ZenohLog

    ZenohLog.install(AUDIT_FILTER if defn.security.audit else DEFAULT_FILTER)
    print(f"rths site {args.role}: test {defn.test.name}, listening on {', '.join(listen) or '-'}"
          + (f", connecting to {', '.join(connect)}" if connect else ""), file=sys.stderr, flush=True)
    if args.role == "numerical":
        from rths.sites.distributed.numerical import serve_numerical

        return serve_numerical(defn, listen=listen, connect=connect, run_dir=run_dir,
                               start_timeout=args.start_timeout)
    from rths.sites.distributed.experimental import serve_experimental

    return serve_experimental(defn, listen=listen, connect=connect, run_dir=run_dir, name=args.name,
                              spawn_emulator=args.spawn_emulator, start_timeout=args.start_timeout)


def _emulator(defn, run_dir: Path | None, name: str | None = None) -> int:
    """The emulated lab's actuator controllers on the test's bus (what ``rths emulator`` runs), its
    loop at the test's real-time scheduling (what it got: ``emulator.realtime.json`` in the run
    directory, ``emulator.<name>.realtime.json`` for lab ``name`` of several)."""
    import json
    import threading

    from rths.emulator.host import serve_emulator
    from rths.sites.distributed.experimental import emulator_config
    from rths.sites.loop.scheduling import LoopScheduling, scheduling_plan

    if defn.experimental.setup != "can":
        raise UserError("emulator: the test's experimental.setup is 'emulated' (the plant runs inside the "
                        "experimental site); an emulator process serves setup = 'can' only")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    rt = defn.scheduling
    with LoopScheduling("emulator", scheduling_plan(rt, "emulator", defn.realtime)) as grant:
        # a real-time loop blocks on the bus; at normal priority it polls around each SYNC
        spin = (rt.spin_us if grant.policy == "SCHED_FIFO" else defn.experimental.emulator_spin_us) * 1e-6
        print(f"rths site emulator: {grant.policy} {grant.priority}: {grant.why}", file=sys.stderr, flush=True)
        if run_dir is not None:
            got = run_dir / f"emulator{'' if name is None else '.' + name}.realtime.json"
            got.write_text(json.dumps(grant.as_dict() | {"spin_us": spin * 1e6}))
        serve_emulator(defn.experimental.bus, emulator_config(defn), stop=stop, spin=spin)
    return 0
