"""Fault injection with real processes (``rths run --inject``): each scenario is detected, the run
ends in a clear state with a non-zero exit code when the fault ended the test, the actuators end in
HOLD (or, when the experimental site itself is dead, in FAULT_HOLD by their own watchdog), and
every site's MCAP file is read back up to the fault."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rths.analysis.recording import read_site

TEST = """
[test]
name = "{name}"
mode = "lockstep"
rate_hz = 1024
duration_s = 8

[controller]
name = "pi-lead"

[experimental]
setup = "can"
bus = "udp:"
"""

# scenario: (run states allowed, actuators' final state must start with one of these, detection bound s)
EXPECT = {
    "kill:numerical": ({"aborted"}, ("HOLD",), 2.0),
    "kill:experimental": ({"aborted"}, ("FAULT_HOLD",), 2.0),   # the device watchdog (1 s in lockstep)
    "kill:emulator": ({"aborted"}, ("unknown",), 3.0),          # heartbeat lost: the node is gone
    "stop:numerical": ({"aborted"}, ("HOLD",), 15.0),           # a frozen peer: link timeout / lease
    "can:silence": ({"aborted"}, ("HOLD",), 3.0),               # heartbeat timeout 0.5 s
    "can:reboot": ({"aborted"}, ("DISABLED", "HOLD"), 2.0),     # boot-up mid-test: it lost its state
    "cut:link": ({"aborted"}, ("HOLD",), 3.0),
    "diverge": ({"aborted", "void"}, ("HOLD",), 15.0),          # the energy indicator
    "kill:recorder": ({"aborted"}, ("HOLD",), 2.0),             # checked every 256 steps
    "stop:recorder": ({"aborted"}, ("HOLD",), 3.0),             # nothing written for 1 s
}


def _inject(tmp_path, scenario: str, at: float = 1.5):
    name = scenario.replace(":", "-")
    test = tmp_path / f"{name}.toml"
    test.write_text(TEST.format(name=name))
    out = tmp_path / "summary.json"
    proc = subprocess.run([sys.executable, "-m", "rths", "run", str(test), "--inject", f"{scenario}@{at}",
                           "--runs-dir", str(tmp_path / "runs"), "--json", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    return proc, json.loads(out.read_text())


def _check_recordings(summary: dict, cut_short: str | None = None) -> None:
    """Every site's file read back; ``cut_short``: the site whose recorder was killed, whose file
    holds only the chunks written before the kill (how many depends on the machine's speed)."""
    run_dir = Path(summary["run_dir"])
    for site in ("numerical", "experimental"):
        path = run_dir / f"{site}.mcap"
        if not path.exists():
            continue
        rec = read_site(path)              # a killed site's file: every complete chunk recovered
        k = rec.stream("daq")["k"]
        assert k.size > (0 if site == cut_short else 100), f"{site}: {rec.notes}"
    for log in run_dir.glob("*.log"):
        assert "Traceback" not in log.read_text(), log


@pytest.mark.slow
@pytest.mark.parametrize("scenario", sorted(EXPECT))
def test_an_injected_fault_is_detected_and_the_actuators_end_held(tmp_path, scenario):
    states, actuators, bound = EXPECT[scenario]
    proc, s = _inject(tmp_path, scenario)
    assert "Traceback" not in proc.stderr, proc.stderr
    inj = s["inject"]
    assert inj["error"] is None and inj["injected_at_s"] is not None, inj
    assert s["state"] in states, (s["state"], s["reason"])
    assert proc.returncode == 1                       # the fault ended the test
    assert inj["detection_s"] is not None and inj["detection_s"] < bound, inj
    assert s["actuators"] is not None and s["actuators"].startswith(actuators), s["actuators"]
    if scenario == "kill:numerical":   # it sent no report: the loop's figures are the lab's
        assert s["loop"]["steps"] > 0 and s["loop"]["steps_by"] == "experimental", s["loop"]
        assert f"steps {s['loop']['steps']} (as the experimental site ran them)" in proc.stdout
    _check_recordings(s, cut_short="experimental" if scenario == "kill:recorder" else None)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["can:corrupt", "can:flood", "spike:link", "can:drop"])
def test_wire_faults_never_crash_a_site(tmp_path, scenario):
    """Malformed, unknown and flooding frames, lost TPDOs and a stalled link: counted and ignored,
    or the test stops cleanly with HOLD; never a traceback, and the exit code says which."""
    proc, s = _inject(tmp_path, scenario)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert s["inject"]["error"] is None, s["inject"]
    assert (proc.returncode == 0) == (s["state"] == "completed")
    assert s["actuators"] is not None and s["actuators"].startswith("HOLD")
    _check_recordings(s)
