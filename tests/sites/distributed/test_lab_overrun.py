"""A lab clock that lost ticks under the predicted policy: the controller steps through the
targets it skipped (rths.sites.distributed.actor._bridge_targets, rths.sites.loop.local.LocalSite.bridge).

Model-based feedforward on the benchmark plant; a ramp target, for which interpolating the lost
targets is exact, so a bridged controller must command exactly what one that saw every target
commands."""

import numpy as np
import pytest

from rths.analysis.lti import benchmark_plant
from rths.config.definition import default_test
from rths.controllers.base import make_controller
from rths.identification.siso import IdentifiedModel
from rths.sites.distributed.actor import _bridge_targets

DT = 1.0 / 1024
V = 0.02   # m/s


@pytest.fixture(scope="module")
def model():
    import control as ct

    tf = ct.ss2tf(benchmark_plant(default_test().plant()))
    return IdentifiedModel(num=list(np.ravel(tf.num[0][0])), den=list(np.ravel(tf.den[0][0])), delay_s=0.0,
                           band_hz=(0.25, 80.0), dt=DT)


def _target(j):
    return (V * j * DT, V, 0.0)


def _commands(model, lost: range, bridge: bool, n: int = 140) -> list[float]:
    ctrl = make_controller("model-based-fffb", DT, model=model)
    out, last = [], None
    for j in range(n):
        if j in lost:
            continue
        if j == lost.stop and bridge and len(lost):
            for t in _bridge_targets(last, _target(j), len(lost)):
                ctrl.step(t[0], 0.0, 0.0, t[1], t[2])
        xd, vd, ad = last = _target(j)
        out.append(ctrl.step(xd, 0.0, 0.0, vd, ad))
    return out


def test_the_bridged_targets_interpolate_between_the_executed_ones():
    got = _bridge_targets((0.0, 1.0, 2.0), (4.0, 5.0, 6.0), 3)
    assert np.allclose(got, [(1.0, 2.0, 3.0), (2.0, 3.0, 4.0), (3.0, 4.0, 5.0)])


def test_a_controller_stepped_through_lost_ticks_commands_as_if_none_were_lost(model):
    lost = range(100, 110)
    every = _commands(model, range(lost.start, lost.start), bridge=False)
    every = every[:lost.start] + every[lost.stop:]   # the same executed steps
    bridged = _commands(model, lost, bridge=True)
    skipped = _commands(model, lost, bridge=False)
    after = slice(lost.start, lost.start + 20)
    assert np.allclose(bridged[after], every[after], rtol=1e-9, atol=1e-12)
    # skipping them instead: the feedforward's differences see a jump of ten steps
    spike = np.max(np.abs(np.subtract(skipped[after], every[after])))
    assert spike > 10 * np.max(np.abs(every[after]))
