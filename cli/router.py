"""``rths router --listen tcp/HOST:PORT [--test TEST.toml]``: the meeting point of labs behind firewalls.

A lab behind a firewall accepts no inbound connection.  Every site of a test can instead connect
out to a zenoh router (``[sites] router = ["tcp/HOST:PORT"]`` in the test definition): this one,
or an existing ``zenohd``.  The router relays between its clients (the numerical site, every
lab, the coordinator); scouting is off and it listens only where it is told.  With ``--test`` of
a test with ``[security] certs``, it listens on ``tls/`` with the test's ``router`` certificate
(``rths certs --sites ...,router``) and enforces the test's access rules on every site's link,
the rules the sites enforce between themselves as peers.
"""

from __future__ import annotations

import signal
import sys
import threading

from rths.errors import UserError

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser(
        "router", help="a zenoh router the sites of a test connect out to (labs behind firewalls)",
        description="Run a zenoh session in router mode (scouting off) that the sites of a test connect out to "
                    "([sites] router in the test definition): for labs that accept no inbound connection.  With "
                    "--test of a test with [security] certs it uses the test's router certificate and enforces "
                    "the test's access rules.  Stops on SIGINT or SIGTERM.")
    p.add_argument("--listen", action="append", required=True, metavar="EP",
                   help="endpoint to listen on, repeatable (tcp/HOST:PORT, tls/HOST:PORT)")
    p.add_argument("--test", metavar="TEST.toml", help="the test definition (its certificates and access rules)")
    p.set_defaults(func=run)


def run(args) -> int:
    from rths.bus.zenoh import check_endpoint, open_router

    for ep in args.listen:
        check_endpoint(ep, field="--listen")
    extra = None
    if args.test:
        from rths.config.definition import load_test
        from rths.sites.distributed.secure import session_extra

        defn = load_test(args.test)
        extra = session_extra(defn, "router")
        plain = [ep for ep in args.listen if extra is not None and not ep.startswith(("tls/", "quic/"))]
        if plain:
            raise UserError(f"--listen {', '.join(plain)}: the test has [security] certs; listen on tls/HOST:PORT")
    session = open_router(args.listen, extra=extra)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    print(f"rths router: listening on {', '.join(args.listen)}" + (" (the test's TLS and access rules)" if extra else ""),
          file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    print("rths router: stopped", file=sys.stderr, flush=True)
    return 0
