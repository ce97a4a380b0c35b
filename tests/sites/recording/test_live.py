"""The live view: a real WebSocket client (the ``websockets`` package) speaks the Foxglove
protocol to the server on 127.0.0.1, gets the channels advertised, subscribes and receives the
messages, from a recorder's tee and from a replay; the shipped layout plots recorded fields."""

import asyncio
import json
import struct
import threading
import time

import pytest

from rths.sites.recording.live import LAYOUT_PATH, SUBPROTOCOLS, LiveView, layout
from rths.sites.recording.recorder import SCHEMAS, Recorder
from rths.sites.recording.replay import read_messages, replay

websockets = pytest.importorskip("websockets")


async def _client(url, want_topics, min_each=3, timeout=15.0):
    """Connect, subscribe to every advertised channel, collect messages per topic."""
    got, topics = {}, {}
    async with websockets.connect(url, subprotocols=list(SUBPROTOCOLS), close_timeout=1) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        deadline = time.monotonic() + timeout
        sub_topic = {}
        while time.monotonic() < deadline:
            try:
                m = await asyncio.wait_for(ws.recv(), max(0.05, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(m, str):
                j = json.loads(m)
                if j["op"] == "advertise":
                    subs = []
                    for c in j["channels"]:
                        topics[c["topic"]] = c
                        sid = len(sub_topic) + 1
                        sub_topic[sid] = c["topic"]
                        subs.append({"id": sid, "channelId": c["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif m[0] == 1:   # message data: opcode, subscription id, log time, payload
                sid, log_time = struct.unpack_from("<IQ", m, 1)
                got.setdefault(sub_topic[sid], []).append((log_time, json.loads(m[13:])))
                if all(len(got.get(t, [])) >= min_each for t in want_topics):
                    break
    return topics, got


def test_a_websocket_client_receives_the_recorders_channels_live(tmp_path):
    live = LiveView()
    assert live.url.startswith("ws://127.0.0.1:") and live.port > 0
    rec = Recorder(tmp_path / "exp.mcap", "experimental", dt=1 / 1024, context=live.context)
    stop = threading.Event()

    def loop():
        k = 0
        while not stop.is_set():
            t = k / 1024
            rec.log_trial(k, t, 1e-3 * k)
            rec.log_daq(k, t, 2e-3, 3.0)
            rec.log_timing(k, t, 1e-5)
            k += 1
            time.sleep(0.001)

    th = threading.Thread(target=loop)
    th.start()
    want = ["/rths/experimental/trial", "/rths/experimental/daq", "/rths/experimental/timing"]
    try:
        topics, got = asyncio.run(_client(live.url, want))
    finally:
        stop.set()
        th.join()
        rec.close()
        live.close()
    for t in want:
        assert topics[t]["encoding"] == "json"
        stream = t.rsplit("/", 1)[1]
        assert topics[t]["schemaName"] == SCHEMAS[stream]["title"]
        assert json.loads(topics[t]["schema"]) == SCHEMAS[stream]
        assert len(got[t]) >= 3
    k = [m["k"] for _, m in got["/rths/experimental/trial"]]
    assert k == sorted(k) and got["/rths/experimental/daq"][0][1]["fm"] == [3.0]


def test_a_replay_feeds_the_live_view(tmp_path):
    path = tmp_path / "exp.mcap"
    with Recorder(path, "experimental", dt=1 / 256, epoch_ns=0) as rec:
        for k in range(384):
            rec.log_daq(k, k / 256, 1e-3, float(k))
    msgs = read_messages(path)
    with LiveView() as live:
        live.declare(msgs)
        th = threading.Thread(target=replay, args=(path, None, 1.0), kwargs={"sink": live.feed, "messages": msgs})
        th.start()
        try:
            topics, got = asyncio.run(_client(live.url, ["/rths/experimental/daq"], min_each=20))
        finally:
            th.join()
    msgs = got["/rths/experimental/daq"]
    assert topics["/rths/experimental/daq"]["schemaName"] == "rths.Daq"
    assert len(msgs) >= 20
    fm = [m["fm"][0] for _, m in msgs]
    assert fm == sorted(fm)
    assert all(lt == int(round(m["t"] * 1e9)) for lt, m in msgs)   # the recorded log times


def test_the_shipped_layout_is_the_generated_one_and_plots_recorded_fields():
    shipped = json.loads(LAYOUT_PATH.read_text())
    assert shipped == layout()
    text = json.dumps(shipped)
    titles = {p["title"] for p in _panels(shipped["content"])}
    assert titles == {"Tracking", "Tracking error", "Force-displacement", "Loop lateness"}
    for p in _panels(shipped["content"]):
        for s in p["config"]["paths"]:
            for path in filter(None, (s["value"], s.get("xValuePath"))):
                topic, field = path.split(".", 1)
                stream = topic.rsplit("/", 1)[1]
                assert field.split("[")[0] in SCHEMAS[stream]["properties"], path
    assert "/rths/numerical/trial.xd[0]" in text and "/rths/experimental/daq.fm[0]" in text


def _panels(node):
    if node.get("type") == "panel":
        yield node
    for item in node.get("items", []):
        yield from _panels(item["content"])


def test_the_wire_tap_serves_a_distributed_runs_trials_and_measurements():
    """rths run --live: the coordinator's copy of the zenoh traffic between the sites."""
    from rths.bus.messages import encode_daq, encode_trial
    from rths.bus.zenoh import free_port, key, open_session
    from rths.sites.recording.live import WireTap

    ep = f"tcp/127.0.0.1:{free_port()}"
    coord = open_session([ep])
    site = open_session([f"tcp/127.0.0.1:{free_port()}"], [ep])
    live = LiveView()
    tap = WireTap(coord, "tap", live, 1 / 1024)
    stop = threading.Event()
    trial = site.declare_publisher(key("tap", "numerical", "trial"))
    daq = site.declare_publisher(key("tap", "experimental", "daq"))

    def loop():
        k = 0
        trial.put(encode_trial(0, 1, 0.0, 0.0, 0.0))
        while not stop.is_set():   # as the hybrid loop: trial k + 1 leaves before daq k
            trial.put(encode_trial(k + 1, k + 2, 1e-3 * (k + 1), 0.0, 0.0))
            daq.put(encode_daq(k, k + 1, 0.9e-3 * k, 10.0 * k, 1e-3 * k))
            k += 1
            time.sleep(0.002)

    th = threading.Thread(target=loop)
    th.start()
    want = ["/rths/numerical/trial", "/rths/experimental/daq", "/rths/experimental/command"]
    try:
        # the two publishers' samples reach the tap's two subscribers on their own threads, so a
        # daq may be handled before the trial it is compared with (no error then): collect enough
        topics, got = asyncio.run(_client(live.url, want, min_each=40))
    finally:
        stop.set()
        th.join()
        tap.close()
        live.close()
        trial.undeclare()
        daq.undeclare()
        site.close()
        coord.close()
    assert set(want) <= set(topics)
    k, body = got["/rths/experimental/daq"][-1][1]["k"], got["/rths/experimental/daq"][-1][1]
    assert body["xm"] == [pytest.approx(0.9e-3 * k)] and body["fm"] == [pytest.approx(10.0 * k)]
    # the error the controller of step k + 1 saw: daq k against trial k + 1
    errors = [(m["k"], m["error"][0]) for _, m in got["/rths/experimental/command"] if m.get("error")]
    assert errors and all(e == pytest.approx(0.9e-3 * k - 1e-3 * (k + 1)) for k, e in errors)


def test_the_wire_tap_serves_every_lab_of_a_test_with_several():
    """With several labs each lab's trials, measurements and errors are served on its own topics."""
    from rths.bus.messages import encode_daq, encode_trial
    from rths.bus.zenoh import free_port, key, open_session
    from rths.sites.recording.live import WireTap

    ep = f"tcp/127.0.0.1:{free_port()}"
    coord = open_session([ep])
    site = open_session([f"tcp/127.0.0.1:{free_port()}"], [ep])
    live = LiveView()
    labs = ("experimental.A", "experimental.B")
    tap = WireTap(coord, "tap2", live, 1 / 1024, sites=labs)
    pubs = {lab: (site.declare_publisher(key("tap2", "numerical", f"trial/{lab[-1]}")),
                  site.declare_publisher(key("tap2", lab, "daq"))) for lab in labs}
    stop = threading.Event()

    def loop():
        k = 0
        while not stop.is_set():
            for i, (trial, daq) in enumerate(pubs.values()):
                trial.put(encode_trial(k + 1, k + 2, (i + 1) * 1e-3 * (k + 1), 0.0, 0.0))
                daq.put(encode_daq(k, k + 1, (i + 1) * 1e-3 * k, 10.0 * k, 0.0))
            k += 1
            time.sleep(0.002)

    th = threading.Thread(target=loop)
    th.start()
    want = [f"/rths/{lab}/{stream}" for lab in labs for stream in ("trial", "daq", "command")]
    try:
        topics, got = asyncio.run(_client(live.url, want, min_each=20))
    finally:
        stop.set()
        th.join()
        tap.close()
        live.close()
        for pair in pubs.values():
            for pub in pair:
                pub.undeclare()
        site.close()
        coord.close()
    assert set(want) <= set(topics)
    body = got["/rths/experimental.B/daq"][-1][1]
    assert body["xm"] == [pytest.approx(2e-3 * body["k"])]   # lab B's own measurement
