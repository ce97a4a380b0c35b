"""The sites over mutual TLS with the test's access control ([security] certs): a whole run
between authorised sites completes; a real experimental site refuses a peer without credentials
and a peer of another CA at the handshake (an error at start, never an empty session)."""

import json
import os
import subprocess
import sys

import pytest

from rths.bus.security import certs_main, security_config
from rths.bus.zenoh import free_port, open_session
from rths.cli import main
from rths.config.definition import load_test
from rths.errors import LinkSilentError, UserError

SECURE = """
[test]
name = "{name}"
mode = "lockstep"
rate_hz = 1024
duration_s = 2

[controller]
name = "pi-lead"

[experimental]
setup = "emulated"

[security]
certs = "certs"
"""


def _secure_test(tmp_path, name="secure"):
    certs_main(tmp_path / "certs", name)
    path = tmp_path / f"{name}.toml"
    path.write_text(SECURE.format(name=name))
    return path


@pytest.mark.slow
def test_a_run_between_authorised_sites_completes_over_tls(tmp_path):
    path = _secure_test(tmp_path)
    out = tmp_path / "summary.json"
    code = main(["run", str(path), "--runs-dir", str(tmp_path / "runs"), "--json", str(out), "--quiet"])
    s = json.loads(out.read_text())
    assert code == 0 and s["state"] == "completed", s["reason"]
    assert s["loop"]["steps"] > 2000                           # every trial reached the lab, every daq came back
    sec = s["security"]                                        # nobody else knocked: nothing refused or flagged
    assert (sec["refused"], sec["duplicates"], sec["denied"], sec["audit"]) == (0, 0, None, False), sec
    assert sorted(sec["sites"]) == ["experimental", "numerical"]
    resolved = (tmp_path / "runs").glob("*/test.toml").__next__().read_text()
    assert "tls/127.0.0.1" in resolved and "tcp/127.0.0.1" not in resolved


def test_plain_endpoints_with_certificates_are_refused_before_start(tmp_path):
    from rths.sites.distributed.secure import site_session

    defn = load_test(_secure_test(tmp_path))
    with pytest.raises(UserError, match="use tls/HOST:PORT"):
        site_session(defn, "numerical", ["tcp/127.0.0.1:0"], [])
    defn.security.certs = str(tmp_path / "nowhere")
    with pytest.raises(UserError, match="security.certs: no directory"):
        site_session(defn, "numerical", ["tls/127.0.0.1:0"], [])


@pytest.mark.slow
def test_the_experimental_site_refuses_peers_without_the_tests_credentials(tmp_path):
    path = _secure_test(tmp_path)
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    proc = subprocess.Popen([sys.executable, "-m", "rths", "site", "experimental", "--test", str(path),
                             "--listen", ep], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        # the test's own coordinator credentials connect (waiting for the site to listen: under
        # load it takes seconds to start, and a probe before that would find no listener)
        mine = security_config(tmp_path / "certs" / "coordinator", "secure")
        session = open_session([], [ep], timeout=30.0, extra=mine)
        session.close()
        assert proc.poll() is None, proc.stderr.read()
        # another test's CA, with a certificate of the right site name: refused at the handshake
        certs_main(tmp_path / "other", "secure-other")
        other = security_config(tmp_path / "other" / "coordinator", "secure")
        with pytest.raises(LinkSilentError):
            open_session([], [ep], timeout=2.0, extra=other)
        # no credentials at all: plain TCP to the TLS port is refused
        with pytest.raises(LinkSilentError):
            open_session([], [f"tcp/127.0.0.1:{port}"], timeout=2.0)
        # and still do, after the intruders
        session = open_session([], [ep], timeout=10.0, extra=mine)
        session.close()
    finally:
        proc.terminate()
        proc.wait(10)
    # the site's log names each refusal (zenoh's own log, routed into the site's)
    log = proc.stderr.read()
    assert "security: refused a certificate of another CA" in log, log
    assert "security: refused not TLS (a plain TCP client on the TLS port?)" in log, log
