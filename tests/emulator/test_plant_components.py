"""The benchmark plant's parameters, their perturbation, the specimen and the physical servo
chain, against the published table and figures (/work/shared/REFERENCE.md section 1.1, Silva et
al. MSSP 2020), Merritt's linearisation (built here with python-control) and normal statistics.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest

from rths.emulator.perturbation import PERTURBATION_SIGMA, perturbed, perturbed_set
from rths.emulator.plant_params import BENCHMARK_PARAMS, ServoHydraulicParams
from rths.emulator.servo import ServoHydraulicActuator, ServoValve
from rths.emulator.specimen import Specimen

#: REFERENCE.md 1.1, the released code's values
TABLE = {"a1b0": 2.1283e13, "a2": 4.2297e6, "a3": 3.3, "b1": 425.0, "b2": 9.9976e4, "me": 29.13,
         "ke": 1.19e6, "ce": 114.2, "gain": 1.0261}
S = control.tf("s")


def _benchmark_loop(p):
    """x_m / y_cmd of the REFERENCE block diagram, closed by hand:
    a1b0 / (B(s) [(s + a3)(me s^2 + ce s + ke) + a2 s] + a1b0), times the overall gain."""
    B = S**2 + p["b1"] * S + p["b2"]
    P = p["me"] * S**2 + p["ce"] * S + p["ke"]
    return p["gain"] * p["a1b0"] / (B * ((S + p["a3"]) * P + p["a2"] * S) + p["a1b0"])


def _phase_delay_ms(G, f):
    return -np.angle(complex(G(2j * np.pi * f))) / (2 * np.pi * f) * 1e3


def test_benchmark_params_are_the_published_code_values():
    for name, value in TABLE.items():
        assert getattr(BENCHMARK_PARAMS, name) == pytest.approx(value, rel=5e-4), name
    assert BENCHMARK_PARAMS.ce == pytest.approx(2 * 0.0097 * math.sqrt(29.13 * 1.19e6), rel=1e-12)
    spec = BENCHMARK_PARAMS.specimen
    assert (spec.M[0, 0], spec.C[0, 0], spec.K[0, 0]) == (BENCHMARK_PARAMS.me, BENCHMARK_PARAMS.ce, BENCHMARK_PARAMS.ke)


def test_benchmark_params_give_the_published_gain_and_phase_delays():
    G = _benchmark_loop(dataclasses.asdict(BENCHMARK_PARAMS))
    assert complex(G(0)).real == pytest.approx(1.0075, abs=5e-5)
    for f, delay in ((1.0, 25.0), (5.0, 22.7), (10.0, 19.0)):
        assert _phase_delay_ms(G, f) == pytest.approx(delay, abs=0.05), f


def test_params_reject_non_finite_and_massless():
    with pytest.raises(ValueError, match=r"ServoHydraulicParams\.a3 must be finite"):
        dataclasses.replace(BENCHMARK_PARAMS, a3=float("nan"))
    with pytest.raises(ValueError, match=r"ServoHydraulicParams\.me must be a positive mass"):
        ServoHydraulicParams(**{**TABLE, "me": 0.0})


# ------------------------------------------------------------------ perturbation
def test_perturbed_draws_have_the_benchmarks_means_and_sigmas():
    n = 4000
    runs = perturbed_set(BENCHMARK_PARAMS, n, seed=7)
    assert PERTURBATION_SIGMA == {"a3": 1.3, "b1": 3.3, "b2": 3.3e3, "ke": 5e4}  # REFERENCE.md 1.1
    for name, sigma in PERTURBATION_SIGMA.items():
        x = np.array([getattr(r, name) for r in runs])
        mu = getattr(BENCHMARK_PARAMS, name)
        assert abs(x.mean() - mu) < 4 * sigma / math.sqrt(n), name           # 4 standard errors
        assert x.std(ddof=1) == pytest.approx(sigma, rel=4 / math.sqrt(2 * n)), name
    for name in ("a1b0", "a2", "me", "ce", "gain"):  # the rest stays nominal (ce not recomputed)
        assert {getattr(r, name) for r in runs} == {getattr(BENCHMARK_PARAMS, name)}
    a3 = np.array([r.a3 for r in runs])
    # untruncated: P(a3 < 0) = Phi(-3.3/1.3) = 0.56 %
    assert (a3 < 0).mean() == pytest.approx(0.5 * math.erfc(3.3 / 1.3 / math.sqrt(2)), abs=0.004)


def test_perturbed_sets_are_reproducible_and_nested():
    a, b = perturbed_set(BENCHMARK_PARAMS, 20, seed=3), perturbed_set(BENCHMARK_PARAMS, 5, seed=3)
    assert a[:5] == b
    assert a != perturbed_set(BENCHMARK_PARAMS, 20, seed=4)
    one = perturbed(BENCHMARK_PARAMS, np.random.default_rng(0), sigma={"b1": 0.0})
    assert one == BENCHMARK_PARAMS


def test_perturbation_rejects_bad_input_naming_it():
    with pytest.raises(ValueError, match="unknown parameter 'kd'"):
        perturbed(BENCHMARK_PARAMS, np.random.default_rng(0), sigma={"kd": 1.0})
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        perturbed(BENCHMARK_PARAMS, 0)
    with pytest.raises(ValueError, match="n must be a non-negative"):
        perturbed_set(BENCHMARK_PARAMS, -1)


# ------------------------------------------------------------------ specimen
def test_specimen_natural_frequencies_are_sqrt_k_over_m():
    spec = Specimen.diagonal([29.13, 10.0], [114.2, 5.0], [1.19e6, 4.0e5])
    assert spec.n == 2
    w = np.sqrt(np.sort(np.linalg.eigvals(spec.M_inv @ spec.K).real))
    np.testing.assert_allclose(w, np.sort([math.sqrt(1.19e6 / 29.13), math.sqrt(4.0e5 / 10.0)]), rtol=1e-12)
    # the benchmark specimen resonates at 32.2 Hz
    s = Specimen.sdof(29.13, 114.2, 1.19e6)
    assert math.sqrt(s.K[0, 0] * s.M_inv[0, 0]) / (2 * math.pi) == pytest.approx(32.17, abs=0.01)


def test_specimen_rejects_massless_dofs_and_mismatched_shapes():
    with pytest.raises(ValueError, match="symmetric positive definite"):
        Specimen(np.diag([1.0, 0.0]), np.zeros((2, 2)), np.eye(2))
    with pytest.raises(ValueError, match="specimen K"):
        Specimen(np.eye(2), np.zeros((2, 2)), np.eye(3))
    with pytest.raises(ValueError, match="specimen C must be finite"):
        Specimen.sdof(1.0, float("inf"), 1.0)


# ------------------------------------------------------------------ physical servo chain
def _physical_loop(act: ServoHydraulicActuator, me, ce, ke):
    """Merritt's equations linearised about rest (x_v = 0, P_L = 0), written as a state space:
    states [x_v, x_v', P_L, x, x']; i = kp (g u - x); Q = K_v sqrt(P_s) x_v (dQ/dP_L = 0 at
    x_v = 0); P_L' = (4 beta/V)(Q - A x' - C_l P_L); me x'' + ce x' + ke x = A P_L."""
    c, v, ch = act.controller, act.valve, act.chamber
    w, z, ksv = v.natural_frequency, v.damping, v.spool_gain
    kq = v.flow_coefficient * math.sqrt(v.supply_pressure)
    beta_v = 4 * ch.bulk_modulus / ch.volume
    A = np.array([
        [0, 1, 0, 0, 0],
        [-w * w, -2 * z * w, 0, -w * w * ksv * c.kp, 0],
        [beta_v * kq, 0, -beta_v * ch.leakage, 0, -beta_v * ch.piston_area],
        [0, 0, 0, 0, 1],
        [0, 0, ch.piston_area / me, -ke / me, -ce / me],
    ])
    B = np.array([[0], [w * w * ksv * c.kp * c.command_gain], [0], [0], [0]])
    return control.ss(A, B, [[0, 0, 0, 1, 0]], [[0]])


def test_matched_actuator_linearises_to_the_benchmark_plant():
    act = ServoHydraulicActuator.matched_to(BENCHMARK_PARAMS)
    phys = _physical_loop(act, TABLE["me"], BENCHMARK_PARAMS.ce, TABLE["ke"])
    ref = _benchmark_loop(TABLE | {"ce": BENCHMARK_PARAMS.ce})
    for f in (0.0, 1.0, 5.0, 20.0, 50.0, 120.0):
        s = 2j * np.pi * f
        assert complex(phys(s)) == pytest.approx(complex(ref(s)), rel=1e-6), f
    # the documented free choices: 210 bar on 4.5 cm^2, 0.4 m/s no-load
    assert act.force_capacity == pytest.approx(21e6 * 4.5e-4)
    assert act.no_load_velocity == pytest.approx(0.4)
    assert act.chamber.oil_stiffness == pytest.approx(TABLE["a2"])


def test_orifice_flow_is_the_square_root_law_and_reverses_past_the_supply():
    v = ServoValve(natural_frequency=300.0, damping=0.7, spool_gain=0.1, spool_limit=1e-3,
                   flow_coefficient=2e-5, supply_pressure=2e7)
    assert v.flow(5e-4, 5e6) == pytest.approx(2e-5 * 5e-4 * math.sqrt(1.5e7))
    assert v.flow(-5e-4, 5e6) == pytest.approx(-2e-5 * 5e-4 * math.sqrt(2.5e7))
    assert v.flow(5e-3, 0.0) == pytest.approx(2e-5 * 1e-3 * math.sqrt(2e7))   # spool clipped
    assert v.flow(5e-4, 3e7) == pytest.approx(-2e-5 * 5e-4 * math.sqrt(1e7))  # |P_L| > P_s
    h = 1e-9
    assert (v.flow(h, 0.0) - v.flow(-h, 0.0)) / (2 * h) == pytest.approx(v.flow_gain, rel=1e-9)


def test_matched_to_rejects_non_physical_choices():
    with pytest.raises(ValueError, match="piston_area must be positive"):
        ServoHydraulicActuator.matched_to(BENCHMARK_PARAMS, piston_area=0.0)
    with pytest.raises(ValueError, match="must be positive to match a physical actuator"):
        ServoHydraulicActuator.matched_to(dataclasses.replace(BENCHMARK_PARAMS, a2=-1.0))
