"""The site recorder with real MCAP files: every channel read back with its schema, exact values,
metadata and attachments, the drop counter, periodic flushing, and a writer killed with -9."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from rths.analysis.recording import read_site
from rths.sites.recording.recorder import SCHEMAS, STREAMS, ProcessRecorder, Recorder

#: both designs: the writer thread in the loop's process, and the writer process the sites use
DESIGNS = pytest.mark.parametrize("design", [Recorder, ProcessRecorder], ids=["thread", "process"])


def _write_every_stream(path, n=50, design=Recorder):
    rec = design(path, "exp", dt=1 / 1024, n_actuators=2, metadata={"test": "every-stream"})
    for k in range(n):
        t = k / 1024
        rec.log_trial(k, t, np.array([1e-3 * k, -1e-3 * k]), [0.1, 0.2], (0.3, 0.4))
        rec.log_command(k, t, np.array([0.5 * k, np.nan]), error=[1e-6, -1e-6])
        rec.log_daq(k, t, [1e-3 / 3, 2e-3 / 3], [10.0 * k, 20.0], x_true=[1e-3 / 7, 0.0], f_true=[1.0, 2.0])
        rec.log_response(k, t, np.arange(3) * 0.1 * k, x_ref=np.full(3, 1e-9))
        rec.log_controller(k, t, {"gain": np.float64(2.5), "taps": np.array([1.0, 2.0]), "adapt": True})
        rec.log_can(k, t, 0x181, bytes([k % 256, 1, 2]), "rx", timestamp=1234.5 + k)
        rec.log_timing(k, t, lateness=1e-5 * k, latency=None if k % 2 else 2e-4, late=k == 3, predicted=k == 4)
    rec.log_event("warning", "stroke 90 %", k=7, t=7 / 1024)
    rec.write_metadata("rths.test", {"definition": "[site]\nname = 'exp'"})
    rec.attach("model.json", b'{"order": 3}', "application/json")
    rec.close()
    return rec


@DESIGNS
def test_every_channel_is_read_back_by_the_mcap_library_with_its_json_schema(tmp_path, design):
    path = tmp_path / "exp.mcap"
    rec = _write_every_stream(path, design=design)
    assert rec.dropped == 0 and rec.stats()["dropped"] == 0
    with open(path, "rb") as f:
        reader = make_reader(f)   # a complete file: summary and footer are there
        summary = reader.get_summary()
        by_topic = {c.topic: (summary.schemas[c.schema_id], c) for c in summary.channels.values()}
        assert set(by_topic) == {f"/rths/exp/{s}" for s in STREAMS}
        for stream in STREAMS:
            schema, ch = by_topic[f"/rths/exp/{stream}"]
            assert ch.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data) == SCHEMAS[stream]
            assert schema.name == SCHEMAS[stream]["title"]
        msgs = {}
        for _schema, ch, m in reader.iter_messages():
            msgs.setdefault(ch.topic.rsplit("/", 1)[1], []).append(json.loads(m.data))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        atts = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
    assert {s: len(v) for s, v in msgs.items()} == {**{s: 50 for s in STREAMS if s != "events"}, "events": 1}
    for stream, items in msgs.items():     # every message has the fields its schema requires
        for m in items:
            assert set(SCHEMAS[stream]["required"]) <= set(m), (stream, m)
    trial, cmd, daq = msgs["trial"][7], msgs["command"][7], msgs["daq"][7]
    assert trial == {"k": 7, "t": 7 / 1024, "xd": [7e-3, -7e-3], "vd": [0.1, 0.2], "ad": [0.3, 0.4]}
    assert cmd["ctrl"] == [3.5, None]                        # nan is null in JSON
    assert daq["xm"] == [1e-3 / 3, 2e-3 / 3]                 # exact: the float's repr round-trips
    assert daq["x_true"] == [1e-3 / 7, 0.0]
    assert msgs["controller"][1] == {"k": 1, "t": 1 / 1024, "gain": 2.5, "taps": [1.0, 2.0], "adapt": True}
    assert msgs["can"][5] == {"k": 5, "t": 5 / 1024, "timestamp": 1239.5, "id": 0x181, "dlc": 3,
                              "data": "050102", "direction": "rx"}
    assert msgs["timing"][3]["late"] is True and msgs["timing"][3]["latency"] is None
    assert msgs["timing"][4] == {"k": 4, "t": 4 / 1024, "lateness": 4e-5, "latency": 2e-4, "late": False,
                                 "predicted": True}
    ev = msgs["events"][0]
    assert ev["level"] == 3 and ev["message"] == "stroke 90 %" and ev["k"] == 7 and ev["name"] == "exp"
    assert meta["rths.site"]["site"] == "exp" and float(meta["rths.site"]["dt"]) == 1 / 1024
    assert meta["rths.site"]["test"] == "every-stream"
    assert meta["rths.test"]["definition"].startswith("[site]")
    assert atts["model.json"] == ("application/json", b'{"order": 3}')


def test_log_time_is_the_site_clock_from_the_epoch(tmp_path):
    path = tmp_path / "a.mcap"
    rec = Recorder(path, "num", dt=0.01, epoch_ns=1_000_000_000_000)
    for k in range(5):
        rec.log_trial(k, 0.01 * k, 0.0)
    rec.close()
    with open(path, "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages()]
    assert times == [1_000_000_000_000 + 10_000_000 * k for k in range(5)]


def test_a_full_queue_drops_and_counts_and_nothing_is_lost_silently(tmp_path):
    rec = Recorder(tmp_path / "a.mcap", "num", dt=1e-3, queue_size=64)
    n = 20000
    for k in range(n):                 # far faster than any loop: the bounded queue overflows
        rec.log_trial(k, k * 1e-3, 0.0)
    rec.close()
    rec.log_trial(n, 0.0, 0.0)         # after close: refused and counted
    assert rec.dropped > 0
    assert rec.written + rec.dropped == n + 1
    assert read_site(tmp_path / "a.mcap").streams["trial"]["k"].size == rec.written


@DESIGNS
def test_the_writer_flushes_while_the_site_runs(tmp_path, design):
    """Messages logged are in complete chunks on disk within a few flush intervals, before close."""
    path = tmp_path / "a.mcap"
    rec = design(path, "num", dt=1e-3, flush_interval=0.05)
    for k in range(200):
        rec.log_trial(k, k * 1e-3, 1e-3 * k)
    deadline = time.monotonic() + 10.0
    got = 0
    while time.monotonic() < deadline:
        time.sleep(0.1)
        s = read_site(path)
        got = s.streams.get("trial", {"k": np.zeros(0)})["k"].size
        if got == 200:
            break
    rec.close()
    assert got == 200
    assert not s.complete     # read while still open: no footer yet, chunks recovered


@pytest.mark.parametrize("kwargs, match", [
    ({"site_name": "bad site"}, "site name"),
    ({"dt": 0.0}, "dt"),
    ({"flush_interval": 5.0}, "flush_interval"),
    ({"streams": ["trial", "nope"]}, "unknown streams"),
    ({"compression": "bz2"}, "compression"),
])
def test_bad_arguments_name_the_field(tmp_path, kwargs, match):
    args = {"site_name": "num", "dt": 1e-3, **kwargs}
    with pytest.raises(ValueError, match=match):
        Recorder(tmp_path / "a.mcap", args.pop("site_name"), **args)


def test_an_existing_file_is_not_overwritten_unless_asked(tmp_path):
    p = tmp_path / "a.mcap"
    p.write_bytes(b"keep")
    with pytest.raises(ValueError, match="exists"):
        Recorder(p, "num", dt=1e-3)
    assert p.read_bytes() == b"keep"
    with pytest.raises(ValueError, match="level"):
        with Recorder(p, "num", dt=1e-3, overwrite=True) as rec:
            rec.log_event("loud", "x")


_WRITER = textwrap.dedent("""
    import sys, time
    from rths.sites.recording import recorder
    rate = 1024.0
    rec = getattr(recorder, sys.argv[2])(sys.argv[1], "exp", dt=1 / rate)
    print("child", getattr(rec, "pid", 0), flush=True)
    t0 = time.monotonic()
    k = 0
    while True:
        t = k / rate
        rec.log_trial(k, t, 1e-6 * k)
        rec.log_daq(k, t, 2e-6 * k, 3.0 * k)
        if k % 32 == 0:
            print(k, flush=True)
            wait = t0 + t - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        k += 1
""")


def _kill_after(tmp_path, path, design: str, steps: int) -> tuple[int, int]:
    """Run a 1024 Hz writer of ``design`` in its own process, SIGKILL it after ``steps`` steps;
    returns the steps it had logged and its recorder process's pid (0 for the thread design)."""
    script = tmp_path / "writer.py"
    script.write_text(_WRITER)
    proc = subprocess.Popen([sys.executable, str(script), str(path), design], stdout=subprocess.PIPE, text=True)
    try:
        child = int(proc.stdout.readline().split()[1])
        k_seen = 0
        while k_seen < steps:
            line = proc.stdout.readline()
            assert line, "writer ended early"
            k_seen = int(line)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    return k_seen, child


def test_a_writer_killed_with_sigkill_leaves_its_complete_chunks(tmp_path):
    path = tmp_path / "killed.mcap"
    k_seen, _ = _kill_after(tmp_path, path, "Recorder", 2048)   # two seconds of recording
    with pytest.raises(Exception):      # noqa: B017 - no footer: the summary-based reader refuses the file
        with open(path, "rb") as f:
            list(make_reader(f).iter_messages())
    s = read_site(path)
    assert not s.complete and s.chunks >= 5
    assert any("no footer" in n for n in s.notes)
    trial, daq = s.streams["trial"], s.streams["daq"]
    last = int(trial["k"][-1])
    assert np.array_equal(trial["k"], np.arange(last + 1))       # contiguous from step 0
    assert np.array_equal(trial["xd"][:, 0], 1e-6 * np.arange(last + 1))   # exact values
    assert np.array_equal(daq["fm"][:, 0], 3.0 * daq["k"])
    # lost: at most one flush interval (100 ms) plus the chunk being filled, with scheduling
    # slack on a loaded machine (0.3 s = 307 steps at 1024 Hz)
    assert k_seen - last <= 0.3 * 1024, (k_seen, last)


def test_an_event_without_a_step_and_a_bad_message_never_stop_the_recording(tmp_path):
    from rths.analysis.recording import read_site

    rec = Recorder(tmp_path / "e.mcap", "experimental", dt=1 / 1024)
    rec.log_event("info", "accepted the test", name="life-cycle")   # no step index
    rec.log_trial(0, 0.0, object())                                  # not a number: skipped, counted
    for k in range(1, 5):
        rec.log_trial(k, k / 1024, 1e-3 * k)
    rec.close()
    site = read_site(tmp_path / "e.mcap")
    assert list(site.streams["trial"]["k"]) == [1, 2, 3, 4]
    assert site.events[0]["message"] == "accepted the test" and site.events[0]["k"] is None
    assert rec.stats()["failed"] == 1


def test_a_site_killed_with_sigkill_leaves_a_complete_file_written_by_its_recorder_process(tmp_path):
    """The writer process sees its pipe close when the site dies, and writes summary and footer."""
    path = tmp_path / "site.mcap"
    k_seen, child = _kill_after(tmp_path, path, "ProcessRecorder", 1024)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and os.path.exists(f"/proc/{child}") and \
            "zombie" not in open(f"/proc/{child}/status").read():
        time.sleep(0.05)
    with open(path, "rb") as f:        # complete: the summary-based reader reads it
        n = sum(1 for _ in make_reader(f).iter_messages())
    s = read_site(path)
    assert s.complete
    k = s.streams["trial"]["k"]
    assert n == k.size + s.streams["daq"]["k"].size and np.array_equal(k, np.arange(k.size))
    assert np.array_equal(s.streams["trial"]["xd"][:, 0], 1e-6 * k)
    # lost: what was still in the site's queue, a few shipper periods (5 ms) at 1024 Hz
    assert k_seen - k[-1] <= 0.3 * 1024, (k_seen, k[-1])


def test_a_recorder_process_killed_or_stopped_is_seen_and_what_it_wrote_stays(tmp_path):
    from rths.sites.lab.safety import RecorderWatch

    killed = ProcessRecorder(tmp_path / "k.mcap", "exp", dt=1e-3, flush_interval=0.02)
    for k in range(100):
        killed.log_trial(k, k * 1e-3, 1e-3 * k)
    time.sleep(0.5)
    killed.inject_fault("kill")
    deadline = time.monotonic() + 10.0
    while killed.alive and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not killed.alive
    assert "stopped" in RecorderWatch(killed).check(100)
    killed.close()
    s = read_site(tmp_path / "k.mcap")
    assert not s.complete and np.array_equal(s.streams["trial"]["k"], np.arange(100))

    stopped = ProcessRecorder(tmp_path / "s.mcap", "exp", dt=1e-3, queue_size=1 << 20)
    watch = RecorderWatch(stopped, stall_s=0.3)
    stopped.inject_fault("stop")
    why, k = None, 0
    deadline = time.monotonic() + 20.0
    while why is None and time.monotonic() < deadline:   # the pipe fills, the shipper blocks
        for _ in range(256):
            stopped.log_trial(k, k * 1e-3, 0.0, 0.0, 0.0)
            k += 1
        why = watch.check(k)
        time.sleep(0.001)
    assert why is not None and "wrote nothing" in why
    assert stopped.alive            # stalled, not dead
    stopped.close()                 # SIGCONT: everything queued is written before the footer
    s = read_site(tmp_path / "s.mcap")
    assert s.complete and s.streams["trial"]["k"].size == k == stopped.stats()["written"]


def test_a_recorder_idle_before_the_test_is_not_a_stall(tmp_path):
    """A lab accepts a test and then waits for the other labs (their identification) with nothing
    to write: the first messages of the run must not read as a recorder that stalled."""
    from rths.sites.lab.safety import RecorderWatch

    rec = ProcessRecorder(tmp_path / "idle.mcap", "exp", dt=1e-3)
    try:
        watch = RecorderWatch(rec, stall_s=0.3)
        time.sleep(0.6)
        for k in range(64):
            rec.log_trial(k, k * 1e-3, 0.0, 0.0, 0.0)
        assert watch.check(0) is None
    finally:
        rec.close()
