"""J2_true, J2_floor and J1_signed through the real loop's bookkeeping, with a known injected noise.

The displacement sensor of an emulated setup is fed a noise sequence drawn here (and the force
sensor none), and the controller is a pure feedforward that never reads the measurement: the
actuator then moves exactly as in the same run without noise.  So, independently of how the loop
records its truth:

* the measured displacement differs from the noise-free run's by the injected sequence, one
  sample late (a measurement at the end of sample k-1 is read at step k);
* ``J2_true`` of the noisy run equals the measured ``J2`` of the noise-free run;
* ``J2_floor`` equals the NRMS of the injected sequence;
* ``J1_signed`` is the noise-free run's, within a few hundredths of a sample.
"""

import numpy as np
import pytest

from rths.analysis.criteria import nrms, signed_tracking_delay
from rths.emulator import BENCHMARK_PARAMS
from rths.emulator.limits import Limits
from rths.emulator.sensors import DISPLACEMENT_M_PER_V, FORCE_N_PER_V, FULL_SCALE_V, BandLimitedNoise, Converter
from rths.emulator.setup import EmulatedSetup
from rths.emulator.transfer_system import LinearTransferSystem
from rths.experiments.vrths import run_benchmark, run_case
from rths.structures.ground_motion import GroundMotion, elcentro

DT = 1 / 4096
RMS = 2.0e-5


class KnownNoise(BandLimitedNoise):
    """A sensor-noise channel that plays a given sequence (the emulator's noise interface)."""

    def __init__(self, sequence):
        self.sequence = [float(v) for v in sequence]
        super().__init__(RMS, channels=1)

    def reset(self) -> None:
        self._i = 0

    def next(self):
        v = self.sequence[self._i]
        self._i += 1
        return v


def _setup(x_noise):
    return EmulatedSetup(
        LinearTransferSystem(BENCHMARK_PARAMS, DT),
        dac=Converter(18, FULL_SCALE_V, DISPLACEMENT_M_PER_V),
        adc_x=Converter(18, FULL_SCALE_V, DISPLACEMENT_M_PER_V),
        adc_f=Converter(20, 15.2, FORCE_N_PER_V),
        noise_x=KnownNoise(x_noise), noise_f=KnownNoise(np.zeros(len(x_noise))),
        limits=Limits(), quantize=False, noise=True)


@pytest.fixture(scope="module")
def record():
    gm = elcentro().scaled(0.4)
    n = int(6.0 / gm.dt)
    return GroundMotion(dt=gm.dt, accel=gm.accel[:n], name="elcentro-6s")


@pytest.fixture(scope="module")
def model():
    from rths.sites.lab.identification import identify_benchmark_plant

    return identify_benchmark_plant(dt=DT, seed=21)


def test_known_noise_through_the_loop(record, model):
    from rths.controllers.base import design_controller

    n = int(round(record.duration / DT)) + 1
    e = RMS * np.random.default_rng(17).standard_normal(n)
    ff = design_controller("model-based-ff", DT, model=model)
    noisy = run_case(1, ff, record, setup=_setup(e))
    clean = run_case(1, ff, record, setup=_setup(np.zeros(n)))
    assert not noisy.void and not clean.void
    xd = noisy.run.xd
    np.testing.assert_array_equal(xd, clean.run.xd)  # the measurement is not fed back anywhere
    np.testing.assert_allclose(noisy.run.xm[1:] - clean.run.xm[1:], e[: xd.size - 1], rtol=0, atol=1e-15)
    crit, ref = noisy.criteria, clean.criteria
    assert crit["J2_true"] == pytest.approx(ref["J2"], rel=1e-9)
    assert ref["J2_true"] == pytest.approx(ref["J2"], rel=1e-9)  # no noise: the truth is measured
    assert crit["J2_floor"] == pytest.approx(nrms(np.concatenate([[0.0], e[: xd.size - 1]]), xd), rel=1e-9)
    # the noise moves the correlation peak by a few hundredths of a sample, no more
    assert crit["J1_signed"] == pytest.approx(1e3 * signed_tracking_delay(xd, clean.run.xm, DT), abs=0.02)
    # the noise is a visible share of the measured J2: J2 itself overstates the tracking error
    assert crit["J2"] > 1.5 * crit["J2_true"]


@pytest.mark.slow
def test_perturbed_statistics_carry_the_new_criteria(record):
    out = run_benchmark("pi-lead", record, record_name="elcentro-6s", scale=1.0, cases=(1,), perturbed=3)
    pert = out["cases"]["1"]["perturbed"]
    assert set(pert["J2_true"]) == {"mean", "max"}
    assert set(pert["J1_signed"]) == {"mean", "min", "max"}
    # each run's figure, recomputed one run at a time, brackets the statistics
    from rths.emulator import perturbed_set

    runs = [run_case(1, "pi-lead", record, params=p, seed=1 + i).criteria
            for i, p in enumerate(perturbed_set(BENCHMARK_PARAMS, 3, 0))]
    j1 = [r["J1_signed"] for r in runs]
    assert pert["J1_signed"]["min"] == pytest.approx(min(j1))
    assert pert["J1_signed"]["max"] == pytest.approx(max(j1))
    assert pert["J2_true"]["max"] == pytest.approx(max(r["J2_true"] for r in runs))
    assert out["cases"]["1"]["nominal"]["J2_true"] < out["cases"]["1"]["nominal"]["J2"]
