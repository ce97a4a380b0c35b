"""The sites as separate processes over zenoh on 127.0.0.1: lockstep equals the in-process run, a
refused proposal stops the test before anything moves, a killed site is noticed by liveliness and
the actuators end in HOLD, and sites started by hand find each other."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rths.bus.zenoh import free_port
from rths.cli import main
from rths.config.definition import load_test
from rths.sites.distributed.inprocess import run_in_process

SHORT = """
[test]
name = "{name}"
mode = "lockstep"
rate_hz = 1024
duration_s = {duration}

[controller]
name = "{controller}"

[identification]
duration_s = 10

[experimental]
setup = "{setup}"
{extra}
"""


def _test(tmp_path, name="t", duration=4, controller="pi-lead", setup="emulated", extra=""):
    path = tmp_path / f"{name}.toml"
    path.write_text(SHORT.format(name=name, duration=duration, controller=controller, setup=setup, extra=extra))
    return path


def _summary(tmp_path, args):
    out = tmp_path / "summary.json"
    code = main(["run", *map(str, args), "--runs-dir", str(tmp_path / "runs"), "--json", str(out), "--quiet"])
    return code, json.loads(out.read_text())


def test_lockstep_over_zenoh_equals_the_in_process_run(tmp_path, capsys):
    path = _test(tmp_path, controller="model-based-fffb")
    out = tmp_path / "summary.json"
    code = main(["run", str(path), "--runs-dir", str(tmp_path / "runs"), "--json", str(out)])
    summary = json.loads(out.read_text())
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    # off a terminal, status lines: the identification's samples (it was silent), then the steps;
    # the progress reports are not events of the run
    err = capsys.readouterr().err
    assert "rths run: identification sample 0/10240 (0 %)" in err
    assert re.search(r"rths run: step \d+/4096 \(\d+ %\)", err)
    assert err.index("identification sample") < err.index("rths run: step")
    assert len([e for e in summary["events"] if e[2] == "identifying"]) == 1, summary["events"]
    _, local = run_in_process(load_test(path))
    for k, v in local.items():
        if isinstance(v, float):
            assert summary["criteria"][k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    run_dir = Path(summary["run_dir"])
    model = json.loads((run_dir / "model.json").read_text())
    assert model["format"] == "rths.identified-model/1" and model["meta"]["identified_at"] == "experimental site"
    assert set(summary["sites"]) == {"numerical", "experimental"}
    assert all(s["exit_code"] == 0 and s["final_state"] == "completed" for s in summary["sites"].values())
    # each site recorded through its writer process, and says what its queue dropped (nothing)
    assert all(s["recording"]["process"] and s["recording"]["dropped"] == 0 and s["recording"]["written"] > 4096
               for s in summary["sites"].values()), summary["sites"]
    assert (run_dir / "test.toml").is_file() and (run_dir / "numerical.mcap").is_file()
    assert summary["loop"]["steps"] == 4 * 1024 and summary["loop"]["predicted_steps"] == 0
    # the analysis of the recordings, the next morning: the same criteria as the live summary
    from rths.sites.recording.analyze import analyze

    again = analyze(run_dir)["criteria"]
    for k, v in summary["criteria"].items():
        if isinstance(v, float):
            assert again[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    assert (run_dir / "tracking.png").is_file()
    # the controller's internals are on their channel, and its parts add up to the command sent
    from rths.analysis.recording import read_recording

    exp = read_recording(run_dir).sites["experimental"].streams
    parts, sent = exp["controller"], exp["command"]
    assert len(parts["k"]) == summary["loop"]["steps"] and "theta" in parts
    n = min(len(parts["k"]), len(sent["k"]))
    assert np.allclose(np.asarray(parts["u_ff"][:n]) + np.asarray(parts["u_fb"][:n]),
                       np.ravel(sent["ctrl"][:n]), rtol=1e-12, atol=1e-15)


def test_over_can_the_criteria_match_within_the_pdo_resolution(tmp_path):
    path = _test(tmp_path, name="can", setup="can", extra='bus = "udp:"')
    code, summary = _summary(tmp_path, [path])
    assert code == 0, summary["reason"]
    _, local = run_in_process(load_test(_test(tmp_path, name="local")))
    for key in ("J1", "J2", "J4", "J7"):
        assert summary["criteria"][key] == pytest.approx(local[key], abs=0.2), key
    assert summary["criteria"]["J2_floor"] == pytest.approx(local["J2_floor"], abs=0.01)
    assert summary["sites"]["emulator"]["final_state"] == "stopped"
    assert summary["actuators"] == "HOLD"
    # the experimental site recorded the raw CAN frames of every cycle, and its floor
    from rths.analysis.recording import read_recording
    from rths.sites.recording.analyze import analyze

    rec = read_recording(Path(summary["run_dir"]))
    can = rec.sites["experimental"].streams["can"]
    steps = summary["loop"]["steps"]
    assert len(can["k"]) >= 4 * steps   # RPDO, SYNC, TPDO1, TPDO2 per step
    assert {0x080, 0x201, 0x181, 0x281} <= {int(i) for i in can["id"]}
    again = analyze(Path(summary["run_dir"]))["criteria"]
    assert again["J2"] == pytest.approx(summary["criteria"]["J2"], rel=1e-9)
    assert again["J2_floor"] == pytest.approx(summary["criteria"]["J2_floor"], rel=1e-12)


def test_a_refused_proposal_stops_the_test_before_any_motion(tmp_path):
    path = _test(tmp_path, name="refused", extra="stroke_m = 0.02")
    code, summary = _summary(tmp_path, [path])
    assert code == 1 and summary["state"] == "aborted"
    assert "refused" in summary["reason"] and "stroke_m" in summary["reason"] and "exceeds" in summary["reason"]
    assert summary["loop"] == {} and summary["accepted"]["experimental"]["state"] == "refused"
    assert not (Path(summary["run_dir"]) / "experimental.mcap").exists()   # nothing recorded: nothing ran


@pytest.mark.parametrize("victim", ["numerical", "experimental"])
def test_a_killed_site_ends_the_test_with_the_actuators_in_hold(tmp_path, victim):
    path = _test(tmp_path, name=f"kill-{victim}", duration=60, setup="can", extra='bus = "udp:"')
    runs = tmp_path / "runs"
    out = tmp_path / "summary.json"
    proc = subprocess.Popen([sys.executable, "-m", "rths", "run", str(path), "--runs-dir", str(runs),
                             "--json", str(out), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pids = _wait_running(runs)
        time.sleep(1.0)
        os.kill(pids[victim], signal.SIGKILL)
        t_kill = time.monotonic()
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stderr
    summary = json.loads(out.read_text())
    assert summary["state"] == "aborted" and "left" in summary["reason"] and victim in summary["reason"]
    if victim == "numerical":   # the experimental site saw it go and put its actuators in HOLD
        exp = summary["sites"]["experimental"]
        assert exp["final_state"] == "aborted" and summary["actuators"] == "HOLD"
    assert time.monotonic() - t_kill < 60
    assert "Traceback" not in stderr


def _wait_running(runs: Path, timeout: float = 300.0) -> dict:
    """The pids of a run once its numerical site reports steps (the test is moving)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        found = list(runs.glob("*/sites.json"))
        if found:
            run_dir = found[0].parent
            log = run_dir / "numerical.mcap"
            if log.exists() and log.stat().st_size > 20000:
                return json.loads(found[0].read_text())
        time.sleep(0.1)
    raise AssertionError("the run did not start")


def test_sites_started_by_hand_find_each_other(tmp_path):
    path = _test(tmp_path, name="byhand", duration=2)
    e, n = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    py = [sys.executable, "-m", "rths", "site"]
    sites = [subprocess.Popen(py + ["experimental", "--test", str(path), "--listen", e], stderr=subprocess.PIPE, text=True),
             subprocess.Popen(py + ["numerical", "--test", str(path), "--listen", n, "--connect", e],
                              stderr=subprocess.PIPE, text=True)]
    try:
        code, summary = _summary(tmp_path, [path, "--attach", "--connect", e, "--connect", n])
        assert code == 0 and summary["state"] == "completed" and summary["loop"]["steps"] == 2048
        assert [p.wait(30) for p in sites] == [0, 0]
    finally:
        for p in sites:
            if p.poll() is None:
                p.kill()


def test_bad_test_definitions_are_one_line_and_exit_2(tmp_path, rths_user_error):
    bad = tmp_path / "bad.toml"
    bad.write_text('[test]\nname = "x"\nrate_hz = 3\n[controller]\nname = "nope"\n'
                   '[experimental]\nsetup = "can"\nbus = "udp:ff15::1@1"\ncolour = 1\n')
    err = rths_user_error("run", "--check", str(bad))
    assert "test.rate_hz" in err and "controller.name" in err
    bad.write_text("[test\n")
    assert "not valid TOML" in rths_user_error("run", str(bad))
    assert "no such test definition" in rths_user_error("run", str(tmp_path / "missing.toml"))
    assert "directory" in rths_user_error("run", "--json", str(tmp_path), "--check")


MULTIRATE = """
[test]
name = "{name}"
mode = "{mode}"
duration_s = 3

[structure]
k_exp = 1.19e6

[controller]
name = "pi-lead"

[experimental]
setup = "emulated"

[link]
probes = 30
"""


def test_multi_rate_lockstep_over_zenoh_equals_the_in_process_run(tmp_path):
    """The default rates (the numerical site at 256 Hz, the lab at 1024 Hz with its MultiRate
    site) and operator splitting: across the sites in lockstep, the criteria of the same test in
    one process, to round-off."""
    path = tmp_path / "mr.toml"
    path.write_text(MULTIRATE.format(name="mr", mode="lockstep"))
    code, summary = _summary(tmp_path, [path])
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    assert summary["rates"]["numerical_hz"] == 256 and summary["rates"]["actuator_hz"] == 1024
    assert summary["loop"]["steps"] == 3 * 256 and summary["k_exp"]["N_per_m"] == 1.19e6
    _, local = run_in_process(load_test(path))
    for k, v in local.items():
        if isinstance(v, float):
            assert summary["criteria"][k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    track = summary["tracking"]   # the lab's own record, at its rate
    assert track["tracking_rate_hz"] == 1024 and 0 < track["J2"] < 20
    assert summary["timing"] is None and summary["realtime"]["numerical"]["policy"] == "SCHED_OTHER"


def test_multi_rate_real_time_says_its_rates_its_timing_and_its_scheduling(tmp_path, capsys):
    """The default real-time test: the lab's clock at 1024 Hz never waits for the network and
    the numerical site steps at 256 Hz; the run says both rates and why, whether its real time
    held (a verdict from its figures, whatever this machine's load makes of them), and what
    scheduling each site's loop got."""
    path = tmp_path / "mrrt.toml"
    path.write_text(MULTIRATE.format(name="mrrt", mode="realtime"))
    code, summary = _summary(tmp_path, [path])
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    out = capsys.readouterr().out
    assert "real time " + summary["timing"]["verdict"].upper() in out and "rates: numerical site 256 Hz, lab 1024 Hz" in out
    assert summary["loop"]["policy"] == "realtime" and summary["loop"]["steps"] == 3 * 256
    timing = summary["timing"]
    assert timing["verdict"] in ("held", "degraded", "lost") and timing["missed_percent"] >= 0
    assert summary["tracking"]["tracking_rate_hz"] == 1024
    assert {"numerical", "experimental"} <= set(summary["realtime"])
    for grant in summary["realtime"].values():
        assert grant["policy"] in ("SCHED_FIFO", "SCHED_OTHER") and grant["why"]
    assert (Path(summary["run_dir"]) / "timing.png").is_file()
