"""The processes of one ``rths run`` on this machine: start them, join them, stop them.

:func:`start_sites` resolves the endpoints and buses of a test, writes the run directory's
``test.toml`` and starts every site as its own process (through ``[sites] router`` when the test
has one: every site then connects out to it): the numerical site; for each lab its
experimental site and, for ``setup = "can"``, its emulator (each lab on its own CAN bus: ``udp:``
gets a private interface-local group per lab); an emulated WAN between the numerical site and
each lab when the test asks for one.  A test with one lab names its processes ``numerical``,
``experimental``, ``emulator``; with several, ``experimental.<lab>`` and ``emulator.<lab>``.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from rths.errors import UserError

__all__ = ["start_sites", "connect", "stop", "private_bus", "coordinator_endpoints"]

#: processes that serve until they are told to stop (stopped last)
SERVICES = ("emulator", "wan")


def private_bus(bus: str) -> str:
    """The default ``udp:`` group is shared by every run on the host: give this run its own."""
    if bus != "udp:":
        return bus
    return f"udp:ff11::{random.randrange(0x100, 0xFFFF):x}@{random.randrange(40000, 60000)}"


def _service(name: str) -> bool:
    return name.partition(".")[0] in SERVICES


def start_sites(defn, run_dir: Path, *, relay: bool = False):
    """Resolve endpoints and buses, write ``test.toml``, start the site processes.

    ``relay``: put a link the run can cut between the numerical site and each lab (an in-process
    :class:`rths.sites.distributed.wan.TcpRelay` with the test's WAN profile, for fault injection)
    instead of the ``wan`` process.  Returns ``(defn, {process: Popen})``, and with ``relay`` the
    relay as a third item (with several labs ``{site: relay}``); the caller stops them.
    """
    from rths.bus.zenoh import free_port
    from rths.config.definition import apply_overrides, dump_toml, parse_test
    from rths.config.multisite import lab_names, lab_view, site_id
    from rths.emulator.host import die_with_parent

    link = defn.link
    wan = bool(link.wan_delay_ms or link.wan_jitter_ms or link.wan_loss or link.wan_profile) or relay
    if relay and link.wan_loss:
        raise UserError("--inject cut:link / spike:link cut a TCP link; drop link.wan_loss (a datagram link)")
    secure = bool(defn.security.certs)
    if secure and link.wan_loss:
        raise UserError("security.certs: TLS runs over TCP; drop link.wan_loss (a datagram link)")
    proto = "udp" if link.wan_loss else "tls" if secure else "tcp"
    routed = bool(defn.sites.router)
    if routed and wan:
        raise UserError("[sites] router: the sites reach each other through the router; an emulated WAN or a link "
                        "to cut (--wan-*, --inject cut:link/spike:link) needs their direct links: remove router")
    labs = lab_names(defn)
    _check_buses(defn)
    ports = {lab: (free_port(), free_port()) for lab in labs}   # each lab's listen and relay ports
    nu_ep = [f"{'tls' if secure else 'tcp'}/127.0.0.1:{free_port()}"]
    # the numerical site reaches each lab through the emulated WAN, when there is one; the
    # coordinator talks to every site directly
    via = [f"{proto}/127.0.0.1:{ports[lab][1 if wan else 0]}" for lab in labs]
    # each lab behind a CAN bus its own group (an emulated setup uses no bus)
    buses = {("experimental.bus" if lab is None else f"labs.{lab}.bus"): private_bus(lab_view(defn, lab).experimental.bus)
             for lab in labs if lab_view(defn, lab).experimental.setup == "can"}
    defn = apply_overrides(defn.with_absolute_paths(), **buses)
    data = defn.model_dump(by_alias=True)
    for lab in labs if not routed else ():   # through a router no site listens
        ep = {"listen": [f"{proto}/127.0.0.1:{ports[lab][0]}"] + ([f"tcp/127.0.0.1:{free_port()}"] if proto == "udp" else []),
              "connect": []}
        if lab is None:
            data["sites"]["experimental"] = ep
        else:
            data["sites"]["labs"][lab] = ep
    if not routed:
        data["sites"]["numerical"] = {"listen": nu_ep, "connect": via}
    defn = parse_test(data, "resolved test", base_dir=defn.base_dir)
    run_dir = run_dir.resolve()   # the sites may run in the test definition's folder
    test_file = run_dir / "test.toml"
    test_file.write_text(f"# resolved by rths run at {datetime.now(UTC).isoformat()}\n"
                         + (f"# relative paths are relative to {defn.base_dir}\n" if defn.base_dir else "")
                         + dump_toml(defn))
    py = [sys.executable, "-m", "rths"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs: dict[str, subprocess.Popen] = {}
    cwd = defn.base_dir or None

    def start(name: str, cmd: list[str]) -> None:
        log = open(run_dir / f"{name}.log", "w")
        procs[name] = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                       env=env, cwd=cwd, preexec_fn=die_with_parent)
        log.close()

    relays = {}
    for lab in labs:
        site, (ex_port, relay_port) = site_id(lab), ports[lab]
        suffix = "" if lab is None else f".{lab}"
        if relay:
            from rths.bus.link_model import WanProfile
            from rths.sites.distributed.wan import TcpRelay

            profile = (WanProfile.load(defn.path(link.wan_profile)) if link.wan_profile else
                       WanProfile(delay_ms=link.wan_delay_ms / 2.0, jitter_ms=link.wan_jitter_ms / 2 ** 0.5))
            relays[site] = TcpRelay(relay_port, ex_port, profile).start()
        elif wan:
            start("wan" + suffix, [sys.executable, "-m", "rths.sites.distributed.wan", "--listen", str(relay_port),
                                   "--connect", str(ex_port)]
                  + (["--udp"] if proto == "udp" else [])
                  + (["--profile", str(defn.path(link.wan_profile).resolve())] if link.wan_profile else
                     ["--delay-ms", repr(link.wan_delay_ms / 2.0), "--jitter-ms", repr(link.wan_jitter_ms / 2 ** 0.5),
                      "--loss", repr(link.wan_loss)]))
        ex = lab_view(defn, lab).experimental
        name = [] if lab is None else ["--name", lab]
        if ex.setup == "can" and ex.emulator:
            start("emulator" + suffix, py + ["site", "emulator", "--test", str(test_file), "--run-dir", str(run_dir)]
                  + name)
        start(site, py + ["site", "experimental", "--test", str(test_file), "--run-dir", str(run_dir)] + name)
    start("numerical", py + ["site", "numerical", "--test", str(test_file), "--run-dir", str(run_dir)])
    # which processes belong to this run (for the lab's operator, and for fault tests)
    (run_dir / "sites.json").write_text(json.dumps({name: p.pid for name, p in procs.items()}, indent=2))
    if not relay:
        return defn, procs
    return defn, procs, (relays["experimental"] if None in labs else relays)


def _check_buses(defn) -> None:
    """Two labs on this machine cannot share a CAN bus (their nodes would answer each other's
    SYNC); ``udp:`` is given a private group per lab."""
    from rths.config.multisite import lab_names, lab_view

    seen: dict[str, str | None] = {}
    for lab in lab_names(defn):
        ex = lab_view(defn, lab).experimental
        if ex.setup != "can" or ex.bus == "udp:":
            continue
        if ex.bus in seen:
            raise UserError(f"experimental.{lab}.bus = {ex.bus!r} is lab {seen[ex.bus]}'s bus too; on one machine give "
                            "each lab its own (udp: gets a private group per lab, or its own SocketCAN interface)")
        seen[ex.bus] = lab


def coordinator_endpoints(defn) -> list[str]:
    """Where the coordinator reaches every site of a resolved definition: each lab's first TCP
    (or TLS) endpoint and the numerical site's."""
    from rths.config.multisite import lab_views

    if defn.sites.router:
        return list(defn.sites.router)
    out = []
    for view in lab_views(defn).values():
        out += [ep for ep in view.sites.experimental.listen if ep.startswith(("tcp/", "tls/"))][:1]
    return out + list(defn.sites.numerical.listen)


def connect(endpoints: list[str], procs: dict, run_dir: Path, timeout: float = 60.0, extra: dict | None = None,
            mode: str = "peer"):
    """The coordinator's session to the sites (``mode = "client"``: to their router); a site that
    dies while starting is named, with the last line of its log, instead of a minute of waiting."""
    from rths.bus.zenoh import open_session
    from rths.errors import LinkSilentError

    end = time.monotonic() + timeout
    while True:
        for name, proc in procs.items():
            if proc.poll() is not None:
                log = run_dir / f"{name}.log"
                last = log.read_text().strip().splitlines()[-1:] if log.exists() else []
                raise LinkSilentError(f"the {name} site exited while starting (status {proc.returncode})"
                                      + (f": {last[0]}" if last else "") + f"; see {log}")
        try:
            return open_session([], endpoints, timeout=min(2.0, max(0.2, end - time.monotonic())), extra=extra,
                                mode=mode)
        except LinkSilentError:
            if time.monotonic() > end:
                raise


def stop(procs: dict, timeout: float = 10.0) -> dict:
    """Wait for the sites, then SIGTERM, then SIGKILL; the emulators and WAN relays last."""
    end = time.monotonic() + timeout
    codes = {}
    for name in [n for n in procs if not _service(n)] + [n for n in procs if _service(n)]:
        proc = procs[name]
        if _service(name):
            proc.terminate()
        try:
            proc.wait(max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        codes[name] = proc.returncode
    return codes
