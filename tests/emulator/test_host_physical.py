"""The physical (nonlinear) plant behind the CAN node: configuration, equivalence with the
in-process PhysicalTransferSystem over real frames (python-can ``virtual:``), the benchmark plant
at small amplitude (python-control) and flow saturation at large amplitude."""

import math
import uuid
from dataclasses import replace
from pathlib import Path

import control
import numpy as np
import pytest

from rths.bus.canopen_proto import Obj
from rths.emulator import PHYSICAL_ACTUATOR, Limits, PhysicalTransferSystem, Specimen, benchmark_setup
from rths.emulator.host import EmulatorHost, host_config, load_host_config
from rths.emulator.transfer_system import BENCHMARK_PARAMS as P
from rths.sites.lab.can_setup import open_can_setup

DT = 1 / 4096
LSB_X = 2 * 3.8 * 7.89e-3 / 2**18          # 0.229 um, the benchmark's 18-bit displacement A/D
INF = Limits(math.inf, math.inf, math.inf)
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _url() -> str:
    return f"virtual:phys-{uuid.uuid4().hex[:8]}"


def _in_process(actuators, specimen=None, substeps=8):
    """The same measurement chain in process: benchmark converters, no noise, no limits."""
    ts = PhysicalTransferSystem(actuators, DT, specimen, substeps=substeps)
    return benchmark_setup(dt=DT, noise=False, transfer_system=ts, limits=INF)


# ------------------------------------------------------------------ configuration


@pytest.mark.parametrize("data, words", [
    ({"plant": "hydraulic"}, ["plant", "'benchmark', 'physical' or 'mr_damper'"]),
    ({"plant": "physical", "nodes": [{"physical": {"pressure": 1e7}}]}, ["physical", "supply_pressure"]),
    ({"plant": "physical", "nodes": [{"physical": {"supply_pressure": -1.0}}]}, ["physical", "positive"]),
    ({"nodes": [{"physical": {"supply_pressure": 1e7}}]}, ["nodes.0.physical", 'plant = "physical"']),
    ({"plant": "physical", "substeps": 0}, ["substeps"]),
])
def test_bad_plant_configuration_names_the_field(data, words):
    with pytest.raises(ValueError) as err:
        host_config(data)
    message = str(err.value)
    assert "\n" not in message and all(w in message for w in words), message


def test_bad_plant_on_the_command_line_is_one_line_and_exit_2(tmp_path, rths_user_error):
    bad = tmp_path / "host.toml"
    bad.write_text('plant = "hydraulic"\n[[nodes]]\nnode_id = 1\n')
    err = rths_user_error("emulator", "--bus", "virtual:x", "--config", str(bad))
    assert "plant" in err and "'physical'" in err


def test_example_is_the_default_physical_actuator():
    cfg = load_host_config(EXAMPLES / "emulator_physical.toml")
    assert cfg.plant == "physical" and cfg.substeps == 8
    assert cfg.nodes[0].physical_actuator() == PHYSICAL_ACTUATOR   # the values written out


class _NullBus:
    def send(self, msg, timeout=None):
        pass


def test_params_and_physical_overrides_reach_the_plant():
    cfg = {"plant": "physical", "substeps": 12,
           "nodes": [{"params": {"ke": 2.0e6}, "physical": {"supply_pressure": 14e6}}]}
    host = EmulatorHost(_NullBus(), cfg)
    ts = host.transfer_system
    assert isinstance(ts, PhysicalTransferSystem) and ts.substeps == 12
    (act,) = ts.actuators
    assert act.valve.supply_pressure == 14e6
    assert act.force_capacity == pytest.approx(14e6 * 4.5e-4)
    assert act.no_load_velocity == pytest.approx(0.4)          # matched_to keeps the other choices
    np.testing.assert_array_equal(ts.specimen.K, [[2.0e6]])
    lin = ts.linearised().params[0]                            # still the benchmark plant to first order
    for name in ("a1b0", "a2", "a3", "b1", "b2", "gain"):
        assert getattr(lin, name) == pytest.approx(getattr(P, name), rel=1e-12)
    host_linear = EmulatorHost(_NullBus(), {"nodes": [{"params": {"ke": 2.0e6}}]})
    assert not isinstance(host_linear.transfer_system, PhysicalTransferSystem)


# ------------------------------------------------------------------ small amplitude


def test_small_step_over_can_is_the_physical_plant_and_close_to_the_benchmark(benchmark_plant_tf):
    """0.1 mm step through the CAN node with plant = "physical".

    Against the in-process PhysicalTransferSystem (same dt, 8 sub-steps, same converters) the
    readings agree to the wire's 1 nm unit, far inside one 0.229 um A/D LSB.  Against the linear
    benchmark plant (python-control step response) they agree within 1 % of the step plus one
    LSB: the orifice term changes the flow gain by about 1e-3 per 10 um of amplitude
    (PhysicalTransferSystem's notes), 1 % at 0.1 mm; the sub-rate hold (15 us) is smaller.
    """
    n, amp = 1200, 1e-4
    with open_can_setup(_url(), config={"plant": "physical", "noise": False}) as setup:
        got = np.array([setup.step(amp)[0] for _ in range(n)])
        spool = setup.master.sdo_read(1, Obj.SPOOL_ACTUAL)
    ref = _in_process(PHYSICAL_ACTUATOR)
    expect = np.array([ref.step(amp)[0] for _ in range(n)])
    assert np.abs(got - expect).max() <= 1e-9
    assert spool == round(ref.transfer_system.spool_position / 1e-3 * 16384)   # 0x6301: x_v / x_v,max
    t = np.arange(n + 1) * DT
    _, y = control.step_response(benchmark_plant_tf, T=t)
    linear = amp * y[1:]
    assert np.abs(got - linear).max() <= 0.01 * amp + LSB_X
    # yet the converters see the nonlinearity: the linear plant through the same chain reads one
    # LSB differently in 189 of the 1200 samples
    chain = benchmark_setup(dt=DT, noise=False, limits=INF)
    differ = np.abs(got - np.array([chain.step(amp)[0] for _ in range(n)])) > 1e-9
    assert 100 < differ.sum() < 300


# ------------------------------------------------------------------ large amplitude

SOFT = {"noise": False,   # limits beyond the linear plant's 1.6 m/s and 9.4 kN
        "nodes": [{"stroke": 0.028, "velocity": 2.0, "force": 5e4, "params": {"ke": 1.0e3}}]}
STEP, N = 0.02, 240                       # a 20 mm step on a soft spring, 58.6 ms
READS = (60, 100, 140)                    # samples at which 0x6301 is read by SDO (lockstep pauses)


def _large_step(plant: str) -> tuple[np.ndarray, dict[int, int]]:
    spool = {}
    with open_can_setup(_url(), config={**SOFT, "plant": plant}) as setup:
        xs = []
        for k in range(1, N + 1):
            xs.append(setup.step(STEP)[0])
            if k in READS:
                spool[k] = setup.master.sdo_read(1, Obj.SPOOL_ACTUAL)
        assert not setup.void, setup.void_reason
    return np.array(xs), spool


def test_large_step_saturates_the_flow_at_the_no_load_velocity():
    """Where the linear plant runs at 1.6 m/s the physical one is held near K_v x_v,max sqrt(P_s) / A_p.

    0x6301 reads 16384 (spool at its rated opening) at samples 60, 100 and 140; between the first
    and the last read the mean velocity is the no-load velocity 0.4 m/s within 5 % (the load
    pressure of a 1 kN/m spring lowers it by 1e-6 only; the residue is the 60 Hz oil-column
    ringing over 1.2 periods).
    """
    phys, spool = _large_step("physical")
    lin, lin_spool = _large_step("benchmark")
    soft = replace(P, ke=1.0e3).specimen
    ref = _in_process(PHYSICAL_ACTUATOR, Specimen(soft.M, soft.C, soft.K))
    expect = np.array([ref.step(STEP)[0] for _ in range(N)])
    assert np.abs(phys - expect).max() <= 1e-9                 # the CAN node runs the physical plant
    v_nl = PHYSICAL_ACTUATOR.no_load_velocity
    assert all(spool[k] == 16384 for k in READS), spool
    a, b = READS[0] - 1, READS[-1] - 1
    v_mean = (phys[b] - phys[a]) / ((b - a) * DT)
    assert v_mean == pytest.approx(v_nl, rel=0.05)
    v_phys, v_lin = np.diff(phys) / DT, np.diff(lin) / DT
    assert v_phys.max() < 1.5 * v_nl and v_lin.max() > 3.5 * v_nl
    assert np.abs(phys - lin).max() > 5e-3                     # mm apart, not LSBs
    # the benchmark plant has no spool: 0x6301 is its valve input g u - x over the 29.982 mm full scale
    for k, counts in lin_spool.items():
        valve = (P.gain * STEP - lin[k - 2]) / (3.8 * 7.89e-3) * 16384
        assert counts == pytest.approx(valve, abs=1)


# ------------------------------------------------------------------ several coupled nodes


def test_three_physical_nodes_on_a_coupled_frame_match_in_process():
    K = np.array([[2.0e6, -1.0e6, 0.0], [-1.0e6, 2.0e6, -1.0e6], [0.0, -1.0e6, 1.0e6]])
    M = np.diag([29.13, 29.13, 29.13])
    C = 1e-4 * K + 50 * np.eye(3)
    config = {"plant": "physical", "noise": False, "samples_per_sync": 4,
              "nodes": [{"node_id": i} for i in (3, 5, 7)],
              "specimen": {"M": M.tolist(), "C": C.tolist(), "K": K.tolist()}}
    u = np.array([2e-3, 0.0, -1e-3])
    ref = _in_process([PHYSICAL_ACTUATOR] * 3, Specimen(M, C, K))
    with open_can_setup(_url(), config=config) as setup:
        for _ in range(150):                                   # 600 samples
            x, f = setup.step(u)
            for _ in range(4):
                xr, fr = ref.step(u)
    np.testing.assert_allclose(x, xr, rtol=0, atol=1e-9)
    np.testing.assert_allclose(f, fr, rtol=0, atol=1e-3)       # force on the wire in mN
    assert np.abs(x).max() > 1e-3
