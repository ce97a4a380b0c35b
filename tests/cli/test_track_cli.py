"""``rths track``: tracking tests on the emulated benchmark setup."""

import json

import numpy as np
import pytest

from rths.cli import main
from rths.controllers.base import make_controller
from rths.sites.lab.tracking import run_tracking, tracking_metrics, trajectory

DT = 1.0 / 4096


def test_uncompensated_sine_shows_the_plant_delay():
    """Without compensation the benchmark plant lags 24-25 ms at 2 Hz (Silva et al. 2020)."""
    from rths.emulator.setup import benchmark_setup

    traj = trajectory("sine", dt=DT, amplitude=1e-3, freq_hz=2.0, duration_s=8.0)
    res = run_tracking(make_controller("none", DT), benchmark_setup(dt=DT, seed=1), traj)
    m, fr = tracking_metrics(res, traj.band_hz, sine_hz=2.0)
    assert 23.0 < m["delay_ms"] < 26.0
    assert 23.5 < m["sine_delay_ms"] < 25.5  # phase delay 25.0 ms at 1 Hz, 22.7 ms at 5 Hz
    assert abs(m["sine_magnitude_db"]) < 0.5
    # NRMS of a pure delay tau on a sine: 2 sin(pi f tau)
    # (the delay rule: NRMS of a delay tau on a sine is 2 sin(pi f tau)), plus noise
    tau = m["delay_ms"] * 1e-3
    assert m["nrms_percent"] == pytest.approx(100 * 2 * np.sin(np.pi * 2.0 * tau), rel=0.1)


def test_track_cli_model_based_fffb(tmp_path, capsys):
    model = tmp_path / "model.json"
    assert main(["identify", "--duration", "16", "--seed", "2", "--out", str(model), "--quiet"]) == 0
    out, png = tmp_path / "track.json", tmp_path / "track.png"
    rc = main(["track", "--controller", "model-based-fffb", "--model", str(model), "--signal", "chirp",
               "--band", "0.2,15", "--duration", "8", "--json", str(out), "--plot", str(png), "--quiet"])
    assert rc == 0
    data = json.loads(out.read_text())
    m = data["metrics"]
    # signed (a lead reads negative): the cross-correlation delay_ms cannot show a lead
    assert abs(m["equivalent_delay_ms"]) < 0.5
    assert m["magnitude_db_max_abs"] < 0.5
    assert len(data["frequency_response"]["f_hz"]) == len(data["frequency_response"]["phase_deg"])
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert "NRMS" in capsys.readouterr().out


def test_model_based_fffb_tracks_the_truth_within_the_goal(tmp_path):
    """The same chirp in process, where the truth is known: J2_true and J1_signed.

    ``nrms_percent`` of the CLI carries the sensor noise (J2); the tracking error of the true
    actuator displacement and the signed sub-sample delay are what the controller achieved.
    """
    from rths.analysis.criteria import nrms, signed_tracking_delay
    from rths.emulator.setup import benchmark_setup
    from rths.sites.lab.identification import identify_benchmark_plant

    model = identify_benchmark_plant(dt=DT, seed=2)
    traj = trajectory("chirp", dt=DT, amplitude=1e-3, band_hz=(0.2, 15.0), duration_s=8.0)
    res = run_tracking(make_controller("model-based-fffb", DT, model=model), benchmark_setup(dt=DT, seed=4), traj)
    assert not res.void
    truth = res.xm - res.sensor_error
    assert nrms(truth - res.xd, res.xd) < 1.0
    assert abs(signed_tracking_delay(res.xd, res.xm, DT)) < 0.25e-3
    # the uncompensated plant on the same chirp, for scale: tens of percent and 20+ ms
    bare = run_tracking(make_controller("none", DT), benchmark_setup(dt=DT, seed=4), traj)
    assert signed_tracking_delay(bare.xd, bare.xm, DT, max_lag=200) > 15e-3


def test_track_record_trajectory_is_the_reference_floor_response():
    from rths.structures.ground_motion import elcentro

    traj = trajectory("record", dt=DT, record=elcentro().scaled(0.4), case=1)
    assert 1e-3 < np.max(np.abs(traj.x)) < 7e-3  # within the stroke
    np.testing.assert_allclose(np.gradient(traj.x, DT), traj.v)


def test_track_cli_rejects_unknown_controller(capsys):
    assert main(["track", "--controller", "nope"]) == 2
    assert "unknown" in capsys.readouterr().err
