"""The registry of structure kinds: a generic site resolves a kind to the plug-in that serves it."""

import numpy as np
import pytest

from rths.config import registry
from rths.config.registry import SitesPlugin, register, structure_kinds, structure_plugin


def test_builtin_kinds_resolve_to_their_experiment():
    from rths.experiments.mr_damper.lab import SITES

    assert "mr-damper-building" in structure_kinds()
    assert structure_plugin("mr-damper-building") is SITES
    assert structure_plugin("vrths") is None and structure_plugin("opensees") is None   # built into the sites


def test_the_mr_damper_partition_is_the_building_with_the_damper_in_its_first_storey():
    plugin = structure_plugin("mr-damper-building")

    class Defn:
        class structure:
            damping = 0.02

    structure, gamma = plugin.partition(Defn)
    assert gamma.shape == (3, 1) and gamma[0, 0] == 1.0 and not gamma[1:].any()
    # Dyke et al. (1996) scaled by 500 in mass: 49.15 t per floor
    assert np.allclose(np.diag(structure.M), 98.3 * 500)
    assert plugin.lab_limits == (0.15, 0.8, 2.52e5)


def test_a_plug_in_must_be_a_sites_plugin(monkeypatch):
    monkeypatch.setattr(registry, "_PLUGINS", {})
    with pytest.raises(TypeError, match="SitesPlugin"):
        register("my-building", object())
    plugin = SitesPlugin(numerical=lambda d: None, lab_setup=lambda d: None, host_config=lambda d: {},
                         partition=lambda d: (None, None), lab_limits=(0.1, 0.1, 1.0))
    register("my-building", plugin)
    assert structure_plugin("my-building") is plugin and "my-building" in structure_kinds()
