"""zenoh's log in the site's log, and the security events counted (rths.bus.zenoh_log).

A real site process (mutual TLS, the test's access control, zenoh's log routed by ZenohLog with
the audit filter, a LinkWatch) is probed by real peers from this process: plain TCP, TLS without
a certificate, another CA's certificate, a certificate naming no site, a second holder of the
numerical site's certificate that reaches for keys it may not have.  The site must count and
name each, and count nothing while an authorised peer does its work.
"""

import json
import subprocess
import sys
import time

import pytest
import zenoh

from rths.bus.security import SiteFiles, apply_config, certs_main, tls_config
from rths.bus.zenoh import free_port
from rths.bus.zenoh_log import SecurityLedger, parse_line

TEST = "t1"

_SITE = """
import json, logging, sys
logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s %(levelname)s %(message)s")
from rths.bus.zenoh_log import AUDIT_FILTER, LinkWatch, ZenohLog, ledger
ZenohLog.install(AUDIT_FILTER)
import zenoh
from rths.bus.security import security_config
from rths.bus.zenoh import open_session
certs, endpoint = sys.argv[1:3]
session = open_session([endpoint], [], peers=0, extra=security_config(certs + "/experimental", "t1"))
watch = LinkWatch(session, ["numerical", "experimental", "coordinator"])
trials = session.declare_subscriber("rths/t1/numerical/**", zenoh.handlers.FifoChannel(256))
received = 0
print("ready", flush=True)
for line in sys.stdin:
    while trials.try_recv() is not None:
        received += 1
    print(json.dumps({**ledger().summary(), "received": received}), flush=True)
session.close()
"""


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    good = tmp_path_factory.mktemp("good")
    certs_main(good, TEST, ["numerical", "experimental", "coordinator", "observer"])
    other = tmp_path_factory.mktemp("other")   # another CA: same test id, same site names
    certs_main(other, TEST, ["numerical"])
    return good, other


def _config(endpoint: str, files: SiteFiles | None = None, extra: dict | None = None) -> zenoh.Config:
    """An intruder's own configuration (no access control of its own): peer, scouting off, loopback."""
    config = zenoh.Config()
    apply_config(config, {"mode": "peer", "scouting/multicast/enabled": False, "scouting/gossip/enabled": False,
                          "listen/endpoints": [], "connect/endpoints": [endpoint],
                          "connect/exit_on_failure": True, "connect/timeout_ms": 500})
    if files is not None:
        apply_config(config, tls_config(files))
    return apply_config(config, extra or {})


def _report(site) -> dict:
    site.stdin.write("report\n")
    site.stdin.flush()
    return json.loads(site.stdout.readline())


def test_a_site_logs_and_counts_every_refusal_and_denial(certs):
    good, other = certs
    endpoint = f"tls/127.0.0.1:{free_port()}"
    site = subprocess.Popen([sys.executable, "-c", _SITE, str(good), endpoint], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sessions = []
    try:
        assert site.stdout.readline().strip() == "ready"   # a print of the site passed through descriptor 1
        # an authorised numerical site publishes its trials: nothing to count
        numerical = zenoh.open(_config(endpoint, SiteFiles.load(good / "numerical")))
        sessions.append(numerical)
        publisher = numerical.declare_publisher(f"rths/{TEST}/numerical/trial")
        deadline = time.monotonic() + 5
        while not publisher.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        for i in range(50):
            publisher.put(b"trial %d" % i)
        time.sleep(0.3)
        clean = _report(site)
        assert clean["received"] == 50
        assert (clean["refused"], clean["denied"], clean["duplicates"]) == (0, 0, 0), clean
        # outsiders: refused at the handshake
        plain = _config(endpoint.replace("tls/", "tcp/"))
        no_cert = _config(endpoint, extra={"transport/link/tls/root_ca_certificate": str(good / "numerical" / "ca.pem")})
        for config in (plain, no_cert, _config(endpoint, SiteFiles.load(other / "numerical"))):
            with pytest.raises(zenoh.ZError):
                zenoh.open(config)
        # a certificate of this test's CA that names no site: connected, but nothing allowed
        sessions.append(zenoh.open(_config(endpoint, SiteFiles.load(good / "observer"))))
        # a second holder of the numerical certificate reaches for every key and the coordinator's token
        copy = zenoh.open(_config(endpoint, SiteFiles.load(good / "numerical")))
        sessions.append(copy)
        copy.declare_subscriber(f"rths/{TEST}/**", lambda sample: None)
        copy.liveliness().declare_token(f"rths/{TEST}/coordinator/alive")
        time.sleep(0.5)
        report = _report(site)
    finally:
        for s in sessions:
            s.close()
        site.stdin.close()
        site.wait(10)
    log = site.stderr.read()
    details = [ex["detail"] for ex in report["examples"]]
    assert report["refused"] == 4, details
    for why in ("not TLS", "without a certificate", "another CA", "certificate 'observer'"):
        assert any(why in d for d in details), (why, details)
        assert why in log
    assert report["duplicates"] == 1
    assert any("second peer" in d and "numerical site's certificate" in d for d in details)
    assert report["denied"] == 2, details
    assert "numerical: Declare Subscriber on rths/t1/**" in details
    assert "numerical: Liveliness Token on rths/t1/coordinator/alive" in details
    assert "security: denied numerical: Declare Subscriber on rths/t1/**" in log
    assert report["received"] == 50   # and not one message from the others


def test_zenoh_lines_are_parsed_and_other_lines_are_not():
    line = parse_line(b"\x1b[2m2026-12-25T02:22:21.327642Z\x1b[0m \x1b[33m WARN\x1b[0m acc-0 ThreadId(06) "
                      b"\x1b[2mzenoh_link_tls::unicast\x1b[0m\x1b[2m:\x1b[0m peer sent no certificates. Hint: "
                      b"increase the system open file limit.\n")
    assert (line.level, line.thread, line.target) == ("WARN", "06", "zenoh_link_tls::unicast")
    assert line.message.startswith("peer sent no certificates")
    spans = parse_line("2026-12-25T02:22:19.033394Z DEBUG ThreadId(01) sess{zid=93088a1d}:make_resource{suffix="
                       '"rths/t1/numerical"}: zenoh::net::routing::dispatcher::resource: Register resource rths/t1')
    assert spans.target == "zenoh::net::routing::dispatcher::resource"
    assert spans.message == "Register resource rths/t1"
    assert parse_line(b"rths site experimental: test t1, listening on tls/127.0.0.1:7447\n") is None


def test_the_ledger_counts_every_event_and_keeps_distinct_examples():
    ledger = SecurityLedger(max_examples=2, max_distinct=3)
    assert ledger.record("refused", "a")           # logged the first time
    assert not ledger.record("refused", "a")       # then only counted
    assert ledger.record("denied", "b")
    assert ledger.record("duplicate", "c")         # logged, though the examples are full
    assert not ledger.record("denied", "d")        # a fourth distinct event: counted only
    s = ledger.summary()
    assert (s["refused"], s["denied"], s["duplicates"]) == (2, 2, 1)
    assert [(e["detail"], e["count"]) for e in s["examples"]] == [("a", 2), ("b", 1)]
    with pytest.raises(ValueError, match="refused, denied or duplicate"):
        ledger.record("odd", "x")
