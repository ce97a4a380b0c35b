"""The emulated WAN: the link model's draws, then real sockets and real zenoh peers through the
relays, with one-way delays measured by timestamps at both ends against the requested
distribution (mean and p99 within 10 %)."""

import json
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from scipy import stats

from rths.bus.link_model import LinkChannel, WanProfile, WanSpike
from rths.errors import UserError
from rths.sites.distributed.wan import TcpRelay, UdpRelay

MSG = struct.Struct("<qq")  # sequence number, send time (ns, CLOCK_MONOTONIC: shared by local processes)
NORMAL = WanProfile(delay_ms=20.0, jitter_ms=2.0, seed=1)
MIXTURE = WanProfile(distribution="mixture", seed=2,
                     modes=[{"delay_ms": 15.0, "jitter_ms": 1.0, "weight": 0.6},
                            {"delay_ms": 25.0, "jitter_ms": 1.5, "weight": 0.4}])


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def up_to_three_times(measure):
    """Run a timing measurement until it passes, at most three times.

    The machine has 2 cores shared by many engineers: a burst of load stalls every process for
    tens of milliseconds now and then, which moves a p99 out of any tolerance.  A relay that
    imposes the wrong distribution fails all three attempts; a stall fails one.
    """
    for attempt in range(3):
        try:
            return measure()
        except AssertionError:
            if attempt == 2:
                raise


def within_10_percent(delays_ms, profile, baseline_ms=None, spacing_s=None):
    """Mean and p99 of measured one-way delays within 10 % of the request.

    The request is the profile's distribution as a stream delivers it (in order at
    ``spacing_s``, from the link model; None: datagrams, no order) plus the latency of the same
    path without the relay's delay, measured at the same time (``baseline_ms``): on a loaded
    2-core machine the wake-up of the threads adds 0.1-4 ms that the relay does not impose.
    """
    rng = np.random.default_rng(0)
    ch = LinkChannel(profile, ordered=spacing_s is not None, stream=99)
    t = np.arange(20000) * (spacing_s or 0.0)
    model = (np.array([ch.delivery(a) for a in t]) - t) * 1e3
    # at the tests' spacing the order constraint moves the request by < 5 % (2.4 % for the
    # mixture at 8 ms): what is checked is the request, not an artefact of the order
    assert abs(model.mean() / profile.mean_ms() - 1) < 0.05
    if baseline_ms is not None:
        model = model + rng.choice(np.asarray(baseline_ms), model.size)
    mean, p99 = float(np.mean(delays_ms)), float(np.percentile(delays_ms, 99))
    want_mean, want_p99 = float(model.mean()), float(np.percentile(model, 99))
    assert abs(mean / want_mean - 1) < 0.10, (mean, want_mean)
    assert abs(p99 / want_p99 - 1) < 0.10, (p99, want_p99)
    return mean, p99


# -- the profile and the model -----------------------------------------------------------------
def test_profile_quantiles_against_scipy():
    assert NORMAL.quantile_ms(0.99) == pytest.approx(stats.norm.ppf(0.99, 20, 2))
    q = MIXTURE.quantile_ms(0.99)
    cdf = 0.6 * stats.norm.cdf(q, 15, 1) + 0.4 * stats.norm.cdf(q, 25, 1.5)
    assert cdf == pytest.approx(0.99, abs=1e-9) and MIXTURE.mean_ms() == pytest.approx(19.0)
    rt = WanProfile.round_trip(60.0, 10.0)
    assert rt.delay_ms == 30.0 and rt.jitter_ms == pytest.approx(10 / np.sqrt(2))


@pytest.mark.parametrize("profile", [NORMAL, MIXTURE, WanProfile(distribution="empirical", samples_ms=[5, 7, 30, 31])])
def test_model_draws_follow_the_requested_distribution(profile):
    ch = LinkChannel(profile, ordered=False)
    d = np.array([ch.delivery(0.0) for _ in range(40000)]) * 1e3
    assert d.mean() == pytest.approx(profile.mean_ms(), rel=0.01)
    if profile.distribution != "empirical":
        assert np.percentile(d, 99) == pytest.approx(profile.quantile_ms(0.99), rel=0.01)
    else:
        assert set(np.round(d, 9)) == {5.0, 7.0, 30.0, 31.0}


def _in_order_cdf(x, spacing, mu=20.0, sd=2.0):
    """Delivered delay of a stream, D_k = max(D_(k-1) - spacing, d_k) = max_j (d_(k-j) - j spacing):
    P(D <= x) = prod_j Phi((x + j spacing - mu) / sd) (independent draws)."""
    j = np.arange(0, int(10 * sd / spacing) + 2)
    return np.prod(stats.norm.cdf((np.asarray(x)[..., None] + j * spacing - mu) / sd), axis=-1)


def test_stream_order_shifts_delays_up_when_messages_come_closer_than_the_jitter():
    """In order: delivery = max(previous delivery, arrival + draw).  At 10 ms spacing the
    20 +/- 2 ms distribution is untouched; at 1 ms head-of-line blocking shifts it up by about
    half a standard deviation, exactly as the closed form of the recursion says."""
    def delays(spacing):
        ch = LinkChannel(NORMAL, ordered=True)
        t = np.arange(40000) * spacing
        out = np.array([ch.delivery(a) for a in t])
        assert np.all(np.diff(out) >= 0)
        return (out - t) * 1e3

    for spacing_ms in (10.0, 1.0):
        d = delays(spacing_ms * 1e-3)
        x = np.linspace(0, 40, 40001)
        F = _in_order_cdf(x, spacing_ms)
        mean = np.trapezoid(1 - F, x)
        p99 = np.interp(0.99, F, x)
        assert d.mean() == pytest.approx(mean, rel=0.005) and np.percentile(d, 99) == pytest.approx(p99, rel=0.01)
        if spacing_ms == 10.0:
            assert mean == pytest.approx(20.0, rel=1e-3)
        else:
            assert mean > 20.8


def test_spikes_stall_the_link_and_loss_is_seeded():
    p = WanProfile(delay_ms=10.0, distribution="constant", spikes=[WanSpike(delay_ms=50.0, every_s=1.0),
                                                                   WanSpike(delay_ms=30.0, at_s=[0.2])])
    ch = LinkChannel(p, ordered=True)
    assert ch.delivery(0.1) == pytest.approx(0.11)
    assert ch.delivery(0.2) == pytest.approx(0.2 + 0.03 + 0.01)  # arrives as the stall begins
    assert ch.delivery(1.02) == pytest.approx(1.05 + 0.01)  # inside the 1 s spike: waits for its end
    assert ch.delivery(2.2) == pytest.approx(2.21)
    lossy = WanProfile(delay_ms=1.0, loss=0.25, seed=5)
    chans = [LinkChannel(lossy, ordered=False, lossy=True) for _ in range(2)]
    runs = [[ch.delivery(0.0) is None for _ in range(4000)] for ch in chans]
    assert runs[0] == runs[1] and abs(np.mean(runs[0]) - 0.25) < 0.03


def test_profile_files_and_errors(tmp_path):
    toml = tmp_path / "link.toml"
    toml.write_text('distribution = "mixture"\nseed = 3\n[[modes]]\ndelay_ms = 30\njitter_ms = 3\nweight = 2\n'
                    '[[modes]]\ndelay_ms = 80\n[[spikes]]\ndelay_ms = 200\nevery_s = 10\n')
    p = WanProfile.load(toml)
    assert p.mean_ms() == pytest.approx((2 * 30 + 80) / 3) and p.spikes[0].every_s == 10
    js = tmp_path / "link.json"
    js.write_text(json.dumps({"delay_ms": 5, "jitter_ms": 1, "loss": 0.01}))
    assert WanProfile.load(js).loss == 0.01
    bad = tmp_path / "bad.toml"
    for text, needle in (('delay_ms = -1', "delay_ms"), ('distribution = "mixture"', "modes"),
                         ('dleay_ms = 3', "dleay_ms"), ('loss = 1.5', "loss"), ('delay = ', "TOML")):
        bad.write_text(text)
        with pytest.raises(UserError, match=needle):
            WanProfile.load(bad)
    with pytest.raises(UserError, match="cannot read"):
        WanProfile.load(tmp_path / "missing.toml")


def test_tcp_relay_refuses_loss():
    with pytest.raises(ValueError, match="UdpRelay"):
        TcpRelay(0, 1234, WanProfile(delay_ms=1, loss=0.1))


# -- real sockets ------------------------------------------------------------------------------
def _one_way_over_tcp(profiles, n=250, spacing=0.008):
    """Timestamped messages every ``spacing`` through one relay per profile, sent alternately
    (so that every path sees the same machine load); one-way delays (ms) per relay."""
    servers, got, threads = [], [[] for _ in profiles], []

    def receive(server, out):
        conn, _ = server.accept()
        buf = b""
        while len(out) < n:
            data = conn.recv(4096)
            if not data:
                break
            now = time.monotonic_ns()
            buf += data
            while len(buf) >= MSG.size:
                seq, sent = MSG.unpack_from(buf)
                buf = buf[MSG.size:]
                out.append((now - sent) / 1e6)
        conn.close()

    for out in got:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        servers.append(srv)
        threads.append(threading.Thread(target=receive, args=(srv, out)))
        threads[-1].start()
    relays = [TcpRelay(0, srv.getsockname()[1], prof).start() for srv, prof in zip(servers, profiles)]
    try:
        conns = [socket.create_connection(("127.0.0.1", r.port)) for r in relays]
        for c in conns:
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        start = time.monotonic()
        for i in range(n):
            time.sleep(max(0.0, start + i * spacing - time.monotonic()))
            for c in conns:
                c.sendall(MSG.pack(i, time.monotonic_ns()))
        for t in threads:
            t.join(timeout=10)
        for c in conns:
            c.close()
    finally:
        for r in relays:
            r.stop()
        for srv in servers:
            srv.close()
    assert all(len(out) == n for out in got)
    return [np.array(out) for out in got]


ZERO = WanProfile(distribution="constant")


@pytest.mark.parametrize("profile", [NORMAL, MIXTURE], ids=["normal-20+-2", "mixture-15/25"])
def test_tcp_relay_delays_follow_the_request(profile):
    def measure():
        measured, baseline = _one_way_over_tcp([profile, ZERO])
        within_10_percent(measured, profile, baseline, spacing_s=0.008)

    up_to_three_times(measure)


def test_tcp_relay_both_directions_and_cut_restore():
    """An echo through the relay: the round trip is two one-way delays.  cut() refuses new
    connections and closes the open ones; restore() accepts again; a stall holds the data."""
    echo = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    echo.bind(("127.0.0.1", 0))
    echo.listen(4)

    def serve():
        while True:
            try:
                conn, _ = echo.accept()
            except OSError:
                return
            threading.Thread(target=lambda c=conn: [c.sendall(d) for d in iter(lambda: c.recv(4096), b"")], daemon=True).start()

    threading.Thread(target=serve, daemon=True).start()
    prof = WanProfile(delay_ms=15.0, distribution="constant")
    with TcpRelay(0, echo.getsockname()[1], prof) as relay:
        c = socket.create_connection(("127.0.0.1", relay.port))
        t = time.monotonic()
        c.sendall(b"x")
        assert c.recv(1) == b"x"
        assert 0.029 < time.monotonic() - t < 0.045
        relay.cut("stall")
        t = time.monotonic()
        c.sendall(b"y")
        time.sleep(0.1)
        relay.restore()
        assert c.recv(1) == b"y" and time.monotonic() - t > 0.1
        relay.cut()
        c.settimeout(2.0)
        assert c.recv(1) == b""  # the open connection is gone
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection(("127.0.0.1", relay.port), timeout=1.0)
        relay.restore()
        c2 = socket.create_connection(("127.0.0.1", relay.port))
        c2.sendall(b"z")
        assert c2.recv(1) == b"z"
        c.close()
        c2.close()
    echo.close()


def test_zero_delay_relay_keeps_the_stream_whole_and_in_order_across_stalls():
    # a zero-delay link sends from the reading thread (no delay-line hop); data that queued
    # during a stall must still go out first, and nothing may be lost or interleaved
    sink = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sink.bind(("127.0.0.1", 0))
    sink.listen(1)
    n, got = 20000, bytearray()

    def receive():
        conn, _ = sink.accept()
        while len(got) < 4 * n:
            data = conn.recv(65536)
            if not data:
                break
            got.extend(data)
        conn.close()

    reader = threading.Thread(target=receive)
    reader.start()
    with TcpRelay(0, sink.getsockname()[1], ZERO) as relay:
        c = socket.create_connection(("127.0.0.1", relay.port))
        c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for i in range(n):
            if i % 4000 == 1000:
                relay.cut("stall")
            elif i % 4000 == 1500:
                relay.restore()
            c.sendall(struct.pack("<I", i))
        reader.join(timeout=20)
        c.close()
    sink.close()
    assert len(got) == 4 * n
    assert list(struct.unpack(f"<{n}I", bytes(got))) == list(range(n))


def test_udp_relay_loss_reordering_and_delays():
    """Datagrams every 4 ms through a 20 +/- 2 ms link with 20 % loss: the loss is binomial,
    datagrams overtake each other, the delays follow the request (plus the latency of a relay
    without delay, measured alongside)."""
    up_to_three_times(_udp_measurement)


def _udp_measurement():
    prof = WanProfile(delay_ms=20.0, jitter_ms=2.0, loss=0.2, seed=9)
    n, spacing = 500, 0.004
    sinks = []
    for _ in range(2):
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", 0))
        sink.settimeout(0.5)
        sinks.append(sink)
    seqs, delays, baseline = [], [], []

    def collect(sock, seqs_out, out):
        try:
            while True:
                seq, sent = MSG.unpack(sock.recv(64))
                out.append((time.monotonic_ns() - sent) / 1e6)
                if seqs_out is not None:
                    seqs_out.append(seq)
        except TimeoutError:
            pass

    with UdpRelay(0, sinks[0].getsockname()[1], prof) as relay, \
            UdpRelay(0, sinks[1].getsockname()[1], ZERO) as direct:
        threads = [threading.Thread(target=collect, args=(sinks[0], seqs, delays)),
                   threading.Thread(target=collect, args=(sinks[1], None, baseline))]
        for t in threads:
            t.start()
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        start = time.monotonic()
        for i in range(n):
            time.sleep(max(0.0, start + i * spacing - time.monotonic()))
            for port in (relay.port, direct.port):
                tx.sendto(MSG.pack(i, time.monotonic_ns()), ("127.0.0.1", port))
        for t in threads:
            t.join()
        lost = relay.lost
        tx.close()
    for sink in sinks:
        sink.close()
    assert lost == n - len(seqs) and len(baseline) == n
    assert abs(len(seqs) - 0.8 * n) < 4 * np.sqrt(n * 0.2 * 0.8)
    assert np.any(np.diff(seqs) < 0)  # 4 ms apart with 2 ms jitter: datagrams overtake each other
    within_10_percent(np.array(delays), prof, baseline)


# -- real zenoh peers --------------------------------------------------------------------------
SUBSCRIBER = r"""
import json, sys, time, zenoh, struct
port = int(sys.argv[1])
c = zenoh.Config()
c.insert_json5("mode", '"peer"')
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("scouting/gossip/enabled", "false")
c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
c.insert_json5("connect/endpoints", "[]")
s = zenoh.open(c)
sub = s.declare_subscriber("rths/test/wan/*")
print("ready", flush=True)
out, stops = {}, 0
while stops < 2:
    sample = sub.recv()  # blocks: no busy wait in a process that receives zenoh data
    now = time.monotonic_ns()
    seq, sent = struct.unpack("<qq", bytes(sample.payload.to_bytes()))
    if seq < 0:
        stops += 1
        continue
    out.setdefault(str(sample.key_expr), []).append((seq, (now - sent) / 1e6))
print(json.dumps(out), flush=True)
s.close()
"""


def _zenoh_config(listen, connect):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    return c


@pytest.mark.parametrize("profile", [NORMAL, MIXTURE], ids=["normal-20+-2", "mixture-15/25"])
def test_zenoh_peers_through_the_relay(profile):
    """Peer A listens on P1 (its own process); the relay listens on P2 and forwards to P1; peer B
    connects to P2 and publishes timestamped samples every 8 ms.  A's one-way delays follow the
    request (plus zenoh's own latency, measured at the same time by a peer C that reaches A
    through a relay without delay)."""
    up_to_three_times(lambda: _zenoh_measurement(profile))


def _zenoh_measurement(profile):
    import zenoh

    n, p1 = 250, free_port()
    sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, str(p1)], stdout=subprocess.PIPE, text=True)
    sessions = []
    try:
        assert sub.stdout.readline().strip() == "ready"
        with TcpRelay(0, p1, profile) as relay, TcpRelay(0, p1, ZERO) as direct:
            pubs = []
            for key, port in (("delayed", relay.port), ("baseline", direct.port)):
                sessions.append(zenoh.open(_zenoh_config([], [f"tcp/127.0.0.1:{port}"])))
                pubs.append(sessions[-1].declare_publisher(f"rths/test/wan/{key}"))
            deadline = time.monotonic() + 10
            while not all(p.matching_status.matching for p in pubs):
                assert time.monotonic() < deadline, "the subscriber never matched through the relay"
                time.sleep(0.02)
            time.sleep(0.2)
            start = time.monotonic()
            for i in range(n):
                time.sleep(max(0.0, start + i * 0.008 - time.monotonic()))
                for p in pubs:
                    p.put(MSG.pack(i, time.monotonic_ns()))
            for p in pubs:
                p.put(MSG.pack(-1, 0))
            out, _ = sub.communicate(timeout=20)
    finally:
        for sess in sessions:
            sess.close()
        if sub.poll() is None:
            sub.kill()
            sub.wait()
    got = json.loads(out.strip().splitlines()[-1])
    delayed, base = got["rths/test/wan/delayed"], got["rths/test/wan/baseline"]
    assert [s for s, _ in delayed] == list(range(n))  # reliable and in order
    within_10_percent(np.array([d for _, d in delayed]), profile, [d for _, d in base], spacing_s=0.008)


# -- the relay as a process ----------------------------------------------------------------------
def test_relay_process_forwards_and_stops_on_sigterm():
    import signal

    echo = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    echo.bind(("127.0.0.1", 0))
    echo.listen(1)
    proc = subprocess.Popen([sys.executable, "-m", "rths.sites.distributed.wan", "--listen", "0", "--connect",
                             str(echo.getsockname()[1]), "--delay-ms", "10"], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline().split()
        assert line[0] == "relay" and line[1].startswith("tcp/127.0.0.1:")
        port = int(line[1].rsplit(":", 1)[1])
        c = socket.create_connection(("127.0.0.1", port))
        conn, _ = echo.accept()
        t = time.monotonic()
        c.sendall(b"ping")
        assert conn.recv(4) == b"ping" and time.monotonic() - t > 0.009
        c.close()
        conn.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        echo.close()


@pytest.mark.parametrize("args,needle", [(["--loss", "0.1"], "UdpRelay"), (["--profile", "/nonexistent.toml"], "cannot read"),
                                         (["--delay-ms", "-3"], "greater than or equal to 0")])
def test_relay_process_user_errors_are_one_line(args, needle):
    done = subprocess.run([sys.executable, "-m", "rths.sites.distributed.wan", "--listen", "0", "--connect", "9", *args],
                          capture_output=True, text=True, timeout=60)
    err = done.stderr.strip()
    assert done.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in err and needle in err, err
