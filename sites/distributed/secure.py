"""A site's zenoh session for a test, with the test's credentials when it has them.

With ``[security] certs = "DIR"`` in the test definition (the directory ``rths certs`` wrote:
``DIR/<site>/{ca.pem,<site>.pem,<site>.key}``), every site opens its session with mutual TLS and
the test's access control (:func:`rths.bus.security.security_config`): it presents its own
certificate, trusts only the test's CA, accepts publications only from the peer whose certificate
names the site that owns the key, and listens and connects on ``tls/`` endpoints only.  A peer
refused at the handshake leaves zenoh with an empty session: :func:`site_session` then fails at
start, naming the endpoints (:func:`rths.bus.zenoh.open_session` counts the peers).
"""

from __future__ import annotations

from pathlib import Path

from rths.errors import UserError

__all__ = ["site_session", "session_extra", "tls_endpoints"]


def session_extra(defn, site: str) -> dict | None:
    """The configuration fragment of ``site`` for this test (None without ``[security]``)."""
    certs = defn.path(defn.security.certs)
    if certs is None:
        return None
    from rths.bus.security import security_config

    site_dir = Path(certs) / site
    if not site_dir.is_dir():
        raise UserError(f"security.certs: no directory {site_dir} for the {site} site; run "
                        f"`rths certs --test {defn.test.name} --out {certs}` (or copy {site}/ from the issuer)")
    return security_config(site_dir, defn.test.name, site=site)


def tls_endpoints(endpoints: list[str]) -> list[str]:
    """``tcp/HOST:PORT`` -> ``tls/HOST:PORT`` (``rths run`` with certificates)."""
    return ["tls/" + ep.partition("/")[2] if ep.startswith("tcp/") else ep for ep in endpoints]


def site_session(defn, site: str, listen: list[str], connect: list[str], **kw):
    """Open ``site``'s session (:func:`rths.bus.zenoh.open_session`), secured when the test says so."""
    from rths.bus.zenoh import open_session

    extra = session_extra(defn, site)
    if extra is not None:
        plain = [ep for ep in list(listen) + list(connect) if not ep.startswith(("tls/", "quic/"))]
        if plain:
            raise UserError(f"security.certs is set but the {site} site has plain endpoints {', '.join(plain)}: "
                            "use tls/HOST:PORT in [sites] (or --listen/--connect)")
    return open_session(listen, connect, extra=extra, **kw)
