"""Several experimental sites behind one seam: the composite loop against python-control's
closed loop of the same two-interface partition, and the bookkeeping of the composite.

With noise and quantisation off the two-lab benchmark partition (the frame with the benchmark's
specimen at floor 1 and a second one added at floor 2, each behind its own transfer system and
PI + lead controller) is LTI.  python-control builds it from the block diagram (Silva et al. 2020)
with ``control.interconnect``, independently of :class:`CompositeSite`, and the step-by-step
loop must agree to round-off.
"""

import control
import numpy as np
import pytest

from rths.analysis import lti
from rths.controllers.base import design_controller
from rths.emulator import BENCHMARK_PARAMS
from rths.emulator.setup import benchmark_setup
from rths.sites.loop.composite import CompositeSite
from rths.sites.loop.hybrid import run_hybrid
from rths.sites.loop.local import LocalSite
from rths.structures.benchmark import reference_response, vrths_case
from rths.structures.ground_motion import elcentro
from rths.structures.integrators import make_integrator
from rths.structures.response import first_order_form
from rths.structures.substructure import IntegratedSubstructure

RATE = 2048.0
DT = 1 / RATE


@pytest.fixture(scope="module")
def ag():
    gm = elcentro().scaled(0.3)
    gm = type(gm)(dt=gm.dt, accel=gm.accel[: int(4 * gm.rate_hz)], name=gm.name, source=gm.source)
    return gm.resampled(RATE).accel


def _two_lab_loop(case, dt):
    """python-control's closed loop: structure (RK4), two ZOH plants, two PI + lead controllers."""
    num = case.partition.numerical
    Bp = -(case.partition.reference.M @ case.iota)[:, None]
    A, B_ag = first_order_form(num.M, num.C, num.K, Bp)
    _, B_f = first_order_form(num.M, num.C, num.K, -case.partition.Gamma)
    Phi, G0, G1, Gh = lti.rk4_discrete(A, B_ag, B_f, dt)
    n = num.ndof
    structure = control.ss(Phi, np.hstack([G0, G1, Gh]), np.hstack([np.eye(n), np.zeros((n, n))]),
                           np.zeros((n, 4)), dt, inputs=["ag0", "ag1", "fmA", "fmB"],
                           outputs=["x1", "x2", "x3"], name="structure")
    parts = [structure]
    for lab, floor in (("A", "x1"), ("B", "x2")):
        p = control.sample_system(lti.benchmark_plant(BENCHMARK_PARAMS), dt, method="zoh")
        parts.append(control.ss(p.A, p.B, p.C, p.D, dt, inputs=f"u{lab}", outputs=[f"xm{lab}", f"fm{lab}"],
                                name=f"plant{lab}"))
        s = control.tf("s")
        gt = control.tf2ss(control.sample_system(50.8316 * (s + 168.6) / (s + 8570.3973), dt, method="tustin"),
                           inputs=floor, outputs=f"ref{lab}", name=f"lead{lab}")
        gc = control.tf2ss(control.sample_system(2 + 95 / s, dt, method="tustin"), inputs=f"err{lab}",
                           outputs=f"u{lab}", name=f"pi{lab}")
        err = control.summing_junction(inputs=[f"ref{lab}", f"-xm{lab}"], output=f"err{lab}", dt=dt, name=f"sum{lab}")
        parts += [gt, err, gc]
    return control.interconnect(parts, inputs=["ag0", "ag1"], outputs=["x1", "x2", "x3", "xmA", "xmB", "fmA", "fmB"],
                                dt=dt)


def _composite_run(case, ag, *, sites=None, dt=DT):
    num = case.partition.numerical
    load = np.outer(ag, -case.partition.reference.M @ case.iota)
    sub = IntegratedSubstructure(make_integrator("rk4", num.M, num.C, num.K, dt), load, case.partition.Gamma)
    if sites is None:
        sites = {lab: LocalSite(design_controller("pi-lead", DT),
                                benchmark_setup(params=BENCHMARK_PARAMS, dt=DT, seed=i, noise=False, quantize=False))
                 for i, lab in enumerate("AB")}
    return run_hybrid(sub, CompositeSite(sites))


def test_two_labs_match_python_controls_closed_loop(ag):
    case = vrths_case(1, floors=(0, 1), added=(1,))
    run = _composite_run(case, ag)
    assert not run.void and run.xd.shape == (ag.size, 2)
    U = np.vstack([ag, np.concatenate([ag[1:], ag[-1:]])])
    y = control.forced_response(_two_lab_loop(case, DT), np.arange(ag.size) * DT, U).outputs
    ref = dict(zip(["x1", "x2", "x3", "xmA", "xmB", "fmA", "fmB"], y))
    scale = np.max(np.abs(ref["x2"]))
    assert scale > 1e-4   # a real response
    for got, want in [(run.xd[:, 0], ref["x1"]), (run.xd[:, 1], ref["x2"]), (run.x_hybrid[:, 2], ref["x3"]),
                      (run.xm[:, 0], ref["xmA"]), (run.xm[:, 1], ref["xmB"])]:
        assert np.max(np.abs(got - want)) <= 1e-10 * scale
    f = np.max(np.abs(ref["fmB"]))
    assert np.max(np.abs(run.fm[:, 1] - ref["fmB"])) <= 1e-10 * f


def test_the_second_specimen_is_added_to_the_frame():
    """The benchmark frame less two benchmark specimens is indefinite; with the second added to
    the frame the numerical substructure is the benchmark's own, and the whole structure is the
    frame plus the added specimen."""
    one, two = vrths_case(1), vrths_case(1, floors=(0, 1), added=(1,))
    assert np.allclose(two.numerical.K, one.numerical.K) and np.allclose(two.numerical.M, one.numerical.M)
    extra = two.reference.K - one.reference.K
    assert extra[1, 1] == pytest.approx(one.ke) and np.count_nonzero(extra) == 1
    assert two.Gamma.shape == (3, 2) and two.partition.exp_dofs == (0, 1)
    with pytest.raises(ValueError, match="positive semi-definite"):
        vrths_case(1, floors=(0, 1))


def test_an_ideal_partition_follows_the_reference_response(ag):
    """Actuators that follow their targets exactly: the hybrid response approaches the exact
    response of the whole structure (the specimens' force lags a step and a half, O(dt)).  A
    second specimen pushed by the numerical model without its lab (the ideal sites answer
    their own floors only) would leave its floor's stiffness out: the response would differ."""

    class Ideal:
        """A specimen pushed by a perfect actuator (x = x_d at the end of the step)."""
        n_actuators, void, void_reason, late, latency = 1, False, None, False, float("nan")

        def __init__(self, k, c, m):
            self.k, self.c, self.m = k, c, m

        def reset(self, period=0.0):
            self.trials, self.command, self.x = {}, None, 0.0

        def set_trial(self, k, xd, vd=None, ad=None, aux=None):
            self.trials[k] = (xd, vd, ad)

        def get_daq(self, k, deadline=None):
            xd, vd, ad = self.trials.pop(k)
            self.command = self.x = xd
            return xd, self.k * xd + self.c * vd + self.m * ad

        def truth(self):
            return None

        def close(self):
            pass

    case = vrths_case(1, floors=(0, 1), added=(1,))
    gm = elcentro().scaled(0.3)
    errors = []
    for rate in (2048.0, 8192.0):
        a = type(gm)(dt=gm.dt, accel=gm.accel[: int(4 * gm.rate_hz)], name=gm.name, source=gm.source).resampled(rate).accel
        run = _composite_run(case, a, sites={lab: Ideal(case.ke, case.ce, case.me) for lab in "AB"}, dt=1 / rate)
        x_ref = reference_response(case, [BENCHMARK_PARAMS, BENCHMARK_PARAMS], a, 1 / rate)
        errors.append([np.std(run.x_hybrid[:, f] - x_ref[:, f]) / np.std(x_ref[:, f]) for f in range(3)])
    coarse, fine = np.array(errors)
    assert np.all(fine < 0.012), fine            # within about 1 % at 8192 Hz
    assert np.all((coarse / fine > 3.0) & (coarse / fine < 5.0)), coarse / fine   # first order in dt


def test_a_site_that_stops_stops_the_composite_with_its_name():
    setups = {lab: benchmark_setup(dt=DT, seed=i) for i, lab in enumerate("AB")}
    sites = {lab: LocalSite(design_controller("pi-lead", DT), s) for lab, s in setups.items()}
    comp = CompositeSite(sites)
    comp.reset()
    comp.set_trial(0, np.array([0.0, 0.0]))
    comp.get_daq(0)
    assert not comp.void and comp.command.shape == (2,) and comp.truth()[0].shape == (2,)
    setups["B"].void, setups["B"].void_reason = True, "stroke limit at step 1"
    comp.set_trial(1, np.array([1e-4, 2e-4]))
    comp.get_daq(1)
    assert comp.void and comp.void_site == "B" and "experimental site B: stroke limit" in comp.void_reason
    with pytest.raises(ValueError, match="cover"):
        CompositeSite(sites, columns={"A": [0], "B": [2]})
