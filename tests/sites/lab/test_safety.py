"""The experimental site's interlocks: targets and forces checked before anything moves, the energy
indicator in the loop, the ramp to rest, the device watchdog; and, with real processes, a run made
unstable on purpose stopped by the energy indicator before the stroke limit."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rths.analysis.energy import EnergyIndicator
from rths.config.definition import parse_test
from rths.controllers.base import CONTROLLERS
from rths.emulator import BENCHMARK_PARAMS
from rths.emulator.limits import Limits
from rths.emulator.setup import benchmark_setup
from rths.errors import UserError
from rths.sites.lab.faults import DelayedCommand, parse_injection
from rths.sites.lab.safety import SafetySupervisor, device_watchdog_ms, soft_stop
from rths.sites.loop.hybrid import TargetLimits
from rths.sites.loop.local import LocalSite

DT = 1 / 1024


def _local(controller="none"):
    setup = benchmark_setup(params=BENCHMARK_PARAMS, dt=DT, seed=0, noise=False, limits=Limits(7e-3, 0.3, 8900.0))
    return LocalSite(CONTROLLERS[controller](DT), setup)


def test_a_target_beyond_the_stroke_never_reaches_the_actuator():
    site = SafetySupervisor(_local(), TargetLimits(displacement=7e-3))
    site.reset()
    site.set_trial(0, 1e-3, 0.0, 0.0)
    site.get_daq(0)
    x_before = site.setup.true_x
    site.set_trial(1, 8e-3, 0.0, 0.0)
    xm, fm = site.get_daq(1)
    assert site.void and site.trip_kind == "target" and "|x_d| = 0.008" in site.void_reason
    assert site.setup.true_x == x_before            # the physics did not run a step
    site.set_trial(2, 0.0, 0.0, 0.0)                # nothing after a trip
    assert site.get_daq(2) == (xm, fm) and site.setup.true_x == x_before


def test_velocity_and_increment_limits_name_the_quantity():
    site = SafetySupervisor(_local(), TargetLimits(displacement=7e-3, velocity=0.3, increment=1e-4))
    site.reset()
    site.set_trial(0, 0.0, 0.5, 0.0)
    assert "|v_d| = 0.5 m/s" in site.void_reason
    site = SafetySupervisor(_local(), TargetLimits(displacement=7e-3, increment=1e-4))
    site.reset()
    site.set_trial(0, 0.0, 0.0, 0.0)
    site.get_daq(0)
    site.set_trial(1, 2e-4, 0.0, 0.0)
    assert "increment 0.0002 m" in site.void_reason


def test_the_measured_force_stops_the_test_below_the_device_limit():
    site = SafetySupervisor(_local(), TargetLimits(displacement=7e-3, force=1000.0))
    site.reset()
    k = 0
    while not site.void and k < 2000:   # ramp to 2 mm: the 1.19e6 N/m specimen passes 1000 N at 0.84 mm
        site.set_trial(k, min(2e-3, k * 1e-5), 0.0, 0.0)
        site.get_daq(k)
        k += 1
    assert site.trip_kind == "force" and "limit 1000 N" in site.void_reason
    assert abs(site.setup.true_f) < 1100.0


def test_the_energy_indicator_fires_on_a_delayed_loop_on_a_stiffness():
    """A pure delay on a stiffness creates pi k X^2 sin(omega tau) per cycle: with the actuator
    itself lagging 25 ms and 25 ms more of command delay, eta = pi/2 sin(omega tau) is about 0.8
    at 3 Hz, far above the 0.2 threshold; a trial the actuator follows promptly stays below it."""
    def run(controller) -> SafetySupervisor:
        local = _local("none")
        if controller is not None:
            local.controller = controller(local.controller)
        site = SafetySupervisor(local, TargetLimits(displacement=7e-3), EnergyIndicator(DT, threshold=0.2))
        site.reset()
        for k in range(3 * 1024):
            site.set_trial(k, 2e-3 * math.sin(2 * math.pi * 3.0 * k * DT), 0.0, 0.0)
            site.get_daq(k)
            if site.void:
                break
        return site

    delayed = run(lambda c: DelayedCommand(c, round(0.025 / DT)))
    assert delayed.trip_kind == "energy" and "energy stability indicator" in delayed.void_reason
    tau = 0.025 + 0.025   # the benchmark plant's phase delay at low frequency is about 25 ms
    assert delayed.energy.loss_factor > 0.5 * (math.pi / 2) * math.sin(2 * math.pi * 3.0 * tau)
    assert not delayed.setup.void   # before any device limit


def test_the_ramp_to_rest_is_bounded_in_velocity_and_ends_at_rest():
    site = SafetySupervisor(_local(), TargetLimits(displacement=7e-3))
    site.reset()
    for k in range(400):
        site.set_trial(k, 3e-3, 0.0, 0.0)
        site.get_daq(k)
    sent = []
    step = site.setup.step
    site.setup.step = lambda u: (sent.append(u), step(u))[1]
    state, ramp = soft_stop(site, velocity=0.01, dt=DT)
    assert state == "HOLD" and ramp.ramped
    assert ramp.steps == math.ceil(3e-3 / (0.01 * DT))               # 3 mm at 10 mm/s, one set-point a period
    assert np.max(np.abs(np.diff([3e-3] + sent))) <= 0.01 * DT * (1 + 1e-9)
    assert abs(site.setup.true_x) < 2e-5                             # at rest


def test_no_ramp_after_a_device_fault():
    local = _local()
    site = SafetySupervisor(local, TargetLimits(displacement=1.0))
    site.reset()
    site.set_trial(0, 0.0, 0.0, 0.0)
    site.get_daq(0)
    local.setup.void, local.setup.void_reason = True, "void: stroke"   # as a device limit leaves it
    state, ramp = soft_stop(site, dt=DT)
    assert not ramp.ramped and "FAULT_HOLD" in ramp.why_not


def test_device_watchdog_rule():
    assert device_watchdog_ms(1 / 1024, True) == 50          # 20 periods is 19.5 ms: the 50 ms floor
    assert device_watchdog_ms(1 / 100, True) == 200          # 20 periods
    assert device_watchdog_ms(1 / 1024, False) == 1000       # lockstep
    assert device_watchdog_ms(1 / 1024, True, 30) == 30


def test_safety_and_security_fields_are_checked():
    with pytest.raises(UserError, match="safety.energy_threshold"):
        parse_test({"safety": {"energy_threshold": -1}})
    with pytest.raises(UserError, match="safety.colour: unknown field"):
        parse_test({"safety": {"colour": 1}})
    assert parse_test({"security": {"certs": "c"}}).security.certs == "c"


@pytest.mark.parametrize("text, message", [
    ("kill:numerical", "give the time too"), ("boom@1", "unknown scenario"), ("kill:numerical@x", "not a number"),
    ("diverge@-1", ">= 0"), ("kill:wan@1", "unknown scenario"), ("kill:numerical@2/5ms", "only cut:link and spike:link"),
    ("spike:link@2/fast", "not a positive time"), ("spike:link@2/-3ms", "not a positive time")])
def test_bad_injections_are_one_line(text, message):
    with pytest.raises(UserError, match=message):
        parse_injection(text)


def test_a_link_fault_takes_a_duration():
    assert parse_injection("spike:link@30/20ms").duration_s == pytest.approx(0.020)
    assert parse_injection("cut:link@30/1.5s").duration_s == pytest.approx(1.5)
    assert parse_injection("spike:link@30").duration_s is None and parse_injection("spike:link@30").at_s == 30.0


# ---------------------------------------------------------------------------------------------
# a real distributed run made unstable on purpose
# ---------------------------------------------------------------------------------------------
DIVERGING = """
[test]
name = "{name}"
mode = "lockstep"
rate_hz = 1024
duration_s = 30

[controller]
name = "none"      # 20-25 ms of uncompensated plant delay: negative damping, the loop diverges

[experimental]
setup = "can"
bus = "udp:"

[safety]
energy = {energy}
"""


def _run(tmp_path, name, energy: bool):
    test = tmp_path / f"{name}.toml"
    test.write_text(DIVERGING.format(name=name, energy="true" if energy else "false"))
    out = tmp_path / f"{name}.json"
    proc = subprocess.run([sys.executable, "-m", "rths", "run", str(test), "--runs-dir", str(tmp_path / "runs"),
                           "--json", str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    return proc, json.loads(out.read_text())


@pytest.mark.slow
def test_on_the_benchmark_the_energy_indicator_stops_a_diverging_run_before_the_stroke_limit(tmp_path):
    from rths.analysis.recording import read_site

    proc, s = _run(tmp_path, "diverge-on", energy=True)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert s["state"] == "aborted" and "energy stability indicator" in s["reason"]
    assert s["actuators"] == "HOLD" and s["rest"]["ramped"] and abs(s["rest"]["final_m"][0]) < 0.5e-3
    fired = s["energy"]["fired_at"]
    daq = read_site(Path(s["run_dir"]) / "experimental.mcap").stream("daq")
    assert np.max(np.abs(daq["xm"])) < 7e-3 and daq["k"][-1] >= fired   # recorded up to the stop, within stroke
    # the same run without the indicator goes on until the stroke stops it, later: the site's
    # target check (a target beyond the stroke never leaves) or the node's own stroke limit
    proc, s = _run(tmp_path, "diverge-off", energy=False)
    assert proc.returncode == 1 and s["state"] in ("void", "aborted")
    assert "stroke" in s["reason"] or "target rejected" in s["reason"], s["reason"]
    assert s["loop"]["steps"] > fired
