"""Replay with two real zenoh peers on 127.0.0.1: every recorded message arrives, in order, with
the recorded bytes, at the recorded pace (within 10 %)."""

import socket
import struct
import threading
import time

import numpy as np
import pytest

from rths.sites.recording.recorder import Recorder
from rths.sites.recording.replay import add_replay_arguments, key_for, read_messages, replay, replay_main, session_config

zenoh = pytest.importorskip("zenoh")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _recording(path, seconds=1.5, rate=256):
    """Trial and daq at ``rate`` Hz for ``seconds`` of site clock, events now and then."""
    with Recorder(path, "exp", dt=1 / rate, epoch_ns=0) as rec:
        for k in range(int(seconds * rate)):
            t = k / rate
            rec.log_trial(k, t, 1e-3 * np.sin(t))
            rec.log_daq(k, t, 1e-3 * np.cos(t), 10.0 * k)
            if k % 100 == 0:
                rec.log_event("info", f"step {k}", k=k, t=t)
    return path


@pytest.fixture
def peers():
    """Two zenoh peers: A listens on 127.0.0.1, B connects to it; no scouting."""
    port = _free_port()
    a = zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"]))
    b = zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"]))
    # wait until B hears A
    probe = b.declare_subscriber("rths/probe", zenoh.handlers.FifoChannel(16))
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        a.put("rths/probe", b"x")
        time.sleep(0.05)
        if probe.try_recv() is not None:
            break
    else:
        pytest.fail("the two zenoh peers did not connect on 127.0.0.1")
    probe.undeclare()
    yield a, b
    b.close()
    a.close()


def _receive(session, key, n, timeout):
    sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(100000))
    got = []

    def run():
        deadline = time.monotonic() + timeout
        while len(got) < n and time.monotonic() < deadline:
            s = sub.try_recv()
            if s is None:
                time.sleep(0.0005)     # poll the FIFO handler; never spin in a zenoh process
                continue
            got.append((time.monotonic(), str(s.key_expr), s.payload.to_bytes(),
                        struct.unpack("<q", s.attachment.to_bytes())[0]))

    th = threading.Thread(target=run)
    th.start()
    return sub, th, got


@pytest.mark.parametrize("speed", [1.0, 2.0])
def test_replay_delivers_every_message_in_order_and_at_pace(tmp_path, peers, speed):
    a, b = peers
    path = _recording(tmp_path / "exp.mcap")
    recorded = read_messages(path)
    sub, th, got = _receive(b, "rths/replay/**", len(recorded), timeout=30)
    time.sleep(0.2)     # the subscription reaches A
    stats = replay(path, a, speed=speed)
    th.join()
    sub.undeclare()
    assert stats.messages == len(recorded) == len(got)
    assert [g[2] for g in got] == [m.data for m in recorded]             # the recorded bytes, in order
    assert [g[1] for g in got] == [key_for(m.topic) for m in recorded]
    assert {g[1] for g in got} == {"rths/replay/exp/trial", "rths/replay/exp/daq", "rths/replay/exp/events"}
    log_s = (np.array([g[3] for g in got]) - got[0][3]) / 1e9 / speed      # the schedule
    recv_s = np.array([g[0] for g in got]) - got[0][0]
    span = log_s[-1]
    assert span == pytest.approx(recorded[-1].log_time / 1e9 / speed - recorded[0].log_time / 1e9 / speed)
    assert abs(recv_s[-1] - span) <= 0.1 * span                             # total duration within 10 %
    assert np.max(np.abs(recv_s - log_s)) <= 0.1 * span                     # and every message


def test_keys_and_bad_input():
    assert key_for("/rths/numerical/trial") == "rths/replay/numerical/trial"
    assert key_for("/rths/exp/daq", "lab/a") == "lab/a/exp/daq"
    with pytest.raises(ValueError, match="127.0.0.1"):
        session_config(listen=["tcp/0.0.0.0:7447"])
    with pytest.raises(ValueError, match="speed"):
        replay("x.mcap", None, speed=0)


def test_replay_main_refuses_a_missing_file(tmp_path):
    import argparse

    from rths.errors import UserError

    args = add_replay_arguments(argparse.ArgumentParser()).parse_args([str(tmp_path / "none.mcap")])
    with pytest.raises(UserError, match="no such file"):
        replay_main(args)


def test_replay_as_fast_as_possible_without_zenoh_feeds_a_sink(tmp_path):
    path = _recording(tmp_path / "exp.mcap", seconds=0.5)
    seen = []
    stats = replay(path, None, speed=float("inf"), sink=seen.append, streams=["daq"])
    assert stats.messages == len(seen) == 128
    assert all(m.topic == "/rths/exp/daq" for m in seen)
    assert stats.replayed_s < stats.recorded_s
