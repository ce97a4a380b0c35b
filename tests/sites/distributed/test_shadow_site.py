"""The numerical site's ShadowSite between two real zenoh peers on 127.0.0.1: a lab stand-in (this
test, echoing each TRIAL as a DAQ) on the other side; measurements matched to their step (early
ones kept, stale ones dropped), a silent link, a lab that leaves, the coordinator's abort."""

from __future__ import annotations

import threading
import time

import pytest

from rths.bus.messages import Trial, decode, encode_daq
from rths.bus.zenoh import Inbox, key
from rths.errors import LinkSilentError
from rths.sites.distributed.shadow import Aborted, ShadowSite

TEST = "shadow"


@pytest.fixture
def link(two_peers):
    p = two_peers(TEST)
    trials = Inbox(p.lab, key(TEST, "numerical", "trial"), poll=True)
    daq = p.lab.declare_publisher(key(TEST, "experimental", "daq"))
    site = ShadowSite(p.num, TEST, 1, watch=p.watch, link_timeout=0.5, abort=threading.Event())
    time.sleep(0.2)   # the subscriptions reach the other peer
    yield site, trials, daq, p.token
    site.close()


def _trial(inbox) -> Trial:
    for _ in range(200):
        data = inbox.try_get()
        if data is not None:
            return decode(data)
        time.sleep(0.01)
    raise AssertionError("no TRIAL reached the lab")


def test_each_measurement_is_matched_to_its_step(link):
    site, trials, daq, _ = link
    site.set_trial(0, 1.5e-3)
    t = _trial(trials)
    assert (t.k, t.seq, t.xd) == (0, 1, (1.5e-3,))
    daq.put(encode_daq(t.k, 1, [t.xd[0]], [2.0 * t.xd[0]], [0.7]))
    assert site.get_daq(0) == (1.5e-3, 3.0e-3)
    assert site.command == 0.7 and site.latency > 0 and not site.void
    # in the lab's order; a replayed old one (sequence 2 again) is dropped
    site.set_trial(1, 1.0e-3)
    site.set_trial(2, 2.0e-3)
    daq.put(encode_daq(1, 2, [1.0e-3], [0.0], [0.0], void=True))
    daq.put(encode_daq(1, 2, [9.0], [9.0], [9.0]))
    daq.put(encode_daq(2, 3, [2.0e-3], [0.0], [0.0]))
    assert site.get_daq(1) == (1.0e-3, 0.0)
    assert site.void and "stopped the test at step 1" in site.void_reason
    assert site.get_daq(2) == (2.0e-3, 0.0)
    # step 3's measurement lost, step 4's arrives while step 3 is awaited: kept for step 4
    site.set_trial(3, 3.0e-3)
    site.set_trial(4, 4.0e-3)
    daq.put(encode_daq(4, 4, [4.0e-3], [1.0], [0.0]))
    with pytest.raises(TimeoutError, match="step 3 missed its deadline"):
        site.get_daq(3, deadline=time.monotonic() + 0.2)
    assert site.get_daq(4) == (4.0e-3, 1.0)

def test_a_silent_link_a_lab_that_leaves_and_an_abort(link):
    site, _, _, token = link
    site.set_trial(0, 0.0)
    t0 = time.monotonic()
    with pytest.raises(LinkSilentError, match="no measurement of step 0 .* for 0.5 s"):
        site.get_daq(0)
    assert 0.4 < time.monotonic() - t0 < 3.0
    with pytest.raises(TimeoutError, match="step 1 missed its deadline"):
        site.get_daq(1, deadline=time.monotonic() + 0.1)
    site.abort.set()
    with pytest.raises(Aborted):
        site.check_link(2)
    site.abort.clear()
    token.undeclare()
    time.sleep(0.3)
    with pytest.raises(LinkSilentError, match="the experimental site left"):
        site.get_daq(3)
