"""The MR damper lab behind CAN: the actuator's CiA 408 node and the damper's current-driver node
on one bus (real frames through python-can: ``virtual:`` in process, ``udp:`` between processes),
driven by the semi-active building RTHS, against the same test run in process."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import rths.experiments.mr_damper as mr
from rths.emulator.host import HostConfig, load_host_config, stop_process
from rths.sites.lab.can_setup import open_can_setup
from rths.structures.ground_motion import GroundMotion, elcentro

DT = 1 / mr.RATE_HZ
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: One LSB of the large-scale setup's 18-bit displacement channel (+/-10 V at 20 mm/V): 1.526 um.
LSB_X = 0.4 / 2 ** 18


def _short_elcentro(seconds):
    gm = elcentro()
    return GroundMotion(gm.dt, gm.accel[: int(seconds / gm.dt)], "elcentro-short").scaled(0.4)


@pytest.fixture(scope="module")
def model():
    """The actuator model identified at 1 A (20 s), shared with the other MR damper tests."""
    return mr.identify_damper_actuator(DT, 1.0, duration_s=20.0)


def _controller(model):
    return mr.design_actuator_controller("model-based-fffb", DT, model=model)


def test_host_config_of_the_damper_lab_names_the_field():
    cfg = HostConfig.model_validate({"plant": "mr_damper", "sample_rate": 1024})
    assert cfg.device_ids() == [1, 2]
    assert cfg.nodes[0].stroke == mr.DAMPER_LIMITS.stroke and cfg.nodes[0].noise_force == mr.NOISE_RMS_F
    assert load_host_config(EXAMPLES / "emulator_mr_damper.toml") == mr.damper_host_config()
    for bad, field in (({"plant": "mr_damper", "damper": {"node_id": 1}}, "damper.node_id"),
                       ({"damper": {}}, "damper: only"),
                       ({"plant": "mr_damper", "nodes": [{"node_id": 1}, {"node_id": 3}]}, "one actuator node"),
                       ({"plant": "mr_damper", "damper": {"rated_current": 3.0, "setpoint_range": 2.0}},
                        "setpoint_range")):
        with pytest.raises(ValueError, match=field):
            HostConfig.model_validate(bad)


def test_auxiliary_without_a_driver_is_a_clear_error(bus_url):
    with open_can_setup(bus_url("virtual")) as setup:   # one benchmark actuator node, no driver
        assert setup.driver is None and setup.current is None
        with pytest.raises(ValueError, match="no device.*mr_damper"):
            setup.auxiliary([1.0])
        with pytest.raises(ValueError, match="no damper current"):
            mr.MRDamperSite(mr.design_actuator_controller("none", 1 / 4096), setup)


@pytest.mark.parametrize("transport", ["virtual", "udp", pytest.param("vcan", marks=pytest.mark.vcan)])
def test_driver_node_takes_the_setpoint_on_the_sync_and_reports_the_current(bus_url, transport):
    # the emulator host in a thread of this process on its own bus instance: the frames still
    # cross the real transport (udp: multicast on ff11::, vcan: the kernel's SocketCAN)
    with mr.open_damper_can_setup(bus_url(transport), in_process=True) as setup:
        host, drv = setup.emulator_host, setup.driver
        assert setup.master.all_ids == [1, 2] and drv.parameters() == pytest.approx((0.025, 2.5, 5.0))
        setup.auxiliary([2.0])
        setup.command(0.0)
        assert host.transfer_system.current_command == 0.0      # the RPDO waits for the SYNC
        setup.measure()
        assert host.transfer_system.current_command == 2.0
        # one sample of the first-order rise, reported in mA, of the same cycle
        assert setup.current == pytest.approx(2.0 * (1 - np.exp(-DT / 0.025)), abs=5e-4)
        for _ in range(300):
            setup.auxiliary([2.0])
            setup.step(0.0)
        assert setup.current == pytest.approx(2.0, abs=1e-3) and not setup.void
        with pytest.raises(ValueError, match="one auxiliary command"):
            setup.auxiliary([1.0, 2.0])
        setup.reset()                                            # the driver's fail-safe: 0 A
        assert host.transfer_system.current == 0.0 and host.driver.setpoint == 0.0


def test_building_over_can_equals_the_in_process_run(bus_url, model):
    """Clipped-optimal control, 5 s of El Centro x0.4, in process and over the wire.

    The wire rounds the actuator set-point to 1 nm, the measured displacement to 1 nm, the force
    to 1 mN and the current set-point to 1 mA; clipped-optimal sends 0 or 2.5 A, exact in mA.
    The converters are the same (the host builds the chain of ``damper_setup`` from the same
    seed), so the runs differ only where a 0.5 nm rounding moves an 18-bit converter reading
    across a code: then one sample's command or reading differs by one LSB, 1.526 um.  The
    actuator's response to a one-sample pulse of one LSB is below one LSB (its DC gain is 1 and
    the pulse lasts 1 ms against its 8 ms lag), and the floors' response to the resulting force
    pulse is smaller still, so every displacement must agree to one LSB (1.526 um; the measured
    one to that plus the 0.5 nm the TPDO rounds it by).
    """
    gm = _short_elcentro(5.0)
    local = mr.run_building(gm, "clipped_optimal", controller=_controller(model), seed=0)
    with mr.open_damper_can_setup(bus_url("virtual"), mr.damper_host_config(seed=0)) as setup:
        wire = mr.run_building(gm, "clipped_optimal", controller=_controller(model), setup=setup)
    assert not wire.void and wire.x.shape == local.x.shape
    assert np.all(np.isin(wire.current_command, (0.0, 2.5)))
    # one converter LSB, plus the wire's own 0.5 nm rounding of the reading
    assert np.abs(wire.xm - local.xm).max() <= LSB_X + 0.5e-9 + 1e-12
    assert np.abs(wire.x - local.x).max() < LSB_X
    np.testing.assert_allclose(wire.metrics["peak_drift_m"], local.metrics["peak_drift_m"], rtol=1e-4)
    # the actual current over the wire is the emulator's to its 1 mA resolution
    assert np.abs(wire.current - local.current).max() <= 0.5e-3 + 1e-9


def test_shaped_law_over_can_agrees_on_the_peak_drifts(bus_url, model):
    """With command shaping the set-points are continuous and the wire rounds them to 1 mA; the
    clipping decision under them is discontinuous, so once a switching instant falls within that
    rounding the two runs take different one-step decisions and their histories part by a
    fraction of a millimetre.  The peak drifts still agree to 1 %."""
    gm = _short_elcentro(5.0)
    local = mr.run_building(gm, "clipped_optimal_shaped", controller=_controller(model), seed=0)
    with mr.open_damper_can_setup(bus_url("virtual"), mr.damper_host_config(seed=0)) as setup:
        wire = mr.run_building(gm, "clipped_optimal_shaped", controller=_controller(model), setup=setup)
    assert not wire.void
    assert np.abs(wire.current_command).max() == pytest.approx(5.0)   # over-/back-driving on the wire
    np.testing.assert_allclose(wire.metrics["peak_drift_m"], local.metrics["peak_drift_m"], rtol=0.01)


def _run_until(setup, model, on_step, seconds=2.0):
    gm = _short_elcentro(seconds)
    return mr.run_building(gm, "clipped_optimal", controller=_controller(model), setup=setup,
                           progress=lambda k, n: on_step(k))


def test_a_driver_that_goes_silent_voids_the_run_naming_it(bus_url, model):
    cfg = mr.damper_host_config()
    with mr.open_damper_can_setup(bus_url("virtual"), cfg, heartbeat_timeout=0.3) as setup:
        host = setup.emulator_host
        res = _run_until(setup, model, lambda k: host.power_off(2) if k >= 400 else None)
    assert res.void and "node 2" in res.void_reason and "silent" in res.void_reason
    assert 400 <= res.x.shape[0] < 500
    assert host.transfer_system.current_command == 0.0   # no power: the coil current decays


def test_a_driver_fault_voids_the_run_naming_it(bus_url, model):
    cfg = mr.damper_host_config().model_copy(deep=True)
    cfg.damper.rpdo_timeout_ms = 20     # the driver's set-point watchdog
    with mr.open_damper_can_setup(bus_url("virtual"), cfg) as setup:
        res = _run_until(setup, model, lambda k: time.sleep(0.1) if 300 <= k < 320 else None)
    assert res.void and "node 2: EMCY 0x8250" in res.void_reason


def test_emulator_process_serves_the_example_config_and_a_killed_driver_voids_the_run(bus_url, model):
    """``rths emulator --config examples/emulator_mr_damper.toml`` as its own process on a udp:
    bus; SIGUSR2 powers its driver node off (the fault injection of a dead driver)."""
    url = bus_url("udp")
    path = EXAMPLES / "emulator_mr_damper.toml"
    proc = subprocess.Popen([sys.executable, "-m", "rths", "emulator", "--bus", url, "--config", str(path)],
                            stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        with open_can_setup(url, config=path, spawn_emulator=False, replica=True, heartbeat_timeout=0.3) as setup:
            assert setup.driver is not None and setup.driver.node_id == 2
            res = _run_until(setup, model, lambda k: os.kill(proc.pid, signal.SIGUSR2) if k == 600 else None)
    finally:
        stop_process(proc)
    assert "nodes [1, 2]" in proc.stderr.read()
    assert res.void and "node 2" in res.void_reason, res.void_reason
    assert res.x.shape[0] > 600


def test_the_can_test_definition_runs_through_run_definition(bus_url):
    import tomllib

    from rths.errors import UserError

    definition = tomllib.loads((EXAMPLES / "mr_damper_building_can.toml").read_text())
    assert definition["experimental"]["setup"] == "can"
    definition["test"].update(duration_s=1.5)
    definition["identification"].update(duration_s=20.0)
    definition["experimental"].update(bus=bus_url("virtual"))   # the emulator host in a thread
    out = mr.run_definition(definition)
    assert out["setup"] == "can" and out["bus"].startswith("virtual") and not out["metrics"]["void"]
    definition["experimental"].update(setup="wire")
    with pytest.raises(UserError, match='setup = "emulated".*"can"'):
        mr.run_definition(definition)
    definition["experimental"].update(setup="can", bus="tcp:1")
    with pytest.raises(UserError, match=r"\[experimental\] bus"):
        mr.run_definition(definition)
