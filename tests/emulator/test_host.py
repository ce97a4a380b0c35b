"""The emulator host: configuration files, several nodes on one bus, SDO configuration of noise."""

from pathlib import Path

import numpy as np
import pytest

from rths.bus.canopen_proto import Obj
from rths.emulator.host import EmulatorHost, HostConfig, host_config, load_host_config

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("name", ["emulator_benchmark.toml", "emulator_three_storey.toml", "emulator_physical.toml",
                                  "emulator_spool_shake_table.json"])
def test_shipped_examples_load(name):
    cfg = load_host_config(EXAMPLES / name)
    assert cfg.nodes and all(1 <= n.node_id <= 127 for n in cfg.nodes)


def test_three_storey_example_is_symmetric_and_coupled():
    cfg = load_host_config(EXAMPLES / "emulator_three_storey.toml")
    K = np.array(cfg.specimen.K)
    np.testing.assert_array_equal(K, K.T)
    assert K[0, 1] != 0 and len(cfg.nodes) == 3
    assert np.all(np.linalg.eigvalsh(K) > 0)


def test_default_is_one_benchmark_node_in_axis_position():
    cfg = host_config(None)
    assert [n.node_id for n in cfg.nodes] == [1]
    assert cfg.nodes[0].control_mode == "axis_position" and cfg.sample_rate == 4096


@pytest.mark.parametrize("data, field", [
    ({"nodes": [{"node_id": 0}]}, "node_id"),
    ({"nodes": [{"node_id": 1}, {"node_id": 1}]}, "unique"),
    ({"nodes": [{"node_id": 1, "params": {"zeta": 1.0}}]}, "params"),
    ({"nodes": [{"node_id": 1, "stroke": -1.0}]}, "stroke"),
    ({"samples_per_sync": 0}, "samples_per_sync"),
    ({"nodes": [{"node_id": 1}], "specimen": {"M": [[1, 0], [0, 1]], "C": [[0, 0], [0, 0]], "K": [[1, 0], [0, 1]]}}, "specimen"),
    ({"colour": "red"}, "colour"),
])
def test_bad_configuration_names_the_field(data, field):
    with pytest.raises(ValueError, match=field):
        host_config(data)


def test_toml_and_json_give_the_same_config(tmp_path):
    (tmp_path / "a.toml").write_text('samples_per_sync = 2\n[[nodes]]\nnode_id = 4\nkp = 2.0\n')
    (tmp_path / "a.json").write_text('{"samples_per_sync": 2, "nodes": [{"node_id": 4, "kp": 2.0}]}')
    assert load_host_config(tmp_path / "a.toml") == load_host_config(tmp_path / "a.json")
    (tmp_path / "b.toml").write_text("samples_per_sync = \n")
    with pytest.raises(ValueError, match="TOML"):
        load_host_config(tmp_path / "b.toml")


class _NullBus:
    def __init__(self):
        self.sent = []

    def send(self, msg, timeout=None):
        self.sent.append((msg.arbitration_id, bytes(msg.data)))


def test_noise_settings_by_sdo_rebuild_the_noise():
    host = EmulatorHost(_NullBus(), HostConfig(seed=4))
    node = host.nodes[0]
    assert host.setup.noise_x.rms == pytest.approx(1.6e-5)
    node.store.write_bytes(*Obj.NOISE_DISPLACEMENT, np.float32(3.2e-5).tobytes())
    assert host.setup.noise_x.rms == pytest.approx(3.2e-5)
    node.store.write_bytes(*Obj.NOISE_ENABLED, b"\x00")
    assert not host.setup.noise


def test_per_node_noise_levels_on_coupled_nodes():
    cfg = {"seed": 2, "nodes": [{"node_id": 1, "noise_displacement": 1e-5}, {"node_id": 2, "noise_displacement": 4e-5}]}
    host = EmulatorHost(_NullBus(), cfg)
    draws = np.array([host.setup.noise_x.next() for _ in range(20000)])
    np.testing.assert_allclose(draws.std(axis=0), [1e-5, 4e-5], rtol=0.03)
