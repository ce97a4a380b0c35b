"""A site's zenoh session for a test, with the test's credentials when it has them.

With ``[security] certs = "DIR"`` in the test definition (the directory ``rths certs`` wrote:
``DIR/<site>/{ca.pem,<site>.pem,<site>.key}``), every site opens its session with mutual TLS and
the test's access control (:func:`rths.bus.security.security_config`): it presents its own
certificate, trusts only the test's CA, accepts publications only from the peer whose certificate
names the site that owns the key, and listens and connects on ``tls/`` endpoints only.  A peer
refused at the handshake leaves zenoh with an empty session: :func:`site_session` then fails at
start, naming the endpoints (:func:`rths.bus.zenoh.open_session` counts the peers).  Through a
router (``[sites] router``) every site connects out to it as a client.

What a site refuses is logged and counted (:mod:`rths.bus.zenoh_log`): the process routes zenoh's
log into its own (``rths site`` installs :class:`~rths.bus.zenoh_log.ZenohLog` first thing), a
:class:`~rths.bus.zenoh_log.LinkWatch` flags a second peer with a certificate already in use, and
the site's final report carries :func:`security_report`, which ``rths run`` merges into
``summary.json`` (:func:`merge_security`).
"""

from __future__ import annotations

from pathlib import Path

from rths.errors import UserError

__all__ = ["site_session", "session_extra", "tls_endpoints", "security_report", "merge_security"]

#: the link watches of this process's secured sessions (kept alive with them)
_WATCHES: list = []


def session_extra(defn, site: str) -> dict | None:
    """The configuration fragment of ``site`` for this test: its credentials (``[security]``)
    and the transport (``[realtime] zenoh_lowlatency``: zenoh's low-latency unicast transport,
    which every peer of the test must run, with QoS off); None when there is neither.

    ``site`` is ``numerical``, ``coordinator``, a lab (``experimental`` or ``experimental.<lab>``,
    whose certificate is ``experimental-<lab>``) or ``router``.  Through a router the sites carry
    their certificates and the router the test's access rules (it enforces them on every
    site's link, :func:`rths.bus.security.security_config`).
    """
    extra: dict = {}
    if defn.scheduling.zenoh_lowlatency:
        # as paths: merged with the security configuration's own transport/link keys, not over them
        extra.update({"transport/unicast/lowlatency": True, "transport/unicast/qos/enabled": False})
    certs = defn.path(defn.security.certs)
    if certs is None:
        return extra or None
    from rths.bus.security import common_name, security_config, site_reads
    from rths.config.multisite import site_ids

    name = common_name(site)
    site_dir = Path(certs) / name
    if not site_dir.is_dir():
        raise UserError(f"security.certs: no directory {site_dir} for the {site} site; run "
                        f"`rths certs --test {defn.test.name} --sites {name} --out {certs}` (or copy {name}/ from "
                        "the issuer)")
    routed = bool(defn.sites.router)
    return {**security_config(site_dir, defn.test.name, site=name, reads=site_reads(site_ids(defn)),
                              access=(site == "router") or not routed), **extra}


def tls_endpoints(endpoints: list[str]) -> list[str]:
    """``tcp/HOST:PORT`` -> ``tls/HOST:PORT`` (``rths run`` with certificates)."""
    return ["tls/" + ep.partition("/")[2] if ep.startswith("tcp/") else ep for ep in endpoints]


def site_session(defn, site: str, listen: list[str], connect: list[str], **kw):
    """Open ``site``'s session (:func:`rths.bus.zenoh.open_session`), secured when the test says so.

    With ``[sites] router`` the site connects out to the router as a client (it listens on
    nothing: a lab behind a firewall accepts no inbound connection) instead of ``listen`` and
    ``connect``.
    """
    from rths.bus.zenoh import open_session

    extra = session_extra(defn, site)
    if defn.sites.router:
        listen, connect = [], list(defn.sites.router)
        kw = {**kw, "mode": "client", "peers": None}
    if defn.security.certs:
        plain = [ep for ep in list(listen) + list(connect) if not ep.startswith(("tls/", "quic/"))]
        if plain:
            raise UserError(f"security.certs is set but the {site} site has plain endpoints {', '.join(plain)}: "
                            "use tls/HOST:PORT in [sites] (or --listen/--connect)")
    session = open_session(listen, connect, extra=extra, **kw)
    if extra is not None and "access_control" in extra:   # a router's client carries no rules to watch
        from rths.bus.zenoh_log import LinkWatch

        names = [name for subject in extra["access_control"]["subjects"] for name in subject["cert_common_names"]]
        _WATCHES.append(LinkWatch(session, names))
    return session


def security_report(defn) -> dict | None:
    """What this site refused, denied and flagged (its final report's ``"security"``), or None
    without ``[security]``; ``denied`` is None unless ``[security] audit`` counted it."""
    if not defn.security.certs:
        return None
    from rths.bus.zenoh_log import ledger

    report = ledger().summary()
    report["audit"] = bool(defn.security.audit)
    if not defn.security.audit:
        report["denied"] = None
    return report


def merge_security(reports: dict[str, dict]) -> dict | None:
    """The sites' :func:`security_report` entries as one (``summary.json`` ``"security"``):
    totals, and every example with the site that saw it."""
    parts = {site: body["security"] for site, body in reports.items() if (body or {}).get("security")}
    if not parts:
        return None
    audit = all(p.get("audit") for p in parts.values())
    out: dict = {"refused": sum(p["refused"] for p in parts.values()),
                 "denied": sum(p["denied"] or 0 for p in parts.values()) if audit else None,
                 "duplicates": sum(p.get("duplicates", 0) for p in parts.values()), "audit": audit,
                 "examples": [{"site": site, **ex} for site, p in parts.items() for ex in p.get("examples", [])],
                 "sites": sorted(parts)}
    return out
