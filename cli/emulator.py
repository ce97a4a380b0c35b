"""``rths emulator``: run a host of emulated CiA 408 actuator nodes on a CAN bus until stopped."""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path

from rths.errors import UserError

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``emulator`` subcommand."""
    p = subparsers.add_parser(
        "emulator",
        help="run emulated CANopen (CiA 408) actuator controllers on a CAN bus",
        description=(
            "Run a host of emulated CiA 408 servo-hydraulic actuator nodes on a CAN bus until "
            "SIGINT/SIGTERM (then a final EMCY and heartbeat).  Without --config: one node, id 1, "
            "the benchmark plant in axis-position mode.  plant = \"mr_damper\" hosts an MR damper behind "
            "the actuator node with its current driver as a node of its own (examples/emulator_mr_damper.toml; "
            "SIGUSR2 powers that driver off, a fault injection)."
        ),
    )
    p.add_argument("--bus", default="udp:",
                   help="bus URL: socketcan:CHANNEL, udp: or udp:GROUP@PORT (GROUP in ff11::/16), "
                        "virtual:NAME (default: udp:)")
    p.add_argument("--config", metavar="FILE", help="emulator host configuration (JSON or TOML)")
    p.add_argument("--spin-us", type=float, default=None, metavar="US",
                   help="in real-time operation (a master declared the SYNC period in 0x1006), poll the "
                        "bus instead of blocking from US microseconds before each expected SYNC "
                        "(default 400; 0 always blocks, inf always polls): a blocked process wakes up "
                        "late on a virtual machine")
    p.add_argument("--eds", action="store_true", help="print the path of the shipped EDS file and exit")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Serve until a signal arrives."""
    from rths.bus.canopen_proto import eds_path

    if args.eds:
        print(eds_path())
        return 0
    # handlers first: a SIGTERM during the imports below still ends with the final frames
    stop = threading.Event()

    def _stop(signum, frame) -> None:  # noqa: ARG001
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    from rths.cli.common import check_bus
    from rths.emulator.host import DEFAULT_SPIN, host_config, serve_emulator

    check_bus(args.bus)   # a SocketCAN channel this kernel lacks: one line, not a socket error
    if args.config is not None and not Path(args.config).is_file():
        raise UserError(f"--config {args.config}: no such file; give an emulator configuration (e.g. "
                        "examples/emulator_physical.toml), or drop --config for the benchmark's node")
    config = host_config(args.config)
    spin = DEFAULT_SPIN if args.spin_us is None else args.spin_us * 1e-6
    if not spin >= 0:
        raise UserError(f"--spin-us: {args.spin_us} is not a polling lead; give microseconds >= 0 (or inf)")
    serve_emulator(args.bus, config, spin=spin, stop=stop)
    return 0
