"""The ``predicted`` policy's PredictedSite over two real zenoh peers on 127.0.0.1: it never waits,
its force is Smith's ``f_hat_k + (f_j - f_hat_j)`` with ``j`` the newest measured step (Smith
1957; here with a spring model and a lab stand-in that reads 5 N more), and after the run the
measurements replace the predictions in the record."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from rths.bus.messages import encode_daq
from rths.bus.zenoh import key
from rths.sites.distributed.predicted import PredictedSite
from rths.sites.distributed.shadow import ShadowSite

TEST = "predicted"
K_SPRING = 1000.0


class Spring:
    """The local model: a spring, measured exactly (``reset``, ``step``, ``xm``)."""

    def reset(self):
        self.xm = 0.0

    def step(self, xd):
        self.xm = xd
        return K_SPRING * xd


@pytest.fixture
def sessions(two_peers):
    p = two_peers(TEST)
    return p.num, p.lab, p.watch


def test_smith_force_and_the_measured_record(sessions):
    num, lab, watch = sessions
    shadow = ShadowSite(num, TEST, 1, watch=watch, link_timeout=0.5, abort=threading.Event())
    daq = lab.declare_publisher(key(TEST, "experimental", "daq"))
    time.sleep(0.2)
    site = PredictedSite(shadow, Spring(), n_steps=6)
    xd = [1e-3, 2e-3, 3e-3, 4e-3, 5e-3, 6e-3]
    t0 = time.monotonic()
    site.set_trial(0, xd[0])
    assert site.get_daq(0) == pytest.approx((xd[0], K_SPRING * xd[0]))   # nothing measured yet
    site.set_trial(1, xd[1])
    daq.put(encode_daq(0, 1, [xd[0]], [K_SPRING * xd[0] + 5.0], [0.1]))    # the lab reads 5 N more
    time.sleep(0.2)
    for k in range(1, 5):
        if k > 1:
            site.set_trial(k, xd[k])
        x, f = site.get_daq(k)
        assert (x, f) == pytest.approx((xd[k], K_SPRING * xd[k] + 5.0))
        daq.put(encode_daq(k, k + 1, [xd[k]], [K_SPRING * xd[k] + 5.0], [0.1 * (k + 1)], void=k == 4))
    assert time.monotonic() - t0 < 2.0                                     # never waited for the link
    assert site.finish(6, timeout=2.0) == 0
    assert site.void and "stopped the test at step 4" in site.void_reason
    run = site.measured_record(SimpleNamespace(steps=6))
    np.testing.assert_allclose(run.fm, [0.0] + [K_SPRING * x + 5.0 for x in xd[:5]])
    np.testing.assert_allclose(run.xm, [0.0] + xd[:5])
    np.testing.assert_allclose(run.u[:5], [0.1, 0.2, 0.3, 0.4, 0.5])
    site.close()


def test_the_predicted_policy_drives_one_actuator(sessions):
    num, _, watch = sessions
    shadow = ShadowSite(num, TEST, 2, watch=watch)
    with pytest.raises(ValueError, match="drives one actuator"):
        PredictedSite(shadow, Spring(), n_steps=4)
    shadow.close()
