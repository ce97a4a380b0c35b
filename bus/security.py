"""Security for distributed tests: a test's certificates, zenoh mutual TLS, access control.

A distributed hybrid test links sites (``numerical``, ``experimental``, ``coordinator``) over
zenoh.  Whoever can publish a target on the experimental site's key moves a hydraulic actuator,
so rths gives every test its own certificate authority and locks every link to it:

1. :func:`create_test_ca` makes the test's CA (an ECDSA P-256 key and a self-signed certificate,
   valid for a few weeks) and :func:`issue_site_certificate` one certificate per site, whose
   common name is the site's name and whose subject alternative names carry ``localhost``,
   ``127.0.0.1`` and the site's hosts.  :func:`certs_main` is ``rths certs``.
2. :func:`tls_config` gives the zenoh configuration entries of mutual TLS: every site presents
   its certificate when it listens and when it connects, and a listening site accepts only
   clients whose certificate the test's CA signed.
3. :func:`access_control_config` gives the zenoh access-control entries: default deny; each site
   may publish only under its own ``rths/<test>/<site>/**`` and subscribe only to the keys of
   the sites it reads; peers are identified by their certificate's common name.  Every site
   carries the same rules and enforces them on its own links, in and out.  In a test with
   several labs each lab is site ``experimental.<lab>`` (certificate ``experimental-<lab>``,
   :func:`common_name`; :func:`site_reads`).  Sites that reach each other through a router
   connect to it as clients: the router (certificate ``router``) carries the rules and enforces
   them on every site's link, the clients carry their certificates only.
4. :func:`probe_tls` checks, before zenoh connects, that the peer at an endpoint presents a
   certificate of this test's CA with the expected site name and accepts ours;
   :func:`check_connected` checks that a session really has its peers (a refused zenoh
   connection otherwise leaves a silent, empty session).

What zenoh does on its own (zenoh 1.x, measured with eclipse-zenoh 1.10.2): the *listening* side
of a TLS link with ``enable_mtls`` trusts only ``root_ca_certificate``; the *connecting* side also
trusts the public web root CAs (its client configuration always loads the webpki roots, with no
switch to turn them off).  A server holding a publicly trusted certificate for the lab's host name
could therefore complete a TLS handshake with a connecting site.  rths closes that gap twice: the
access control names the test's sites by certificate common name, and site names are single DNS
labels (no dots), which no public CA may issue a certificate for (CA/Browser Forum Baseline
Requirements, internal names), so such a server can neither receive nor publish anything; and
:func:`probe_tls` refuses it at start.

The functions return *configuration fragments*: ``{path: value}`` with zenoh's JSON5 key paths,
merged into a :class:`zenoh.Config` by :func:`apply_config` (``Config.insert_json5`` per entry).

References
----------
zenoh configuration reference (``DEFAULT_CONFIG.json5`` of eclipse-zenoh 1.x): sections
``transport/link/tls`` and ``access_control``.  RFC 5280 (X.509 profile); RFC 8446 (TLS 1.3).
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import json
import os
import re
import socket
import ssl
import stat
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from rths.errors import LinkSilentError, UserError

__all__ = [
    "SITES",
    "DEFAULT_READS",
    "CertificateAuthority",
    "SiteFiles",
    "create_test_ca",
    "load_test_ca",
    "issue_site_certificate",
    "certs_main",
    "tls_config",
    "access_control_config",
    "security_config",
    "key_prefix",
    "common_name",
    "site_reads",
    "apply_config",
    "check_connected",
    "probe_tls",
]

#: the sites of a distributed test, in the order ``rths certs`` issues them by default
SITES = ("numerical", "experimental", "coordinator")
#: whose keys each site subscribes to (it publishes under its own prefix only)
DEFAULT_READS: dict[str, tuple[str, ...]] = {
    "numerical": ("experimental", "coordinator"),
    "experimental": ("numerical", "coordinator"),
    "coordinator": ("numerical", "experimental"),
}
#: validity of a test's credentials by default (days)
DEFAULT_DAYS = 30
#: clock difference between two labs the certificates tolerate (their validity starts this early)
CLOCK_SKEW = _dt.timedelta(minutes=10)

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,62}")
_TEST_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,62}")
_CA_DIR = "ca"
_PUT = ["put", "delete"]
_SUBSCRIBE = ["declare_subscriber"]
_TOKEN = ["liveliness_token"]
_WATCH = ["declare_liveliness_subscriber", "liveliness_query"]


def _check_name(value: str, field: str) -> str:
    """A site name: one key-expression chunk and one DNS label (letters, digits, - and _; no dots,
    so that no public CA can issue a certificate with this common name)."""
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise UserError(f"{field} {value!r}: use 1-63 letters, digits, '-' or '_', starting with a letter or "
                        "digit (no dots, no '/', '*', '$' or spaces: it names zenoh keys and certificates)")
    return value


def _check_test_id(value: str, field: str = "test id") -> str:
    """A test id: one key-expression chunk (letters, digits, '-', '_', '.')."""
    if not isinstance(value, str) or not _TEST_ID.fullmatch(value):
        raise UserError(f"{field} {value!r}: use 1-63 letters, digits, '-', '_' or '.', starting with a letter or "
                        "digit (no '/', '*', '$', '#', '?' or spaces: it names the test's zenoh keys)")
    return value


def _check_site(value: str, field: str = "site name") -> str:
    """A site id: a site name, or ``experimental.<lab>`` (a lab of a test with several)."""
    head, dot, lab = value.partition(".") if isinstance(value, str) else (value, "", "")
    if dot and head != "experimental":
        raise UserError(f"{field} {value!r}: only a lab's site id has a dot (experimental.<lab>)")
    _check_name(head, field)
    if dot:
        _check_name(lab, field)
    return value


def common_name(site: str) -> str:
    """The certificate common name of a site: its id, ``experimental.<lab>`` as ``experimental-<lab>``
    (a single DNS label, which no public CA may issue; see the module notes)."""
    return _check_site(site).replace(".", "-")


def site_reads(labs: Sequence[str] = ("experimental",)) -> dict[str, tuple[str, ...]]:
    """Whose keys each site of a test subscribes to: the numerical site reads every lab and the
    coordinator, each lab the numerical site and the coordinator, the coordinator every site."""
    labs = tuple(labs)
    reads = {"numerical": labs + ("coordinator",), "coordinator": ("numerical",) + labs}
    reads.update(dict.fromkeys(labs, ("numerical", "coordinator")))
    return reads


def key_prefix(test_id: str, site: str | None = None) -> str:
    """``rths/<test>`` or ``rths/<test>/<site>``: where a test's (or a site's) keys live."""
    base = f"rths/{_check_test_id(test_id)}"
    return base if site is None else f"{base}/{_check_site(site)}"


# ----------------------------------------------------------------------------------------
# certificates
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CertificateAuthority:
    """A test's certificate authority: its certificate, its key, and where they are stored."""

    test_id: str
    certificate: x509.Certificate
    private_key: ec.EllipticCurvePrivateKey
    cert_path: Path
    key_path: Path


@dataclass(frozen=True)
class SiteFiles:
    """The three files one site needs: the test's CA certificate, its certificate, its key.

    :meth:`load` checks them (present, key readable by the owner only, certificate signed by the
    CA, named after the site, valid now) so that a mistake is reported before zenoh starts.
    """

    site: str
    ca_certificate: Path
    certificate: Path
    private_key: Path

    @classmethod
    def in_dir(cls, directory: str | Path, site: str | None = None) -> SiteFiles:
        """The file names ``rths certs`` writes: ``DIR/ca.pem``, ``DIR/<site>.pem``, ``DIR/<site>.key``.

        ``site`` defaults to the directory's name (``rths certs`` writes ``OUT/<site>/``).
        """
        d = Path(directory)
        site = _check_name(site if site is not None else d.name, "site name")
        return cls(site, d / "ca.pem", d / f"{site}.pem", d / f"{site}.key")

    @classmethod
    def load(cls, directory: str | Path, site: str | None = None, *, valid_for: float = 0.0) -> SiteFiles:
        """:meth:`in_dir`, then :meth:`check`."""
        files = cls.in_dir(directory, site)
        files.check(valid_for=valid_for)
        return files

    def check(self, *, valid_for: float = 0.0) -> x509.Certificate:
        """Check the files; return the site's certificate.

        Parameters
        ----------
        valid_for : float
            Seconds from now for which the certificates must stay valid (e.g. the test's duration).

        Raises
        ------
        UserError
            Naming the file and the fix.
        """
        for path in (self.ca_certificate, self.certificate, self.private_key):
            if not path.is_file():
                raise UserError(f"{path}: no such file; create the test's certificates with `rths certs` and "
                                f"copy the directory {self.site}/ to this site")
        mode = stat.S_IMODE(self.private_key.stat().st_mode)
        if mode & 0o077:
            raise UserError(f"{self.private_key}: the private key is readable by others (mode {mode:o}); "
                            f"run `chmod 600 {self.private_key}`")
        ca = _read_certificate(self.ca_certificate)
        cert = _read_certificate(self.certificate)
        try:
            cert.verify_directly_issued_by(ca)
        except (ValueError, TypeError, InvalidSignature) as exc:
            raise UserError(f"{self.certificate} was not issued by the CA in {self.ca_certificate} "
                            f"({exc or 'bad signature'}); use the files of one `rths certs` run") from None
        names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
        if not names or names[0].value != self.site:
            found = names[0].value if names else None
            raise UserError(f"{self.certificate} names site {found!r}, not {self.site!r}")
        key = serialization.load_pem_private_key(self.private_key.read_bytes(), password=None)
        if key.public_key().public_numbers() != cert.public_key().public_numbers():
            raise UserError(f"{self.private_key} is not the key of {self.certificate}")
        now = _dt.datetime.now(_dt.UTC)
        until = now + _dt.timedelta(seconds=valid_for)
        for path, c in ((self.ca_certificate, ca), (self.certificate, cert)):
            if now < c.not_valid_before_utc:
                raise UserError(f"{path} is valid only from {c.not_valid_before_utc:%Y-%m-%d %H:%M} UTC: check "
                                "this machine's clock")
            if until > c.not_valid_after_utc:
                raise UserError(f"{path} expires {c.not_valid_after_utc:%Y-%m-%d %H:%M} UTC, before the test ends; "
                                "issue new certificates with `rths certs`")
        return cert


    def expiries(self) -> list[tuple[Path, str, _dt.datetime]]:
        """``(file, common name, not valid after)`` of the site's certificate and of the test's CA."""
        out = []
        for path in (self.certificate, self.ca_certificate):
            cert = _read_certificate(path)
            names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
            out.append((path, str(names[0].value) if names else "", cert.not_valid_after_utc))
        return out


def _read_certificate(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except ValueError as exc:
        raise UserError(f"{path}: not a PEM certificate ({exc})") from None


def _write_private(path: Path, data: bytes) -> None:
    """Write a key readable by its owner only (0600), created so from the start."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(path, 0o600)  # O_CREAT's mode does not apply to an existing file


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _cert_pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _subject(test_id: str, common_name: str) -> x509.Name:
    return x509.Name([
        x509.NameAttribute(NameOID.ORGANIZATION_NAME, "rths"),
        x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, f"test {test_id}"),
        x509.NameAttribute(NameOID.COMMON_NAME, common_name),
    ])


def _check_days(days: float) -> float:
    if not (isinstance(days, (int, float)) and 0 < days <= 3650):
        raise UserError(f"days {days!r}: the certificates' validity in days, more than 0 and at most 3650")
    return float(days)


def create_test_ca(directory: str | Path, test_id: str, *, days: float = DEFAULT_DAYS,
                   overwrite: bool = False) -> CertificateAuthority:
    """Create a test's certificate authority in ``directory`` (``ca.pem``, ``ca.key`` with mode 0600).

    Parameters
    ----------
    directory : path
        Created if needed.  Keep ``ca.key`` with whoever issues the certificates; the sites need
        only ``ca.pem``.
    test_id : str
        The test's id (letters, digits, ``-``, ``_``): it names the keys ``rths/<test>/...``.
    days : float
        Validity from now (it starts :data:`CLOCK_SKEW` earlier, for the labs' clocks).
    overwrite : bool
        Replace an existing CA (every certificate it issued stops working).
    """
    _check_test_id(test_id)
    days = _check_days(days)
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    cert_path, key_path = d / "ca.pem", d / "ca.key"
    if not overwrite and (cert_path.exists() or key_path.exists()):
        raise UserError(f"{d} already holds a CA; use it (load_test_ca) or pass overwrite=True (--force) to replace it")
    key = ec.generate_private_key(ec.SECP256R1())
    now = _dt.datetime.now(_dt.UTC)
    name = _subject(test_id, f"rths test CA {test_id}")
    ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - CLOCK_SKEW)
        .not_valid_after(now + _dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                     crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(ski, critical=False)
        .sign(key, hashes.SHA256())
    )
    _write_private(key_path, _key_pem(key))
    cert_path.write_bytes(_cert_pem(cert))
    return CertificateAuthority(test_id, cert, key, cert_path, key_path)


def load_test_ca(directory: str | Path) -> CertificateAuthority:
    """Load the CA :func:`create_test_ca` wrote in ``directory``."""
    d = Path(directory)
    cert_path, key_path = d / "ca.pem", d / "ca.key"
    for p in (cert_path, key_path):
        if not p.is_file():
            raise UserError(f"{p}: no such file; create the test's CA first (`rths certs`)")
    cert = _read_certificate(cert_path)
    key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey) or key.public_key().public_numbers() != cert.public_key().public_numbers():
        raise UserError(f"{key_path} is not the key of {cert_path}")
    units = cert.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)
    test_id = units[0].value.removeprefix("test ") if units else ""
    return CertificateAuthority(_check_test_id(test_id, "test id in the CA"), cert, key, cert_path, key_path)


def _alt_names(hosts: Iterable[str]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    seen: set[str] = set()
    for host in ("localhost", "127.0.0.1", *hosts):
        host = str(host).strip()
        if not host or host in seen:
            continue
        seen.add(host)
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            if not re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*",
                                host):
                raise UserError(f"host {host!r}: give a DNS name (lab1.example.org) or an IP address (192.0.2.10)") from None
            names.append(x509.DNSName(host.lower()))
    return names


def issue_site_certificate(ca: CertificateAuthority, site: str, hosts: Sequence[str] = (), *,
                           directory: str | Path | None = None, days: float | None = None,
                           overwrite: bool = False) -> SiteFiles:
    """Issue a site's certificate and key, signed by the test's CA.

    Parameters
    ----------
    ca : CertificateAuthority
    site : str
        The site's name: the certificate's common name, which the access control matches.
    hosts : sequence of str
        DNS names and IP addresses the site listens on, besides ``localhost`` and ``127.0.0.1``
        (a connecting site checks the name in its endpoint against them).
    directory : path, optional
        Where to write ``ca.pem``, ``<site>.pem`` and ``<site>.key`` (mode 0600); defaults to
        ``<CA directory>/../<site>``, i.e. ``OUT/<site>/`` beside ``OUT/ca/``.
    days : float, optional
        Validity; at most the CA's (the default).
    overwrite : bool
        Replace existing files.
    """
    _check_name(site, "site name")
    files = SiteFiles.in_dir(directory if directory is not None else ca.cert_path.parent.parent / site, site)
    if not overwrite and (files.certificate.exists() or files.private_key.exists()):
        raise UserError(f"{files.certificate.parent} already holds {site}'s certificate; pass overwrite=True "
                        "(--force) to replace it")
    now = _dt.datetime.now(_dt.UTC)
    end = ca.certificate.not_valid_after_utc
    if days is not None:
        end = min(end, now + _dt.timedelta(days=_check_days(days)))
    if end <= now:
        raise UserError(f"the CA in {ca.cert_path} has expired; create a new one")
    key = ec.generate_private_key(ec.SECP256R1())
    ca_ski = ca.certificate.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    cert = (
        x509.CertificateBuilder()
        .subject_name(_subject(ca.test_id, site))
        .issuer_name(ca.certificate.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(max(now - CLOCK_SKEW, ca.certificate.not_valid_before_utc))
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                     crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
        # every site both listens (server) and connects (client)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                       critical=False)
        .add_extension(x509.SubjectAlternativeName(_alt_names(hosts)), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ca_ski), critical=False)
        .sign(ca.private_key, hashes.SHA256())
    )
    files.certificate.parent.mkdir(parents=True, exist_ok=True)
    _write_private(files.private_key, _key_pem(key))
    files.certificate.write_bytes(_cert_pem(cert))
    files.ca_certificate.write_bytes(_cert_pem(ca.certificate))
    return files


def certs_main(out_dir: str | Path, test_id: str, sites: Sequence[str] = SITES, hosts: Sequence[str] = (), *,
               days: float = DEFAULT_DAYS, force: bool = False) -> list[Path]:
    """``rths certs``: a test's CA (reused if ``OUT/ca`` holds one for this test) and its sites' certificates.

    Writes ``OUT/ca/{ca.pem,ca.key}`` and, per site, ``OUT/<site>/{ca.pem,<site>.pem,<site>.key}``:
    copy ``OUT/<site>/`` to the machine of that site; ``ca.key`` stays with the issuer.

    Parameters
    ----------
    out_dir : path
    test_id : str
    sites : sequence of str
        Site names (default: numerical, experimental, coordinator).
    hosts : sequence of str
        Extra DNS names / IP addresses put in every site's certificate (the labs' hosts).
    days : float
        Validity of a new CA (site certificates end with their CA).
    force : bool
        Replace existing site files (and a CA of another test).

    Returns
    -------
    list of Path
        Every file written.
    """
    _check_test_id(test_id)
    # a lab of a multi-site test, experimental.A, has the certificate experimental-A
    sites = [common_name(s) if isinstance(s, str) and s.startswith("experimental.") else s for s in sites]
    if not sites:
        raise UserError("--sites: name at least one site (e.g. numerical,experimental,coordinator)")
    for site in sites:
        _check_name(site, "site name")
    if len(set(sites)) != len(sites):
        raise UserError(f"--sites {','.join(sites)}: a site is named twice")
    if _CA_DIR in sites:
        raise UserError(f"--sites: {_CA_DIR!r} is the CA's directory, not a site name")
    out = Path(out_dir)
    ca_dir = out / _CA_DIR
    written: list[Path] = []
    if (ca_dir / "ca.pem").exists():
        ca = load_test_ca(ca_dir)
        if ca.test_id != test_id:
            if not force:
                raise UserError(f"{ca_dir} holds the CA of test {ca.test_id!r}, not {test_id!r}; choose another --out "
                                "or pass --force to replace it")
            ca = create_test_ca(ca_dir, test_id, days=days, overwrite=True)
            written += [ca.cert_path, ca.key_path]
    else:
        ca = create_test_ca(ca_dir, test_id, days=days)
        written += [ca.cert_path, ca.key_path]
    for site in sites:
        files = issue_site_certificate(ca, site, hosts, directory=out / site, overwrite=force)
        written += [files.ca_certificate, files.certificate, files.private_key]
    return written


# ----------------------------------------------------------------------------------------
# zenoh configuration fragments
# ----------------------------------------------------------------------------------------

_TLS = "transport/link/tls/"


def tls_config(files: SiteFiles, *, check: bool = True) -> dict[str, Any]:
    """zenoh configuration entries for mutual TLS with this site's certificate and the test's CA.

    The site presents its certificate when it listens and when it connects
    (``listen_*`` / ``connect_*``), requires one from every client (``enable_mtls``), verifies
    the server's name against its endpoint (``verify_name_on_connect``), and trusts the test's CA
    (``root_ca_certificate``; see the module docstring for the public roots a connecting zenoh
    peer adds).  Endpoints are ``tls/HOST:PORT``.

    Parameters
    ----------
    files : SiteFiles
    check : bool
        Run :meth:`SiteFiles.check` first (a clear error instead of a refused link).

    Returns
    -------
    dict
        ``{"transport/link/tls/<key>": value}``; merge with :func:`apply_config`.
    """
    if check:
        files.check()
    return {
        _TLS + "root_ca_certificate": str(files.ca_certificate),
        _TLS + "listen_certificate": str(files.certificate),
        _TLS + "listen_private_key": str(files.private_key),
        _TLS + "connect_certificate": str(files.certificate),
        _TLS + "connect_private_key": str(files.private_key),
        _TLS + "enable_mtls": True,
        _TLS + "verify_name_on_connect": True,
    }


def _rule(rule_id: str, messages: list[str], flow: str, keys: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": keys}


def access_control_config(test_id: str, reads: Mapping[str, Sequence[str]] | None = None) -> dict[str, Any]:
    """zenoh access-control entries for a test: default deny, each site in its own lane.

    For every site ``S`` (a peer whose certificate's common name is ``S``), with ``own`` =
    ``rths/<test>/S/**`` and ``theirs`` = the prefixes of the sites ``S`` reads:

    ========  =====================================================  ==================
    flow      messages                                               keys
    ========  =====================================================  ==================
    ingress   put, delete, liveliness token                          own
    ingress   declare subscriber / liveliness subscriber / query     theirs
    egress    put, delete, liveliness token                          theirs
    egress    declare subscriber / liveliness subscriber / query     own
    ========  =====================================================  ==================

    *ingress* is what the node carrying the rules accepts from ``S``, *egress* what it sends to
    ``S``; everything else (other keys, queries, other peers, plain-TCP peers with no
    certificate) is denied.  zenoh applies a rule when its key expression contains the message's
    key, so the ``/**`` prefixes also cover subscriptions to whole prefixes.  Every site carries
    the same rules: a peer that holds the test's certificate of the *coordinator* still cannot
    put a target on the numerical site's keys, because the experimental site refuses it.

    Parameters
    ----------
    test_id : str
    reads : mapping, optional
        ``{site: [sites whose keys it subscribes to]}``; default :data:`DEFAULT_READS`.

    Returns
    -------
    dict
        ``{"access_control": {...}}``; merge with :func:`apply_config`.
    """
    reads = dict(DEFAULT_READS if reads is None else reads)
    if not reads:
        raise UserError("access control: name at least one site")
    for site, others in reads.items():
        _check_site(site, "site name")
        for other in others:
            if other not in reads:
                raise UserError(f"access control: site {site!r} reads {other!r}, which is not a site of the test "
                                f"({', '.join(reads)})")
    rules, subjects, policies = [], [], []
    for site, others in reads.items():
        own = [key_prefix(test_id, site) + "/**"]
        theirs = [key_prefix(test_id, o) + "/**" for o in others]
        ids = []
        for suffix, messages, flow, keys in (("publish-in", _PUT + _TOKEN, "ingress", own),
                                             ("subscribe-in", _SUBSCRIBE + _WATCH, "ingress", theirs),
                                             ("deliver-out", _PUT + _TOKEN, "egress", theirs),
                                             ("subscribe-out", _SUBSCRIBE + _WATCH, "egress", own)):
            if keys:
                ids.append(f"{site}-{suffix}")
                rules.append(_rule(ids[-1], messages, flow, keys))
        subjects.append({"id": f"{site}-cert", "cert_common_names": [common_name(site)]})
        policies.append({"id": f"{site}-policy", "rules": ids, "subjects": [f"{site}-cert"]})
    return {"access_control": {"enabled": True, "default_permission": "deny", "rules": rules,
                               "subjects": subjects, "policies": policies}}


def security_config(site_dir: str | Path, test_id: str, *, site: str | None = None,
                    reads: Mapping[str, Sequence[str]] | None = None, valid_for: float = 0.0,
                    access: bool = True) -> dict[str, Any]:
    """Everything a site's zenoh session needs: mutual TLS with its files, and the test's access control.

    ``site_dir`` is the directory ``rths certs`` wrote for the site (``OUT/<site>/``); the files
    are checked first (:meth:`SiteFiles.check`).  Pass the result as the ``extra`` configuration
    of :func:`rths.bus.zenoh.open_session` and use ``tls/HOST:PORT`` endpoints.  ``access``
    False leaves the access rules out: a site that reaches the others through a router (a
    client) has one link, to the router, and the router enforces the rules on every site's link.
    """
    files = SiteFiles.load(site_dir, site, valid_for=valid_for)
    return {**tls_config(files, check=False), **(access_control_config(test_id, reads) if access else {})}


def apply_config(config, fragment: Mapping[str, Any]):
    """Merge a fragment (``{json5 path: value}``) into a :class:`zenoh.Config`; return the config."""
    for path, value in fragment.items():
        config.insert_json5(path, json.dumps(value))
    return config


# ----------------------------------------------------------------------------------------
# checks at start
# ----------------------------------------------------------------------------------------


def check_connected(session, expected_peers: int, timeout: float = 5.0) -> list[str]:
    """Wait until ``session`` has at least ``expected_peers`` zenoh peers; return their ids.

    A zenoh peer whose connection is refused (TLS, access) opens a session anyway, with no
    peers, unless ``connect/exit_on_failure`` is set: call this at start so that a refused
    connection is an error, not a silent, empty test.  Sleeps between checks (never spins).

    Raises
    ------
    LinkSilentError
        Naming how many peers were expected and found.
    """
    deadline = time.monotonic() + timeout
    while True:
        peers = [str(z) for z in session.info.peers_zid()]
        if len(peers) >= expected_peers:
            return peers
        if time.monotonic() >= deadline:
            raise LinkSilentError(f"zenoh: {len(peers)} of {expected_peers} peers connected after {timeout:g} s; "
                                  "check the endpoints, that the other sites run, and that every site holds "
                                  "certificates of this test's CA (`rths certs`)")
        time.sleep(0.01)


def _endpoint_address(endpoint: str) -> tuple[str, int]:
    m = re.fullmatch(r"tls/(\[[^\]]+\]|[^:/\[\]]+):(\d+)", endpoint.split("#", 1)[0])
    if not m:
        raise UserError(f"endpoint {endpoint!r}: expected tls/HOST:PORT (e.g. tls/127.0.0.1:7447)")
    return m.group(1).strip("[]"), int(m.group(2))


def probe_tls(endpoint: str, files: SiteFiles, expected_site: str, *, timeout: float = 3.0) -> str:
    """Check before zenoh connects that ``endpoint`` is the expected site of this test.

    A TLS 1.3 handshake with Python's :mod:`ssl`, trusting the test's CA only (not the system's
    roots), checking the endpoint's host name against the server's certificate, presenting this
    site's certificate; then the server's certificate must name ``expected_site``, and the server
    must not reject ours.  The zenoh listener sees a client that leaves before its handshake.

    Returns
    -------
    str
        The server's common name.

    Raises
    ------
    UserError
        The peer's certificate is not from this test's CA, or names another site, or the peer
        rejects this site's certificate.
    LinkSilentError
        Nothing answers at the endpoint.
    """
    host, port = _endpoint_address(endpoint)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_3
    ctx.load_verify_locations(cafile=str(files.ca_certificate))  # the test's CA and nothing else
    ctx.load_cert_chain(str(files.certificate), str(files.private_key))
    try:
        with socket.create_connection((host, port), timeout=timeout) as raw:
            with ctx.wrap_socket(raw, server_hostname=host) as tls:
                cert = tls.getpeercert()
                _expect_no_alert(tls, endpoint)
    except ssl.SSLCertVerificationError as exc:
        raise UserError(f"{endpoint}: the peer's certificate is not one of this test's "
                        f"({exc.verify_message}); it is not a site of this test, or the sites hold "
                        "certificates of different `rths certs` runs") from None
    except ssl.SSLError as exc:
        raise UserError(f"{endpoint}: TLS refused ({exc.reason or exc}); is it a tls/ endpoint of a site of "
                        "this test?") from None
    except (ConnectionRefusedError, TimeoutError, OSError) as exc:
        raise LinkSilentError(f"{endpoint}: no answer ({exc}); is the site running?") from None
    names = [v for rdn in cert.get("subject", ()) for k, v in rdn if k == "commonName"]
    name = names[0] if names else None
    if name != expected_site:
        raise UserError(f"{endpoint}: the peer is site {name!r} of this test, not {expected_site!r}; "
                        "check the endpoint")
    return name


def _expect_no_alert(tls: ssl.SSLSocket, endpoint: str) -> None:
    """In TLS 1.3 a server rejects the client's certificate after the handshake: read its alert.

    A zenoh listener that accepted us waits for the zenoh handshake and sends nothing, so the
    read times out; one that rejected us sends an alert (``SSLError``) or closes.
    """
    tls.settimeout(0.3)
    try:
        data = tls.recv(1)
    except TimeoutError:
        return
    except ssl.SSLError as exc:
        raise UserError(f"{endpoint}: the peer rejected this site's certificate ({exc.reason or exc}); it "
                        "trusts another CA: the sites hold certificates of different `rths certs` runs") from None
    if not data:
        raise UserError(f"{endpoint}: the peer closed the connection after the TLS handshake; it may have "
                        "rejected this site's certificate")
