"""The CAN master and CanSetup: lockstep equivalence with the in-process setup, faults with real
processes, heartbeat loss, real-time mode, bus logging (BLF) and replay."""

import os
import signal
import time

import numpy as np
import pytest

from rths.bus.can import BusRecorder, open_bus, replay
from rths.bus.canopen_master import CanMaster
from rths.bus.canopen_proto import Emcy, Obj, ObjectStore, PdoCodec, eds_path
from rths.emulator import benchmark_setup
from rths.emulator.host import spawn_emulator, stop_process
from rths.emulator.sensors import DISPLACEMENT_M_PER_V, FORCE_N_PER_V
from rths.errors import LinkSilentError
from rths.sites.lab.can_setup import open_can_setup

LSB_X = 2 * 3.8 * DISPLACEMENT_M_PER_V / 2**18
LSB_F = 2 * 3.8 * FORCE_N_PER_V / 2**18


ALL = ["virtual", "udp", pytest.param("vcan", marks=pytest.mark.vcan)]


def _slack(kind: str, thread: bool = False) -> dict:
    """Under qemu (vcan) the guest is emulated (TCG) and slow: wider heartbeat and boot margins;
    ``thread``: on vcan run the emulator in a thread of this process (frames still cross vcan0),
    saving a slow process start under emulation where process separation is not the point."""
    if kind != "vcan":
        return {}
    return {"heartbeat_timeout": 3.0, "boot_timeout": 120.0, "in_process": thread or None}
PROCESSES = ["udp", pytest.param("vcan", marks=pytest.mark.vcan)]


@pytest.mark.parametrize("kind", ALL)
def test_lockstep_can_setup_equals_the_in_process_setup(kind, bus_url):
    """Same seed, same noise: every sample agrees within one converter LSB."""
    n = 1500
    t = np.arange(n) / 4096
    ctrl = 3e-3 * np.sin(2 * np.pi * 3.61 * t) + 1e-3 * np.sin(2 * np.pi * 16.0 * t)
    ref = benchmark_setup(seed=7)
    expect = np.array([ref.step(u) for u in ctrl])
    with open_can_setup(bus_url(kind), seed=7, **_slack(kind)) as setup:
        got = np.array([setup.step(u) for u in ctrl])
        assert not setup.void and setup.void_reason is None
        setup.reset()                      # the physics and the noise restart
        again = np.array([setup.step(u) for u in ctrl[:200]])
    for out in (got, np.vstack([again, got[200:]])):
        dx, df = np.abs(out[:, 0] - expect[:, 0]), np.abs(out[:, 1] - expect[:, 1])
        assert dx.max() <= LSB_X + 1e-9 and df.max() <= LSB_F + 1e-3
        assert np.mean(dx > 1e-9) < 0.01   # a D/A code flips only where the nm rounding crosses one
    assert np.std(expect[:, 0]) > 1e-3


@pytest.mark.parametrize("kind", ALL)
def test_exceeding_the_stroke_gives_fault_hold_and_emcy(kind, bus_url):
    with open_can_setup(bus_url(kind), noise=False, **_slack(kind, thread=True)) as setup:
        for k in range(4096):
            setup.step(min(k * 5e-6, 12e-3))   # a ramp beyond the 7 mm stroke
            if setup.void:
                break
        assert setup.void and "0xFF01" in setup.void_reason and "stroke" in setup.void_reason
        codes = [e.code for _, e, _ in setup.emcy]
        assert 0xFF01 in codes
        state = setup.master.sdo_read(1, Obj.STATUS_WORD) >> 12
        assert state == 6  # FAULT_HOLD
        x_hold = setup.step(0.0)[0]
        assert 6.9e-3 < x_hold < 7.2e-3   # holds where it stopped, ignores the set-point
        setup.reset()
        assert not setup.void and abs(setup.step(0.0)[0]) < 1e-6


@pytest.mark.parametrize("kind", ALL)
def test_missing_setpoints_trip_the_rpdo_watchdog(kind, bus_url):
    with open_can_setup(bus_url(kind), **_slack(kind, thread=True)) as setup:
        m = setup.master
        m.halt()
        m.sdo_write(1, Obj.RPDO1_EVENT_TIMER, 500 if kind == "vcan" else 30)   # ms
        m.start()
        for _ in range(20):
            setup.step(0.0)
        assert not setup.void
        emcy = _wait_for_emcy(m.bus, 0x81, 5.0)       # stop sending set-points
        assert emcy.code == 0x8250
        assert m.sdo_read(1, Obj.STATUS_WORD) >> 12 == 6   # FAULT_HOLD


def _wait_for_emcy(bus, cob, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = bus.recv(0.05)
        if msg is not None and msg.arbitration_id == cob:
            return Emcy.decode(bytes(msg.data))
    raise AssertionError("no EMCY")


@pytest.mark.parametrize("kind", PROCESSES)
def test_killed_emulator_aborts_the_master_on_heartbeat_loss(kind, bus_url):
    url = bus_url(kind)
    with open_can_setup(url, heartbeat_timeout=1.0 if kind == "vcan" else 0.3, boot_timeout=120.0) as setup:
        proc = setup.emulator_process
        for _ in range(10):
            setup.step(0.0)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        t0 = time.monotonic()
        with pytest.raises(LinkSilentError, match="node 1 is silent"):
            for _ in range(10000):
                setup.step(0.0)
        assert time.monotonic() - t0 < (5.0 if kind == "vcan" else 2.0)


def test_sigterm_sends_final_emcy_and_stopped_heartbeat(bus_url):
    url = bus_url("udp")
    with open_bus(url) as bus:
        proc, _ = spawn_emulator(url)
        try:
            master = CanMaster(bus, [1])
            master.wait_for_nodes(30)
            master.close()
            proc.send_signal(signal.SIGTERM)
            frames = []
            end = time.monotonic() + 10
            while (time.monotonic() < end and proc.poll() is None) or len(frames) < 2:
                msg = bus.recv(0.1)
                if msg is not None and msg.arbitration_id in (0x81, 0x701):
                    frames.append((msg.arbitration_id, bytes(msg.data)))
                if time.monotonic() > end:
                    break
        finally:
            code = stop_process(proc)
    assert code == 0
    assert (0x701, b"\x04") in frames
    assert any(cob == 0x81 and Emcy.decode(d).code == 0xFF10 for cob, d in frames)


def test_clean_stop_of_an_in_process_host_is_noticed(bus_url):
    with open_can_setup(bus_url("virtual")) as setup:
        setup.step(0.0)
        setup.emulator_host.stop()
        with pytest.raises(LinkSilentError, match="left OPERATIONAL"):
            for _ in range(1000):
                setup.step(0.0)


def test_three_nodes_in_lockstep_over_udp(bus_url):
    config = {"noise": False, "nodes": [{"node_id": 2}, {"node_id": 4}, {"node_id": 6}]}
    with open_can_setup(bus_url("udp"), config=config) as setup:
        for _ in range(50):
            x, f = setup.step(np.array([1e-3, -1e-3, 0.0]))
        assert x.shape == (3,) and x[0] > 0 > x[1] and abs(x[2]) < 1e-6


@pytest.mark.parametrize("kind", ["udp"])
def test_real_time_mode_follows_the_clock(kind, bus_url):
    """The hybrid loop's Periodic clock over CAN, both ways of waiting: spinning and polling (the
    default, for a dedicated machine), and sleeping and blocking (a shared machine).  How many
    cycles make it depends on the machine's load, so the counts are only checked for consistency
    and for a loop that ran at all."""
    from rths.controllers.basic import NoCompensation
    from rths.sites.loop.hybrid import Periodic, run_hybrid
    from rths.sites.loop.local import LocalSite
    from rths.structures.substructure import PrescribedTrajectory

    period = 1 / 1024
    config = {"noise": False, "samples_per_sync": 4}      # 4096 Hz physics, SYNC at 1024 Hz
    target = PrescribedTrajectory(np.full(400, 1e-3), period)
    runs = []
    # a loaded machine can stall a process for a while: only the figures are under test here
    with open_can_setup(bus_url(kind), config=config, heartbeat_timeout=5.0) as setup:
        for node in setup.master.nodes.values():    # an SDO answer can wait behind a stalled process
            node.sdo.RESPONSE_TIMEOUT = 5.0
        site = LocalSite(NoCompensation(period), setup)
        runs.append(run_hybrid(target, site, Periodic(period)))
        setup.poll_tpdos = False
        runs.append(run_hybrid(target, site, Periodic(period, spin=300e-6)))
        assert setup.master.sdo_read(1, Obj.CYCLE_PERIOD) == round(period * 1e6)   # declared
        setup.reset()
        period_after = setup.master.sdo_read(1, Obj.CYCLE_PERIOD)
    assert period_after == 0     # back to lockstep: the emulator blocks again
    for run in runs:
        timing = run.timing
        assert run.steps == 400 and not run.void
        assert timing.missed == timing.skipped_ticks + np.count_nonzero(
            (timing.lateness > period / 4) | timing.late_daq)
        assert np.all(timing.late_daq == ~np.isfinite(timing.latency))
        assert np.count_nonzero(np.isfinite(timing.latency)) > 10   # a loaded machine makes most late
        fresh = run.xm[1:][~timing.late_daq[:-1]]    # measurements that arrived in their cycle
        assert np.median(fresh[-50:]) == pytest.approx(1.0075e-3, rel=0.05)   # DC gain of the plant, Silva et al. 2020
        summary = timing.summary()
        assert set(summary["latency_us"]) == {"p50", "p99", "max"} and summary["steps"] == 400


def test_the_host_polls_only_around_a_declared_sync():
    """The polling window: ``spin`` either side of the SYNC expected one declared period
    (0x1006) after the last one."""
    from rths.emulator.host import EmulatorHost

    now = [100.0]
    with open_bus("virtual:spin") as bus:
        host = EmulatorHost(bus, clock=lambda: now[0], spin=300e-6)
        store = host.nodes[0].store.values
        assert host._wait() == 0.02                          # lockstep: block
        store[Obj.CYCLE_PERIOD] = 1000                       # 1 ms declared
        host._sync(now[0])
        now[0] += 200e-6
        assert host._wait() == pytest.approx(500e-6)         # block until 300 us before the SYNC
        now[0] += 600e-6
        assert host._wait() == 0.0                           # inside the window: poll
        now[0] += 450e-6
        assert host._wait() == 0.0                           # 250 us late: still polling
        now[0] += 100e-6
        assert host._wait() == pytest.approx(1e-3)           # 350 us late: block (master stalled)
        store[Obj.CYCLE_PERIOD] = 0
        assert host._wait() == 0.02


def test_bus_log_blf_replays_the_recorded_tpdos(tmp_path, bus_url):
    url = bus_url("virtual")
    path = tmp_path / "run.blf"
    with BusRecorder(url, path):
        with open_can_setup(url, seed=3) as setup:
            measured = [setup.step(2e-3 * np.sin(k / 50)) for k in range(300)]
    assert path.stat().st_size > 0
    codec = PdoCodec.from_od(ObjectStore(eds_path(), 1).od, 0x1A00)
    with open_bus(url) as out, open_bus(url) as listener:
        replayed = list(replay(path, out, timestamps=True, gap=0.0))
        heard = []
        while (msg := listener.recv(0.2)) is not None:
            heard.append(msg)
    positions = [codec.unpack(m.data)[0] * 1e-9 for m in replayed if m.arbitration_id == 0x181]
    counters = [codec.unpack(m.data)[1] for m in replayed if m.arbitration_id == 0x181]
    # the last 300 TPDO1 of the log are the run (reset() starts the cycle counter at 1)
    assert counters[-300:] == list(range(1, 301))
    np.testing.assert_allclose(positions[-300:], [x for x, _ in measured], atol=1e-12)
    assert [m.arbitration_id for m in heard] == [m.arbitration_id for m in replayed]
    assert {0x000, 0x080, 0x201, 0x181, 0x281, 0x601, 0x581, 0x701} <= {m.arbitration_id for m in replayed}


@pytest.mark.parametrize("kind", ALL)
def test_closed_loop_spool_the_host_closes_the_loop_on_a_shake_table(kind, bus_url):
    """Spool mode: the master sends valve commands v = kp (r - x); the loop reaches its static
    closed form x = kp k_l g' r / (k + kp k_l) with k_l = a1b0 / (b2 a3) (here g' = 1: no command gain
    in the host's own loop)."""
    from rths.emulator.transfer_system import BENCHMARK_PARAMS as P

    config = {"noise": False, "samples_per_sync": 16,
              "nodes": [{"node_id": 5, "control_mode": "closed_loop_spool", "shake_table": True}]}
    with open_can_setup(bus_url(kind), config=config, **_slack(kind, thread=True)) as setup:
        m = setup.master
        assert m.sdo_read(5, Obj.CONTROL_MODE) == 2
        r, kp, x = 1e-3, 0.5, 0.0
        for _ in range(400):
            x, f, status = m.cycle([kp * (r - x)], valve=True)
            x = x[0]
        kl = P.a1b0 / (P.b2 * P.a3)
        assert x == pytest.approx(kp * kl * r / (P.ke + kp * kl), rel=2e-3)
        assert abs(m.a[0]) < 1e-3   # TPDO3 (acceleration) arrives; at rest it is ~0


def test_plant_parameters_and_rate_reach_the_emulator(bus_url):
    """open_can_setup(params=, dt=) as rths benchmark vrths --bus calls it: a perturbed plant at
    2048 Hz behind the wire equals the in-process setup with the same plant, rate and seed."""
    from rths.emulator import perturbed_set
    from rths.emulator.transfer_system import BENCHMARK_PARAMS

    params = perturbed_set(BENCHMARK_PARAMS, 1, 11)[0]
    ctrl = 2e-3 * np.sin(2 * np.pi * 5.0 * np.arange(600) / 2048)
    ref = benchmark_setup(params, 1 / 2048, seed=4)
    expect = np.array([ref.step(u) for u in ctrl])
    with open_can_setup(bus_url("virtual"), params=params, dt=1 / 2048, seed=4) as setup:
        assert setup.master.sdo_read(1, Obj.SAMPLE_RATE) == 2048
        got = np.array([setup.step(u) for u in ctrl])
    assert np.abs(got[:, 0] - expect[:, 0]).max() <= LSB_X + 1e-9
    assert np.abs(got[:, 1] - expect[:, 1]).max() <= LSB_F + 1e-3
    with pytest.raises(ValueError, match="dt"):
        open_can_setup(bus_url("virtual"), dt=-1.0)


def test_a_lost_sync_is_named_not_waited_out(bus_url):
    """A SYNC the node never saw: its TPDOs keep the old counter; the master says so."""
    with open_can_setup(bus_url("virtual"), tpdo_timeout=0.3) as setup:
        m = setup.master
        setup.step(0.0)
        m.k += 1   # as if a SYNC had been sent and lost on the wire
        with pytest.raises(TimeoutError, match="missed a SYNC"):
            setup.step(0.0)


def test_a_negative_spin_is_one_line_and_exit_2(rths_user_error):
    assert "--spin-us" in rths_user_error("emulator", "--bus", "virtual:x", "--spin-us", "-5")


def test_a_second_emulator_on_the_bus_is_refused_before_anything_starts(bus_url):
    """Nodes that already answer (another emulator, real devices): one line, not a run that sees
    every frame twice."""
    from rths.errors import UserError

    url = bus_url("udp")
    proc, _ = spawn_emulator(url)
    try:
        time.sleep(0.5)
        with open_bus(url) as bus:
            master = CanMaster(bus, [1])
            master.wait_for_nodes(30)
            master.close()
        with pytest.raises(UserError, match="already answer"):
            open_can_setup(url)
    finally:
        stop_process(proc)


def test_a_real_time_loop_that_pauses_after_its_command_keeps_its_heartbeats(bus_url):
    """The predicted policy's lab sends its first set-point, then waits for the agreed start.  The
    heartbeats that came meanwhile sit in the socket behind the echo of that set-point (udp:
    hears itself); they must be read before the node is judged silent."""
    with open_can_setup(bus_url("udp"), heartbeat_timeout=0.5) as setup:
        setup.reset(1 / 1024)                        # real time: the master polls the bus
        for _ in range(50):
            setup.command(0.0)
            setup.measure(time.monotonic() + 0.005)
        setup.command(0.0)                           # the set-point, then the pause
        time.sleep(1.2)                              # more than twice the heartbeat timeout
        for _ in range(5):
            setup.measure(time.monotonic() + 0.005)  # must not raise LinkSilentError
            setup.command(0.0)
        assert not setup.void
