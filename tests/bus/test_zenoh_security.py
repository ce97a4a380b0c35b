"""zenoh mutual TLS and access control between real peers on 127.0.0.1 (eclipse-zenoh).

The experimental site listens on ``tls/127.0.0.1:PORT`` with the test's certificates and access
control; other peers connect to it.  Peers that play an intruder open zenoh *without* rths's
access control (an intruder runs its own configuration): the experimental site alone must keep
them out.
"""

import socket
import time

import pytest
import zenoh

from rths.bus.security import SiteFiles, access_control_config, apply_config, certs_main, check_connected, probe_tls, tls_config
from rths.errors import LinkSilentError, UserError

TEST = "t1"
TRIAL = f"rths/{TEST}/numerical/trial"
DAQ = f"rths/{TEST}/experimental/daq"


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    good = tmp_path_factory.mktemp("good")
    certs_main(good, TEST, ["numerical", "experimental", "coordinator", "observer"])
    other = tmp_path_factory.mktemp("other")  # another CA: same test id and site names
    certs_main(other, TEST, ["numerical", "experimental"])
    return good, other


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _config(listen=None, connect=(), *, files: SiteFiles | None = None, acl: bool = True,
            exit_on_failure: bool = True, extra: dict | None = None) -> zenoh.Config:
    """Peer mode, scouting off, explicit loopback endpoints (the project's network rule)."""
    config = zenoh.Config()
    apply_config(config, {"mode": "peer", "scouting/multicast/enabled": False, "scouting/gossip/enabled": False,
                          "listen/endpoints": [listen] if listen else [], "connect/endpoints": list(connect)})
    if connect and exit_on_failure:
        apply_config(config, {"connect/exit_on_failure": True, "connect/timeout_ms": 500})
    if files is not None:
        apply_config(config, tls_config(files))
    if acl:
        apply_config(config, access_control_config(TEST))
    if extra:
        apply_config(config, extra)
    return config


def _received(sub, timeout=0.3, expect=None) -> list[bytes]:
    """Poll the FIFO handler (sleeping between polls) for ``timeout`` seconds or ``expect`` samples.

    Loopback delivers in well under 10 ms (p99 about 2 ms here): 0.3 s of silence is a drop."""
    out = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and (expect is None or len(out) < expect):
        sample = sub.try_recv()
        if sample is None:
            time.sleep(0.005)
            continue
        out.append(bytes(sample.payload.to_bytes()))
    return out


class _Experimental:
    """The experimental site: mTLS listener with access control, subscribed to the trial key."""

    def __init__(self, files, acl=True):
        self.endpoint = f"tls/127.0.0.1:{_free_port()}"
        self.session = zenoh.open(_config(self.endpoint, files=files, acl=acl))
        self.trials = self.session.declare_subscriber(f"rths/{TEST}/numerical/**", zenoh.handlers.FifoChannel(64))

    def close(self):
        self.session.close()


@pytest.fixture
def experimental(certs):
    site = _Experimental(SiteFiles.load(certs[0] / "experimental"))
    yield site
    site.close()


def _peer(certs, site, endpoint, acl=True, **kw):
    return zenoh.open(_config(connect=[endpoint], files=SiteFiles.load(certs / site), acl=acl, **kw))


def test_authorised_numerical_site_reaches_the_experimental_site_and_back(certs, experimental):
    num = _peer(certs[0], "numerical", experimental.endpoint)
    try:
        assert len(check_connected(num, 1, timeout=2)) == 1
        daq = num.declare_subscriber(f"rths/{TEST}/experimental/**", zenoh.handlers.FifoChannel(64))
        token = num.liveliness().declare_token(f"rths/{TEST}/numerical/alive")
        alive = experimental.session.liveliness().declare_subscriber(
            f"rths/{TEST}/numerical/**", zenoh.handlers.FifoChannel(8), history=True)
        time.sleep(0.2)  # the subscriptions propagate
        num.put(TRIAL, b"target 1")
        assert _received(experimental.trials, 2.0, expect=1) == [b"target 1"]
        experimental.session.put(DAQ, b"measured 1")
        assert _received(daq, 2.0, expect=1) == [b"measured 1"]
        tokens = []
        deadline = time.monotonic() + 1.0
        while not tokens and time.monotonic() < deadline:
            sample = alive.try_recv()
            tokens += [str(sample.key_expr)] if sample is not None else []
            time.sleep(0.005)
        assert tokens == [f"rths/{TEST}/numerical/alive"]
        token.undeclare()
    finally:
        num.close()


def test_plain_tcp_peer_cannot_connect(certs, experimental):
    plain = _config(connect=[experimental.endpoint.replace("tls/", "tcp/")], acl=False)
    with pytest.raises(zenoh.ZError):
        zenoh.open(plain)


def test_tls_peer_without_client_certificate_is_refused(certs, experimental):
    # it trusts the test's CA (so it would accept the server) but presents no certificate
    no_cert = _config(connect=[experimental.endpoint], acl=False,
                      extra={"transport/link/tls/root_ca_certificate": str(certs[0] / "numerical" / "ca.pem")})
    with pytest.raises(zenoh.ZError):
        zenoh.open(no_cert)


def test_peer_with_a_certificate_of_another_ca_is_refused(certs, experimental):
    with pytest.raises(zenoh.ZError):
        _peer(certs[1], "numerical", experimental.endpoint, acl=False)


def test_connecting_site_refuses_a_listener_of_another_ca(certs):
    impostor = _Experimental(SiteFiles.load(certs[1] / "experimental"), acl=False)
    try:
        with pytest.raises(zenoh.ZError):
            _peer(certs[0], "numerical", impostor.endpoint)
        assert _received(impostor.trials, 0.1) == []
    finally:
        impostor.close()


def _matches(publisher, timeout=1.0) -> bool:
    """Whether the publisher learns of a matching subscriber (the site announced its subscription)."""
    deadline = time.monotonic() + timeout
    while not publisher.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.01)
    return publisher.matching_status.matching


def _announcing_to_everyone():
    """The test's rules plus one that announces every subscription to any peer: only the ingress
    rules then stand between an intruder's put and the site."""
    acl = access_control_config(TEST)
    rules = acl["access_control"]
    rules["rules"].append({"id": "announce", "messages": ["declare_subscriber"], "flows": ["egress"],
                           "permission": "allow", "key_exprs": [f"rths/{TEST}/**"]})
    rules["subjects"].append({"id": "anyone"})  # no property: every peer
    rules["policies"].append({"id": "announce-policy", "rules": ["announce"], "subjects": ["anyone"]})
    return acl


@pytest.mark.parametrize("site", ["coordinator", "observer"])
def test_valid_certificate_with_the_wrong_name_cannot_publish_a_target(certs, experimental, site):
    """The test's CA signed it, but its common name gives no right to the numerical site's keys.
    Egress: the site does not even tell it that anyone subscribes to the targets."""
    intruder = _peer(certs[0], site, experimental.endpoint, acl=False)
    try:
        check_connected(intruder, 1, timeout=2)
        publisher = intruder.declare_publisher(TRIAL)
        assert not _matches(publisher, 0.5)
        publisher.put(b"rogue target")
        intruder.put(f"rths/{TEST}/experimental/daq", b"rogue daq")
        assert _received(experimental.trials) == []
    finally:
        intruder.close()


def test_the_ingress_rules_alone_drop_an_intruders_target(certs):
    """Ingress: the site announces its subscription to the intruder, which does send the target
    (its publisher matches); the site's ingress rules drop it, while the coordinator's own
    status, sent after it on the same link, arrives."""
    files = SiteFiles.load(certs[0] / "experimental")
    endpoint = f"tls/127.0.0.1:{_free_port()}"
    site = zenoh.open(_config(endpoint, files=files, acl=False, extra=_announcing_to_everyone()))
    trials = site.declare_subscriber(f"rths/{TEST}/numerical/**", zenoh.handlers.FifoChannel(64))
    status = site.declare_subscriber(f"rths/{TEST}/coordinator/**", zenoh.handlers.FifoChannel(64))
    intruder = _peer(certs[0], "coordinator", endpoint, acl=False)
    try:
        publisher = intruder.declare_publisher(TRIAL)
        assert _matches(publisher, 2.0)
        publisher.put(b"rogue target")
        intruder.put(f"rths/{TEST}/coordinator/status", b"coordinator status")
        assert _received(status, 2.0, expect=1) == [b"coordinator status"]
        assert _received(trials) == []
    finally:
        intruder.close()
        site.close()


def test_without_access_control_the_same_intruder_would_reach_the_site(certs):
    """The control experiment: the tests above fail if the experimental site carries no rules."""
    open_site = _Experimental(SiteFiles.load(certs[0] / "experimental"), acl=False)
    intruder = _peer(certs[0], "observer", open_site.endpoint, acl=False)
    try:
        publisher = intruder.declare_publisher(TRIAL)
        assert _matches(publisher, 2.0)
        publisher.put(b"rogue target")
        assert _received(open_site.trials, 2.0, expect=1) == [b"rogue target"]
    finally:
        intruder.close()
        open_site.close()


def test_a_site_sends_nothing_to_a_listener_of_unknown_name(certs):
    """Egress: the numerical site connects to a listener it cannot authorise (here a test-CA
    certificate named 'observer'; in the field, a server with a publicly trusted certificate,
    which a connecting zenoh peer accepts): its access control delivers no target there."""
    impostor = _Experimental(SiteFiles.load(certs[0] / "observer"), acl=False)
    num = _peer(certs[0], "numerical", impostor.endpoint)
    try:
        check_connected(num, 1, timeout=2)
        publisher = num.declare_publisher(TRIAL)
        assert not _matches(publisher, 0.5)  # the impostor's subscription is not accepted
        publisher.put(b"target")
        assert _received(impostor.trials) == []
    finally:
        num.close()
        impostor.close()


def test_a_refused_connection_is_an_error_at_start_not_an_empty_session(certs, experimental):
    quiet = _config(connect=[experimental.endpoint], files=SiteFiles.load(certs[1] / "numerical"), acl=False,
                    exit_on_failure=False)
    session = zenoh.open(quiet)  # zenoh's default: opens quietly, with no peer
    try:
        assert list(session.info.peers_zid()) == []
        with pytest.raises(LinkSilentError, match="0 of 1 peers"):
            check_connected(session, 1, timeout=0.3)
    finally:
        session.close()
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        _peer(certs[1], "numerical", experimental.endpoint, acl=False)  # exit_on_failure, timeout 500 ms
    assert time.monotonic() - t0 < 5


def test_probe_tls_identifies_the_site(certs, experimental):
    ours = SiteFiles.load(certs[0] / "numerical")
    assert probe_tls(experimental.endpoint, ours, "experimental") == "experimental"
    with pytest.raises(UserError, match="is site 'experimental' of this test, not 'coordinator'"):
        probe_tls(experimental.endpoint, ours, "coordinator")
    # our CA, but a certificate the experimental site does not trust
    other = certs[1] / "numerical"
    mixed = SiteFiles("numerical", ours.ca_certificate, other / "numerical.pem", other / "numerical.key")
    with pytest.raises(UserError, match="rejected this site's certificate"):
        probe_tls(experimental.endpoint, mixed, "experimental")
    with pytest.raises(LinkSilentError, match="no answer"):
        probe_tls(f"tls/127.0.0.1:{_free_port()}", ours, "experimental")
    with pytest.raises(UserError, match="expected tls/HOST:PORT"):
        probe_tls("tcp/127.0.0.1:7447", ours, "experimental")


def test_probe_tls_refuses_a_listener_of_another_ca(certs):
    impostor = _Experimental(SiteFiles.load(certs[1] / "experimental"), acl=False)
    try:
        with pytest.raises(UserError, match="not one of this test's"):
            probe_tls(impostor.endpoint, SiteFiles.load(certs[0] / "numerical"), "experimental")
    finally:
        impostor.close()


def test_the_session_factory_with_security_config(certs):
    """rths.bus.zenoh.open_session with security_config as its extra configuration: the sites'
    own Inbox and LivelinessWatch work through the access control; a refused peer is an error."""
    from rths.bus.security import security_config
    from rths.bus.zenoh import Inbox, LivelinessWatch, key, open_session

    endpoint = f"tls/127.0.0.1:{_free_port()}"
    exp = open_session([endpoint], [], peers=0, extra=security_config(certs[0] / "experimental", TEST))
    try:
        trials = Inbox(exp, key(TEST, "numerical", "trial"), poll=True)
        watch = LivelinessWatch(exp, TEST, poll=True)
        num = open_session([], [endpoint], timeout=3.0, extra=security_config(certs[0] / "numerical", TEST))
        try:
            token = num.liveliness().declare_token(key(TEST, "numerical", "alive"))
            assert watch.wait_for(["numerical"], timeout=2.0)
            publisher = num.declare_publisher(key(TEST, "numerical", "trial"))
            assert _matches(publisher, 2.0)
            publisher.put(b"target")
            assert trials.get(2.0) == b"target"
            token.undeclare()
        finally:
            num.close()
        with pytest.raises(LinkSilentError):
            open_session([], [endpoint], timeout=0.5, extra=security_config(certs[1] / "numerical", TEST))
    finally:
        exp.close()


def test_rths_certs_probe_command(certs, experimental, capsys):
    import argparse

    from rths.cli import certs as cmd_certs

    parser = argparse.ArgumentParser(prog="rths")
    cmd_certs.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["certs", "--check", str(certs[0] / "numerical"), "--probe", experimental.endpoint,
                              "--expect", "experimental"])
    assert args.func(args) == 0
    assert "site 'experimental' of this test answered" in capsys.readouterr().out
