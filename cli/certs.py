"""``rths certs``: a test's CA and its sites' certificates (zenoh mutual TLS); ``--check`` a site's files
and, with ``--probe``, the peer at an endpoint."""

from __future__ import annotations

from pathlib import Path

from rths.errors import UserError


def register(sub) -> None:
    p = sub.add_parser(
        "certs", help="create a test's CA and per-site certificates for zenoh mutual TLS, or check them",
        description="Create the certificate authority of one distributed test and a certificate for each of "
                    "its sites (common name = site name; localhost, 127.0.0.1 and every --host in the "
                    "subject alternative names).  Writes OUT/ca/{ca.pem,ca.key} and "
                    "OUT/<site>/{ca.pem,<site>.pem,<site>.key}; copy OUT/<site>/ to that site's machine and "
                    "keep OUT/ca/ca.key with the issuer.  An existing CA of the same test in OUT/ca is reused.  "
                    "With --check DIR: check one site's files and, with --probe, that the peer at an "
                    "endpoint is the --expect site of the same test.")
    p.add_argument("--test", metavar="ID", help="test id: letters, digits, '-', '_', '.' (names the keys rths/ID/...)")
    p.add_argument("--sites", default="numerical,experimental,coordinator", metavar="A,B,...",
                   help="comma-separated site names (default: %(default)s)")
    p.add_argument("--host", action="append", default=[], metavar="NAME_OR_IP",
                   help="a DNS name or IP address the sites listen on, besides localhost and 127.0.0.1 (repeatable)")
    p.add_argument("--out", type=Path, metavar="DIR", help="output directory")
    p.add_argument("--days", type=float, default=30.0, help="validity of a new CA in days (default: %(default)g)")
    p.add_argument("--force", action="store_true", help="replace existing site certificates (and a CA of another test)")
    p.add_argument("--check", type=Path, metavar="SITE_DIR", help="check a site's files (OUT/<site>/) instead")
    p.add_argument("--valid-for", type=float, default=1.0, metavar="HOURS",
                   help="with --check: the certificates must stay valid this long (default: %(default)g h)")
    p.add_argument("--probe", metavar="tls/HOST:PORT", help="with --check: TLS handshake with the site listening there")
    p.add_argument("--expect", metavar="SITE", help="with --probe: the site that must answer (e.g. experimental)")
    p.set_defaults(func=run)


def _remaining(until) -> str:
    """``29 d 23 h`` / ``5 h 12 min`` / ``expired``: how long a certificate has left."""
    import datetime as dt

    left = (until - dt.datetime.now(dt.UTC)).total_seconds()
    if left <= 0:
        return "expired"
    days, rest = divmod(int(left), 86400)
    hours, rest = divmod(rest, 3600)
    return f"{days} d {hours} h" if days else f"{hours} h {rest // 60} min"


def run(args) -> int:
    from rths.bus.security import SiteFiles, certs_main, probe_tls

    if args.check is not None:
        if not args.valid_for >= 0:
            raise UserError(f"--valid-for {args.valid_for:g}: hours the certificates must stay valid, 0 or more")
        files = SiteFiles.load(args.check, valid_for=args.valid_for * 3600.0)
        print(f"{files.site}: {files.certificate} (issued by {files.ca_certificate}) is valid for at least the "
              f"next {args.valid_for:g} h (--valid-for)")
        for path, name, until in files.expiries():
            print(f"  {path.name}: {name!r} expires {until:%Y-%m-%d %H:%M} UTC, in {_remaining(until)}")
        if args.probe:
            if not args.expect:
                raise UserError("--probe needs --expect SITE: the site that must answer at that endpoint")
            name = probe_tls(args.probe, files, args.expect)
            print(f"{args.probe}: site {name!r} of this test answered and accepted {files.site}'s certificate")
        return 0
    for flag, value in (("--test", args.test), ("--out", args.out)):
        if value is None:
            raise UserError(f"{flag} is required to create certificates (or use --check SITE_DIR)")
    from rths.cli.common import check_folder

    check_folder(args.out, "--out")
    sites = [s.strip() for s in args.sites.split(",") if s.strip()]
    written = certs_main(args.out, args.test, sites, args.host, days=args.days, force=args.force)
    for path in written:
        print(path)
    for site in sites:
        print(f"copy {args.out / site}/ to the {site} site (keep {args.out / 'ca' / 'ca.key'} with the issuer)")
    return 0
