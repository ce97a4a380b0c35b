"""A test's certificates (rths certs): files, X.509 contents checked by OpenSSL through Python's ssl
module in a real loopback TLS 1.3 handshake, and the mistakes reported before zenoh starts."""

import argparse
import datetime as dt
import ipaddress
import os
import socket
import ssl
import stat
import threading

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from rths.bus.security import (
    SITES,
    SiteFiles,
    access_control_config,
    certs_main,
    create_test_ca,
    key_prefix,
    load_test_ca,
    tls_config,
)
from rths.errors import UserError


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    certs_main(d, "bench-1", SITES, ["lab1.example.org", "192.0.2.10"], days=7)
    return d


def _cert(path):
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_files_and_modes(out):
    assert sorted(p.name for p in (out / "ca").iterdir()) == ["ca.key", "ca.pem"]
    for site in SITES:
        assert sorted(p.name for p in (out / site).iterdir()) == sorted(["ca.pem", f"{site}.pem", f"{site}.key"])
        assert stat.S_IMODE((out / site / f"{site}.key").stat().st_mode) == 0o600
        assert (out / site / "ca.pem").read_bytes() == (out / "ca" / "ca.pem").read_bytes()
    assert stat.S_IMODE((out / "ca" / "ca.key").stat().st_mode) == 0o600


def test_certificate_contents(out):
    ca = _cert(out / "ca" / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    now = dt.datetime.now(dt.UTC)
    assert ca.not_valid_before_utc <= now <= ca.not_valid_after_utc
    assert abs((ca.not_valid_after_utc - now) - dt.timedelta(days=7)) < dt.timedelta(minutes=5)
    for site in SITES:
        cert = _cert(out / site / f"{site}.pem")
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == site
        cert.verify_directly_issued_by(ca)
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(eku)
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "lab1.example.org"}
        assert set(san.get_values_for_type(x509.IPAddress)) == {ipaddress.ip_address("127.0.0.1"),
                                                               ipaddress.ip_address("192.0.2.10")}
        assert cert.not_valid_after_utc <= ca.not_valid_after_utc


def _handshake(server_files: SiteFiles, client_files: SiteFiles, host: str = "127.0.0.1"):
    """A TLS 1.3 handshake on loopback with mutual authentication, verified by OpenSSL."""
    server_ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    server_ctx.minimum_version = ssl.TLSVersion.TLSv1_3
    server_ctx.load_cert_chain(server_files.certificate, server_files.private_key)
    server_ctx.load_verify_locations(server_files.ca_certificate)
    server_ctx.verify_mode = ssl.CERT_REQUIRED
    client_ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    client_ctx.load_verify_locations(client_files.ca_certificate)
    client_ctx.load_cert_chain(client_files.certificate, client_files.private_key)
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    seen = {}

    def serve():
        conn, _ = listener.accept()
        try:
            with server_ctx.wrap_socket(conn, server_side=True) as tls:
                seen["client"] = tls.getpeercert()
                tls.sendall(b"ok")
        except (ssl.SSLError, OSError) as exc:
            seen["error"] = exc

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=5) as raw:
            with client_ctx.wrap_socket(raw, server_hostname=host) as tls:
                assert tls.recv(2) == b"ok"
                server = tls.getpeercert()
    finally:
        thread.join(5)
        listener.close()
    return server, seen.get("client")


def _cn(peercert):
    return next(v for rdn in peercert["subject"] for k, v in rdn if k == "commonName")


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
def test_openssl_accepts_the_pair_both_ways(out, host):
    exp = SiteFiles.load(out / "experimental")
    num = SiteFiles.load(out / "numerical")
    server, client = _handshake(exp, num, host)
    assert _cn(server) == "experimental" and _cn(client) == "numerical"


def test_openssl_refuses_a_host_name_not_in_the_certificate(out):
    with pytest.raises(ssl.SSLCertVerificationError, match="mismatch|match"):
        _handshake(SiteFiles.load(out / "experimental"), SiteFiles.load(out / "numerical"), "lab2.example.org")


def test_openssl_refuses_a_site_of_another_ca(out, tmp_path):
    certs_main(tmp_path, "bench-1", ["numerical"])  # same test id and site name, another CA
    with pytest.raises(ssl.SSLCertVerificationError):
        _handshake(SiteFiles.load(out / "experimental"), SiteFiles.load(tmp_path / "numerical"))


def test_a_second_run_reuses_the_ca(out):
    before = (out / "ca" / "ca.pem").read_bytes()
    written = certs_main(out, "bench-1", ["recorder"])
    assert (out / "ca" / "ca.pem").read_bytes() == before
    assert {p.name for p in written} == {"ca.pem", "recorder.pem", "recorder.key"}
    _cert(out / "recorder" / "recorder.pem").verify_directly_issued_by(_cert(out / "ca" / "ca.pem"))
    assert load_test_ca(out / "ca").test_id == "bench-1"


def test_refuses_to_overwrite_or_mix_tests(out):
    with pytest.raises(UserError, match="already holds numerical's certificate"):
        certs_main(out, "bench-1", ["numerical"])
    with pytest.raises(UserError, match="CA of test 'bench-1', not 'other'"):
        certs_main(out, "other", ["numerical"])
    with pytest.raises(UserError, match="already holds a CA"):
        create_test_ca(out / "ca", "bench-1")


@pytest.mark.parametrize("kwargs, field", [
    ({"test_id": "a b"}, "test id"), ({"test_id": "a/b"}, "test id"), ({"test_id": ""}, "test id"),
    ({"sites": ["lab.one"]}, "site name"), ({"sites": ["x*"]}, "site name"), ({"sites": []}, "--sites"),
    ({"sites": ["a", "a"]}, "named twice"), ({"sites": ["ca"]}, "CA's directory"),
    ({"hosts": ["bad host"]}, "host"), ({"days": 0}, "days")])
def test_bad_input_names_the_field(tmp_path, kwargs, field):
    args = {"test_id": "t", "sites": ["numerical"], "hosts": [], **kwargs}
    with pytest.raises(UserError, match=field):
        certs_main(tmp_path, args.pop("test_id"), args.pop("sites"), args.pop("hosts"), **args)


def test_site_files_check_reports_mistakes(out, tmp_path):
    good = SiteFiles.in_dir(out / "numerical")
    assert good.site == "numerical"
    with pytest.raises(UserError, match="no such file"):
        SiteFiles.load(tmp_path / "numerical")
    with pytest.raises(UserError, match="names site 'numerical', not 'experimental'"):
        SiteFiles(site="experimental", ca_certificate=good.ca_certificate, certificate=good.certificate,
                  private_key=good.private_key).check()
    with pytest.raises(UserError, match="is not the key of"):
        SiteFiles("numerical", good.ca_certificate, good.certificate, out / "coordinator" / "coordinator.key").check()
    with pytest.raises(UserError, match="expires"):
        good.check(valid_for=30 * 86400)  # the certificates were issued for 7 days
    certs_main(tmp_path / "other", "bench-1", ["numerical"])
    with pytest.raises(UserError, match="not issued by the CA"):
        SiteFiles("numerical", good.ca_certificate, tmp_path / "other" / "numerical" / "numerical.pem",
                  tmp_path / "other" / "numerical" / "numerical.key").check()
    os.chmod(tmp_path / "other" / "numerical" / "numerical.key", 0o644)
    with pytest.raises(UserError, match="chmod 600"):
        SiteFiles.load(tmp_path / "other" / "numerical")


def test_tls_config_names_the_files_and_is_accepted_by_zenoh(out):
    import zenoh

    from rths.bus.security import apply_config

    files = SiteFiles.load(out / "experimental")
    frag = tls_config(files)
    assert frag["transport/link/tls/enable_mtls"] is True
    assert frag["transport/link/tls/root_ca_certificate"] == str(files.ca_certificate)
    assert frag["transport/link/tls/connect_private_key"] == str(files.private_key)
    config = apply_config(zenoh.Config(), {**frag, **access_control_config("bench-1")})
    assert '"enable_mtls":true' in config.get_json("transport/link/tls").replace(" ", "")
    assert config.get_json("access_control/default_permission") == '"deny"'


def test_access_control_lanes():
    acl = access_control_config("t7")["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["experimental-publish-in"]["key_exprs"] == ["rths/t7/experimental/**"]
    assert rules["experimental-publish-in"]["flows"] == ["ingress"]
    assert set(rules["numerical-subscribe-in"]["key_exprs"]) == {"rths/t7/experimental/**", "rths/t7/coordinator/**"}
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["coordinator-cert"]["cert_common_names"] == ["coordinator"]
    for policy in acl["policies"]:
        assert all(rule in rules for rule in policy["rules"])
    assert key_prefix("t7", "numerical") == "rths/t7/numerical"
    with pytest.raises(UserError, match="'recorder', which is not a site"):
        access_control_config("t7", {"numerical": ["recorder"]})


def test_rths_certs_command(tmp_path, capsys):
    from rths.cli import certs as cmd_certs

    parser = argparse.ArgumentParser(prog="rths")
    cmd_certs.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["certs", "--test", "lab-pair", "--sites", "numerical,experimental",
                              "--host", "10.0.0.5", "--out", str(tmp_path)])
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert str(tmp_path / "experimental" / "experimental.key") in printed
    SiteFiles.load(tmp_path / "experimental")
    san = _cert(tmp_path / "numerical" / "numerical.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName)
    assert ipaddress.ip_address("10.0.0.5") in san.value.get_values_for_type(x509.IPAddress)


def _certs_command(*argv):
    from rths.cli import certs as cmd_certs

    parser = argparse.ArgumentParser(prog="rths")
    cmd_certs.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["certs", *argv])
    return args.func(args)


def test_rths_certs_check(out, capsys):
    assert _certs_command("--check", str(out / "numerical"), "--valid-for", "24") == 0
    printed = capsys.readouterr().out
    assert "valid for at least the next 24 h" in printed
    # each certificate's own expiry, read back from the files (issued for 7 days)
    for name, path in (("numerical", out / "numerical" / "numerical.pem"), ("rths test CA bench-1", out / "ca" / "ca.pem")):
        until = _cert(path).not_valid_after_utc
        assert f"{name!r} expires {until:%Y-%m-%d %H:%M} UTC, in 6 d 23 h" in printed
    with pytest.raises(UserError, match="--valid-for -1: .* 0 or more"):
        _certs_command("--check", str(out / "numerical"), "--valid-for", "-1")
    with pytest.raises(UserError, match="expires"):
        _certs_command("--check", str(out / "numerical"), "--valid-for", str(30 * 24))
    with pytest.raises(UserError, match="--test is required"):
        _certs_command("--out", str(out))
    with pytest.raises(UserError, match="--expect"):
        _certs_command("--check", str(out / "numerical"), "--probe", "tls/127.0.0.1:1")
