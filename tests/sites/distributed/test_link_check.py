"""The pre-test check of a test with several labs: every interface's critical round trip from the
coupled model with each lab's identified model, and real time refused when the links exceed it."""

import pytest

from rths.analysis.stability import PolicyRefused, check_policy, link_stats
from rths.config.definition import apply_overrides, load_test
from rths.experiments.vrths import identify_nominal
from rths.sites.distributed.link_check import coupled_lab_margins, multisite_advice

SITES = ("experimental.A", "experimental.B")


@pytest.fixture(scope="module")
def margins_of():
    defn = load_test("examples/two_specimens.toml")
    info = {"data": identify_nominal(defn.dt).to_dict()}   # each lab's model: the benchmark plant, identified

    def margins(round_trips, controller="model-based-fffb"):
        d = apply_overrides(defn, **{"controller.name": controller})
        return coupled_lab_margins(d, dict.fromkeys(SITES, info), round_trips)

    return margins


def _links(p99_ms):
    return {s: link_stats([0.5 * v * 1e-3, v * 1e-3] * 50) for s, v in zip(SITES, p99_ms)}


def test_a_link_beyond_the_coupled_critical_delay_refuses_real_time(margins_of):
    fast = _links([0.5, 0.6])
    m = margins_of({s: v.p99_s for s, v in fast.items()})
    # lab B's interface (floor 2) is the one a delay destabilises first; both links alike lower still
    assert m.uniform.link_delay_s < m.alone["experimental.B"].link_delay_s < m.alone["experimental.A"].link_delay_s
    advice = multisite_advice(m, fast, step_s=1 / 1024)
    assert advice.realtime_ok and advice.text.startswith("realtime admissible: every link alike goes unstable at")
    check_policy("realtime", advice)
    slow = _links([0.5, 8.0])   # link B alone beyond its interface's critical round trip
    m = margins_of({s: v.p99_s for s, v in slow.items()})
    advice = multisite_advice(m, slow, step_s=1 / 1024)
    assert not advice.realtime_ok and "experimental.B p99 8.00 ms" in advice.text
    assert "--policy continuous" in advice.text and "continuous" in advice.allowed
    with pytest.raises(PolicyRefused):
        check_policy("realtime", advice)


def test_two_pi_lead_labs_are_refused_whatever_the_link(margins_of):
    links = _links([0.1, 0.1])
    m = margins_of({s: v.p99_s for s, v in links.items()}, controller="pi-lead")
    advice = multisite_advice(m, links)
    assert not m.uniform.stable_at_zero and not advice.realtime_ok
    assert "unstable even without the links" in advice.text
