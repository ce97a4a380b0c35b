"""Several experimental sites in one test, as separate processes over zenoh on 127.0.0.1: two labs
in lockstep equal the same partition in one process, a refusal at any lab stops every site before
anything moves, a killed lab puts every lab's actuators in HOLD and the summary names it, and the
recordings merged by ``rths analyze`` give the live summary's criteria per interface."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rths.cli import main
from rths.config.definition import load_test
from rths.sites.distributed.inprocess import run_in_process

TWO = """
[test]
name = "{name}"
mode = "lockstep"
rate_hz = 1024
duration_s = {duration}

[controller]
name = "pi-lead"

[experimental.A]
interface = [1]
setup = "{setup_a}"
{extra_a}

[experimental.B]
interface = [2]
setup = "emulated"
seed = 3
{extra_b}
"""


def _test(tmp_path, name, *, duration=2, setup_a="emulated", extra_a="", extra_b=""):
    path = tmp_path / f"{name}.toml"
    path.write_text(TWO.format(name=name, duration=duration, setup_a=setup_a, extra_a=extra_a, extra_b=extra_b))
    return path


def _run(tmp_path, *args):
    out = tmp_path / "summary.json"
    code = main(["run", *map(str, args), "--runs-dir", str(tmp_path / "runs"), "--json", str(out), "--quiet"])
    return code, json.loads(out.read_text())


def _close(got: dict, want: dict, rel: float, abs_: float = 1e-12) -> None:
    for key, value in want.items():
        if isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=rel, abs=abs_), key


def test_two_labs_in_lockstep_equal_the_partition_in_one_process(tmp_path):
    path = _test(tmp_path, "two")
    code, summary = _run(tmp_path, path)
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    assert set(summary["sites"]) == {"numerical", "experimental.A", "experimental.B"}
    assert all(s["exit_code"] == 0 and s["final_state"] == "completed" for s in summary["sites"].values())
    assert summary["actuators"] == {"experimental.A": "HOLD", "experimental.B": "HOLD"}
    # the same actuators and decentralised controllers in one process: equal to round-off
    _, local = run_in_process(load_test(path))
    crit = summary["criteria"]
    _close(crit, local, 1e-9)
    assert set(crit["interfaces"]) == {"A", "B"}
    for lab in "AB":
        _close(crit["interfaces"][lab], local["interfaces"][lab], 1e-9)
    assert crit["J2"] == max(crit["interfaces"][lab]["J2"] for lab in "AB")   # the worst interface's
    loop = summary["loop"]
    assert loop["steps"] == 2 * 1024 and set(loop["sites"]) == {"experimental.A", "experimental.B"}
    # one MCAP per site; the analysis of the files gives the live criteria, per interface too
    from rths.sites.recording.analyze import analyze

    run_dir = Path(summary["run_dir"])
    assert all((run_dir / f"{site}.mcap").is_file() for site in summary["sites"])
    again = analyze(run_dir, plots_dir=run_dir)
    _close(again["criteria"], crit, 1e-9)
    for lab in "AB":
        _close(again["criteria"]["interfaces"][lab], crit["interfaces"][lab], 1e-9)
        assert (run_dir / f"tracking.{lab}.png").is_file()


def test_a_lab_that_refuses_stops_every_site_before_anything_moves(tmp_path):
    path = _test(tmp_path, "refused", extra_b="stroke_m = 0.02")
    code, summary = _run(tmp_path, path)
    assert code == 1 and summary["state"] == "aborted"
    assert "refused" in summary["reason"] and "experimental.B" in summary["reason"] and "stroke_m" in summary["reason"]
    assert summary["accepted"]["experimental.A"]["state"] == "accepted"
    assert summary["loop"] == {}
    # the sites that accepted opened their recordings: no step in any
    from rths.analysis.recording import read_site

    files = sorted(Path(summary["run_dir"]).glob("*.mcap"))
    assert [f.name for f in files] == ["experimental.A.mcap", "numerical.mcap"]
    for f in files:
        assert not {"daq", "trial"} & set(read_site(f).streams), f


def test_a_killed_lab_puts_every_labs_actuators_in_hold(tmp_path):
    path = _test(tmp_path, "kill", duration=60, setup_a="can", extra_a='bus = "udp:"')
    runs, out = tmp_path / "runs", tmp_path / "summary.json"
    proc = subprocess.Popen([sys.executable, "-m", "rths", "run", str(path), "--runs-dir", str(runs), "--json", str(out),
                             "--quiet", "--inject", "kill:experimental.B@2.0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stderr
    summary = json.loads(out.read_text())
    assert summary["state"] == "aborted" and "experimental.B" in summary["reason"], summary["reason"]
    inj = summary["inject"]
    assert inj["scenario"] == "kill:experimental.B" and inj["detection_s"] is not None and inj["detection_s"] < 2.0
    assert summary["actuators"]["experimental.A"] == "HOLD"          # the surviving lab held, then rested
    assert summary["rest"]["experimental.A"]["ramped"]
    assert summary["sites"]["experimental.B"]["exit_code"] == -signal.SIGKILL
    # what was recorded up to the fault reads back, the killed lab's file too
    from rths.analysis.recording import read_recording

    rec = read_recording(Path(summary["run_dir"]))
    steps = {site: int(s.streams["daq"]["k"].size) for site, s in rec.sites.items()}
    assert set(steps) == {"numerical", "experimental.A", "experimental.B"} and min(steps.values()) > 0, steps
    # (a killed site's recorder is its own process: it finishes the file, footer and all)
    assert "Traceback" not in stderr


def test_a_test_with_several_labs_names_the_lab_of_a_fault(tmp_path, capsys):
    path = _test(tmp_path, "names")
    for bad, needle in (("kill:experimental@1", "name the one it strikes (kill:experimental.A)"),
                        ("can:drop:C@1", "no lab 'C'"), ("can:drop:B@1", "emulated in process")):
        assert main(["run", str(path), "--inject", bad, "--runs-dir", str(tmp_path / "runs")]) == 2
        assert needle in capsys.readouterr().err


def _site(cmd, log, cwd):
    return subprocess.Popen([sys.executable, "-m", "rths", "site", *cmd], stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, cwd=cwd)


def test_labs_behind_firewalls_meet_at_a_router(tmp_path):
    """Every site connects out to `rths router` (no site listens), over mutual TLS with the test's
    certificates; the router enforces the test's access rules (lab A may publish its own
    measurements, not lab B's).  Sites started by hand and coordinated with --attach: the link
    check measures each lab's link through the router.  Then a whole run through it, in continuous
    testing (``--policy continuous`` with two labs)."""
    from rths.bus.security import certs_main, security_config, site_reads
    from rths.bus.zenoh import free_port, open_session

    certs_main(tmp_path / "certs", "routed", ["numerical", "experimental.A", "experimental.B", "coordinator", "router"])
    port = free_port()
    routed = f'[sites]\nrouter = ["tls/127.0.0.1:{port}"]\n[security]\ncerts = "certs"\n'
    path = _test(tmp_path, "routed", duration=1, extra_b=routed)
    router = subprocess.Popen([sys.executable, "-m", "rths", "router", "--listen", f"tls/127.0.0.1:{port}",
                               "--test", str(path)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    procs, sessions = [], []
    try:
        assert "access rules" in router.stderr.readline()
        reads = site_reads(["experimental.A", "experimental.B"])
        for cn in ("experimental-A", "numerical"):
            extra = security_config(tmp_path / "certs" / cn, "routed", site=cn, reads=reads, access=False)
            sessions.append(open_session([], [f"tls/127.0.0.1:{port}"], extra=extra, mode="client"))
        lab_a, numerical = sessions
        got = []
        subs = [numerical.declare_subscriber(f"rths/routed/experimental.{lab}/**", lambda s: got.append(str(s.key_expr)))
                for lab in "AB"]
        time.sleep(0.5)
        for _ in range(20):
            lab_a.put("rths/routed/experimental.A/daq", b"own")
            lab_a.put("rths/routed/experimental.B/daq", b"forged")
            time.sleep(0.02)
        time.sleep(0.5)
        for sub in subs:
            sub.undeclare()
        assert "rths/routed/experimental.A/daq" in got and "rths/routed/experimental.B/daq" not in got
        for session in sessions:
            session.close()
        sessions = []
        # by hand, in real time: two PI + lead labs make this partition unstable without any link
        rt = tmp_path / "routed-rt.toml"
        rt.write_text(path.read_text().replace('mode = "lockstep"', 'mode = "realtime"'))   # the same test id
        with open(tmp_path / "sites.log", "w") as log:
            procs = [_site(["numerical", "--test", str(rt)], log, tmp_path)]
            procs += [_site(["experimental", "--test", str(rt), "--name", lab], log, tmp_path) for lab in "AB"]
            code, summary = _run(tmp_path, rt, "--attach")
        assert code == 1 and "realtime refused" in summary["reason"], summary["reason"]
        assert "unstable even without the link" in summary["reason"] and "--policy continuous" in summary["reason"]
        link = summary["link"]["links"]
        assert set(link) == {"experimental.A", "experimental.B"} and all(v["n"] >= 100 for v in link.values())
        for p in procs:   # the coordinator's abort ends every site
            assert p.wait(60) == 1
        # a whole run through the router, every site started by rths run: continuous testing, the
        # policy that works here (each lab's predictor-corrector fills its own periods, simulation
        # time advances as both labs' measurements arrive, whatever the machine's load)
        code, summary = _run(tmp_path, rt, "--policy", "continuous", "--duration", "0.5")
        assert code == 0 and summary["state"] == "completed", summary["reason"]
        loop = summary["loop"]
        assert loop["policy"] == "continuous" and loop["steps"] == 512 and loop["slowdown"] >= 1.0
        assert all(v["outcome"] == "completed" and v["policy"] == "continuous" for v in loop["sites"].values())
        assert "tls/" in (Path(summary["run_dir"]) / "test.toml").read_text()
    finally:
        for session in sessions:
            session.close()
        for p in procs:
            if p.poll() is None:
                p.kill()
        router.send_signal(signal.SIGTERM)
        router.wait(10)
