"""`rths run` over an emulated WAN: the pre-test check refuses a real-time coupling the link cannot
carry (before anything moves), and continuous testing completes over the same link.

Real processes: the numerical and the experimental site, and the user-space relay between them
(`rths.sites.distributed.wan`), all on 127.0.0.1."""

import json

from rths.cli import main

TEST = """
[test]
name = "{name}"
mode = "realtime"
rate_hz = 1024
duration_s = {duration}

[controller]
name = "{controller}"

[experimental]
setup = "emulated"

[link]
probes = 50
"""


def _run(tmp_path, name, duration, *flags, controller="pi-lead"):
    path = tmp_path / f"{name}.toml"
    path.write_text(TEST.format(name=name, duration=duration, controller=controller))
    out = tmp_path / f"{name}.json"
    code = main(["run", str(path), "--runs-dir", str(tmp_path / "runs"), "--json", str(out), "--quiet", *flags])
    return code, json.loads(out.read_text())


def test_realtime_over_a_20ms_link_is_refused_before_anything_moves(tmp_path):
    code, summary = _run(tmp_path, "refused", 2, "--wan-delay-ms", "20", "--wan-jitter-ms", "1")
    assert code == 1 and summary["state"] != "completed"
    link = summary["link"]
    # the measured round trip carries the relay's 20 ms; the partition's critical delay (about
    # 10 ms with PI + lead on case 1) is below it: no margin, so real time is not allowed
    assert link["round_trip"]["p50_ms"] > 18.0
    assert link["margin_ms"] < 0 and "realtime" not in link["allowed"]
    assert "continuous" in link["allowed"]
    assert "unstable" in summary["reason"] or "refused" in summary["reason"]
    assert not summary["loop"] or summary["loop"].get("steps", 0) == 0   # no step ran


def test_continuous_testing_completes_over_the_same_link(tmp_path):
    code, summary = _run(tmp_path, "continuous", 0.5, "--wan-delay-ms", "20", "--policy", "continuous")
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    loop = summary["loop"]
    assert loop["policy"] == "continuous" and loop["steps"] == 512
    assert loop["slowdown"] > 5.0        # simulation time advanced as the data arrived
    # the first half second barely moves the actuator (J2 is the sensor noise there); the
    # structure's response, which is what the pace must keep, follows the reference
    assert summary["criteria"]["J4"] < 10.0


def test_predicted_completes_in_real_time_over_the_same_link(tmp_path):
    code, summary = _run(tmp_path, "predicted", 4, "--wan-delay-ms", "20", "--wan-jitter-ms", "2",
                         "--policy", "predicted", controller="model-based-fffb")
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    loop = summary["loop"]
    assert loop["policy"] == "predicted" and loop["steps"] == 4096
    assert loop["slowdown"] is None     # real time: the lab's clock never waited on the link
    # the jitter buffer's playout bounds the uplink (the 10 ms one-way mean and its jitter) and
    # releases on the agreed schedule, so late targets at the lab are rare episodes (measured:
    # 14-17 in these 4 s; releasing by the send stamp instead, 502 episodes and 26 % of the
    # steps); one stall of a process on a loaded machine (100 ms, measured) is one episode,
    # however many steps it holds
    assert loop["late_data"]["playout_ms"] > 12.0
    assert loop["late_data"]["late_episodes"] < 100
    assert loop["predicted_steps"] < 0.1 * loop["steps"]
    assert loop["smith_model_error"] < 0.1
    assert summary["criteria"]["J4"] < 10.0
    # the link's figure under predicted: each trial's delay after its scheduled send (the 10 ms
    # one-way mean plus jitter), a distribution, not the one daq-trial pair a round trip finds
    lat = loop["latency_us"]
    assert loop["latency_kind"] == "one way"
    assert 5e3 < lat["p50"] < 40e3 and lat["p50"] < lat["p99"] <= lat["max"], lat


def test_predicted_identifies_the_lab_for_a_controller_without_a_model(tmp_path):
    # PI + lead needs no model, the Smith predictor does: the lab identifies its transfer system
    code, summary = _run(tmp_path, "predicted-pi", 1, "--wan-delay-ms", "20", "--policy", "predicted")
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    # a model ran (the first second barely moves: its force is mostly sensor noise)
    assert 0.0 < summary["loop"]["smith_model_error"] < 0.5


MULTIRATE = """
[test]
name = "{name}"
mode = "realtime"
rate_hz = 512
duration_s = 4

[controller]
name = "pi-lead"

[experimental]
setup = "emulated"
actuator_rate_hz = 1024
stroke_m = {stroke}

[link]
probes = 50
"""


def test_a_multi_rate_lab_that_stops_between_targets_tells_the_numerical_site(tmp_path):
    """Multi-rate real time at two actuator periods per step: a lab that stops between two
    targets (here its stroke interlock, 0.3 mm against El Centro's motion) sends the step the
    numerical site awaits with its reason.  It used to stop silently, and the numerical site
    waited out the link timeout and reported a silent link."""
    import time

    path = tmp_path / "mr.toml"
    path.write_text(MULTIRATE.format(name="mr", stroke=3e-4))
    out = tmp_path / "mr.json"
    t0 = time.monotonic()
    code = main(["run", str(path), "--runs-dir", str(tmp_path / "runs"), "--json", str(out), "--quiet"])
    summary = json.loads(out.read_text())
    assert code == 1 and summary["state"] in ("aborted", "void"), summary
    assert summary["loop"]["policy"] == "realtime"
    reason = summary["reason"]   # the target interlock's, or the actuator's own stroke limit's
    assert "silent" not in reason and ("limit 0.0003 m" in reason or "limit 0.3 mm" in reason), reason
    assert time.monotonic() - t0 < 30
