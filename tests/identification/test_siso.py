"""Identification of the benchmark transfer system (Phillips & Spencer 2011, §6.2).

The oracle is the benchmark plant of Silva et al. 2020 built here, independently, with
python-control.  The data come from the project's emulated setup when it exists
(``rths.emulator.setup.benchmark_setup``), otherwise from a small ZOH-discretised plant built in
this file from the same reference, with the benchmark's sensor noise and 18-bit quantisation.
"""

import json

import control as ct
import numpy as np
import pytest
from scipy import signal

from rths.identification.frequency_response import FrequencyResponse
from rths.identification.siso import (
    IdentifiedModel,
    band_limited_white_noise,
    chirp,
    fit_rational,
)
from rths.sites.lab.identification import identify

DT = 1.0 / 4096
REF = {"a1b0": 2.1283e13, "a2": 4.2297e6, "a3": 3.3, "b1": 425.0, "b2": 9.9976e4, "me": 29.13, "ke": 1.19e6, "gain": 1.0261}


def reference_plant(p=REF):
    """Command-to-displacement and command-to-force transfer functions of Silva et al. 2020."""
    s = ct.tf("s")
    ce = 2 * 0.0097 * np.sqrt(p["me"] * p["ke"])
    zs = p["me"] * s**2 + ce * s + p["ke"]
    den = (s**2 + p["b1"] * s + p["b2"]) * ((s + p["a3"]) * zs + p["a2"] * s)
    g = p["gain"] * p["a1b0"] / (den + p["a1b0"])
    return g, g * zs, (p["me"], ce, p["ke"])


class LocalSetup:
    """ZOH plant with sensor noise and 18-bit A/D (Silva et al. 2020): ``xm, fm = step(u)``."""

    void = False

    def __init__(self, seed=0):
        g, _, (me, ce, ke) = reference_plant()
        sx = ct.ss(g)
        a, b, c = (np.asarray(m) for m in (sx.A, sx.B, sx.C))
        cf = ke * c + ce * c @ a + me * c @ a @ a
        d = ct.c2d(ct.ss(a, b, np.vstack([c, cf]), np.zeros((2, 1))), DT, "zoh")
        self.A, self.B, self.C = np.asarray(d.A), np.asarray(d.B).ravel(), np.asarray(d.C)
        self.seed = seed
        self.reset()

    def reset(self):
        self.x = np.zeros(self.A.shape[0])
        self.rng = np.random.default_rng(self.seed)

    def step(self, u):
        self.x = self.A @ self.x + self.B * u
        xm, fm = self.C @ self.x
        xm += 1.6e-5 * self.rng.standard_normal()
        fm += 2.18 * self.rng.standard_normal()
        lx, lf = 7.6 / 2**18 * 7.89e-3, 7.6 / 2**18 * 1096
        return round(xm / lx) * lx, round(fm / lf) * lf


def make_setup(seed=0):
    try:
        from rths.emulator.setup import benchmark_setup
    except ImportError:
        return LocalSetup(seed)
    return benchmark_setup(dt=DT, seed=seed, noise=True, quantize=True)


@pytest.fixture(scope="module")
def blwn_result():
    return identify(make_setup(1), dt=DT, signal_kind="blwn", amplitude=1e-3,
                    band_hz=(0.1, 100.0), duration_s=20.0, orders=(0, 5), seed=3)


def _errors(model, f):
    g, _, _ = reference_plant()
    true = np.array([complex(g(2j * np.pi * fi)) for fi in f])
    ratio = model.frequency_response(f) / true
    return np.abs(20 * np.log10(np.abs(ratio))), np.abs(np.degrees(np.angle(ratio)))


def test_blwn_model_matches_true_frf_to_30hz(blwn_result):
    f = np.linspace(0.2, 30.0, 150)
    db, deg = _errors(blwn_result.model, f)
    assert db.max() < 1.0 and deg.max() < 5.0, (db.max(), deg.max())
    # the fitted poles are stable
    assert np.all(np.roots(blwn_result.model.den).real < 0)


def test_chirp_model_matches_true_frf_to_30hz():
    res = identify(make_setup(2), dt=DT, signal_kind="chirp", amplitude=0.5e-3,
                   band_hz=(0.2, 90.0), duration_s=20.0, orders=(0, 5))
    db, deg = _errors(res.model, np.linspace(0.5, 30.0, 120))
    assert db.max() < 1.0 and deg.max() < 5.0, (db.max(), deg.max())


def test_specimen_and_noise_estimates(blwn_result):
    m = blwn_result.model
    _, _, (me, ce, ke) = reference_plant()
    assert m.specimen["k"] == pytest.approx(ke, rel=0.01)
    assert m.specimen["m"] == pytest.approx(me, rel=0.03)
    # the force model (impedance times displacement model) matches the true force FRF
    _, gf, _ = reference_plant()
    f = np.linspace(0.5, 30, 50)
    true = np.array([complex(gf(2j * np.pi * fi)) for fi in f])
    ratio = m.force_frequency_response(f) / true
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 1.0
    assert m.noise_rms["x"] == pytest.approx(1.6e-5, rel=0.25)
    assert m.noise_rms["f"] == pytest.approx(2.18, rel=0.25)
    # the benchmark plant's phase delay is 25 ms at 1 Hz and 22.7 ms at 5 Hz (Silva et al. 2020)
    assert 0.022 < m.delay_estimate_s() < 0.0255


def test_fit_rational_recovers_exact_model_with_delay():
    g = ct.tf([3.0e4], [1.0, 90.0, 2.0e4]) * ct.tf([1.0, 50.0], [1.0, 200.0])
    tau = 2.0e-3
    f = np.linspace(0.5, 80, 200)
    h = np.array([complex(g(2j * np.pi * fi)) for fi in f]) * np.exp(-2j * np.pi * f * tau)
    num, den, tau_fit = fit_rational(FrequencyResponse(f, h), 1, 3, delay=True)
    np.testing.assert_allclose(np.roots(den), np.roots(g.den[0][0]), rtol=1e-4)
    assert tau_fit == pytest.approx(tau, rel=1e-3)
    np.testing.assert_allclose(num, [3.0e4, 1.5e6], rtol=1e-3)


def test_fit_rational_rejects_bad_orders():
    fr = FrequencyResponse(np.linspace(1, 10, 20), np.ones(20, dtype=complex))
    with pytest.raises(ValueError, match="orders"):
        fit_rational(fr, 3, 2)


def test_excitations_have_requested_level_and_band():
    x = band_limited_white_noise(2e-3, (5.0, 40.0), 20.0, DT, seed=4)
    core = x[4096:-4096]  # away from the end tapers
    assert np.std(core) == pytest.approx(2e-3, rel=0.05)
    f, p = signal.welch(x, fs=1 / DT, nperseg=4096)
    inside = p[(f > 8) & (f < 35)].mean()
    assert p[(f > 60) & (f < 200)].max() < 1e-3 * inside
    assert p[(f > 0.2) & (f < 2)].max() < 1e-2 * inside
    c = chirp(1e-3, (1.0, 20.0), 10.0, DT)
    assert np.max(np.abs(c)) == pytest.approx(1e-3, rel=1e-3)
    assert c[0] == 0.0 and abs(c[-1]) < 1e-9
    with pytest.raises(ValueError, match="band_hz"):
        chirp(1e-3, (1.0, 3000.0), 10.0, DT)
    with pytest.raises(ValueError, match="amplitude"):
        band_limited_white_noise(-1.0, (1.0, 20.0), 10.0, DT)


def test_model_file_round_trip(tmp_path, blwn_result):
    path = blwn_result.model.save(tmp_path / "model.json")
    assert json.loads(path.read_text())["format"] == "rths.identified-model/1"
    back = IdentifiedModel.load(path)
    f = np.array([1.0, 10.0, 30.0])
    np.testing.assert_allclose(back.frequency_response(f), blwn_result.model.frequency_response(f))
    assert back.specimen == blwn_result.model.specimen
    (tmp_path / "bad.json").write_text('{"num": [1]}')
    with pytest.raises(ValueError, match="identified model"):
        IdentifiedModel.load(tmp_path / "bad.json")
    (tmp_path / "notjson.json").write_text("hello")
    with pytest.raises(ValueError, match="not JSON"):
        IdentifiedModel.load(tmp_path / "notjson.json")


def test_state_space_realisation_matches_python_control(blwn_result):
    m = blwn_result.model
    a, b, c, d = m.state_space(with_force=True)
    f = np.array([0.5, 3.0, 20.0])
    for fi, hx, hf in zip(f, m.frequency_response(f), m.force_frequency_response(f)):
        s = 2j * np.pi * fi
        h = c @ np.linalg.solve(s * np.eye(a.shape[0]) - a, b) + d
        assert h[0, 0] == pytest.approx(hx, rel=1e-6)
        assert h[1, 0] == pytest.approx(hf, rel=1e-6)


_GOOD = {"format": "rths.identified-model/1", "num": [7.5e11],
         "den": [1.0, 435.7, 2.9e5, 8.05e7, 1.88e10, 7.5e11], "delay_s": 0.0,
         "specimen": {"m": 29.1, "c": 118.0, "k": 1.19e6}, "band_hz": [0.25, 80.0],
         "noise_rms": {"x": 1.6e-5, "f": 2.2}, "dt": 1 / 4096, "meta": {}}


@pytest.mark.parametrize("change, match", [
    ({"den": None}, r"field 'den' is missing"),
    ({"num": None}, r"field 'num' is missing"),
    ({"den": [1.0, float("nan"), 2.0]}, r"field 'den' holds NaN"),
    ({"num": "7.5e11"}, r"field 'num' must be a list of numbers"),
    ({"den": [0.0, 1.0, 2.0]}, r"field 'den' must start with a non-zero"),
    ({"num": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]}, r"field 'num' has more coefficients"),
    ({"den": [1.0, -3.0, 2.0]}, r"field 'den' has a root at s = 2.*not stable"),
    ({"num": [0.0]}, r"field 'num' is all zeros"),
    ({"delay_s": -1e-3}, r"field 'delay_s' must be >= 0"),
    ({"dt": 0}, r"field 'dt' must be positive"),
    ({"band_hz": [30.0, 1.0]}, r"field 'band_hz' must be \[low, high\] with low < high"),
    ({"specimen": {"m": 29.1, "k": 1.19e6}}, r"field 'specimen' lacks c"),
    ({"specimen": {"m": 29.1, "c": 118.0, "k": "stiff"}}, r"field 'specimen.k' must be a finite number"),
    ({"noise_rms": {"x": -1.0}}, r"field 'noise_rms.x' must be >= 0"),
])
def test_a_bad_model_file_fails_at_load_with_one_line(tmp_path, change, match):
    """Each bad field: a ValueError at load naming the file and the field, not LAPACK noise later."""
    data = dict(_GOOD)
    for key, value in change.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value
    path = tmp_path / "model.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=match) as err:
        IdentifiedModel.load(path)
    assert str(err.value).startswith(f"model file {path}:") and "\n" not in str(err.value)


def test_a_bad_model_file_is_one_line_from_the_cli(tmp_path, rths_user_error):
    data = dict(_GOOD)
    data.pop("den")
    path = tmp_path / "model.json"
    path.write_text(json.dumps(data))
    line = rths_user_error("benchmark", "vrths", "--controller", "model-based-fffb", "--model", str(path),
                           "--cases", "1", "--quiet")
    assert "field 'den' is missing" in line and str(path) in line


def test_the_good_model_file_loads_and_a_nan_model_is_refused(tmp_path):
    path = tmp_path / "model.json"
    path.write_text(json.dumps(_GOOD))
    m = IdentifiedModel.load(path)
    assert m.dc_gain() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="finite"):
        IdentifiedModel(num=[float("nan")], den=[1.0, 2.0])
