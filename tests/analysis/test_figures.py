"""Figures written from small real data: a recorded MCAP file (a pure-delay tracker with its loop
timing), an identification of a second-order plant simulated by scipy, a short benchmark run.
Each PNG is read back: its pixel size is the figure's, and it is not blank."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib import image
from scipy import signal

from rths.analysis.plots import plot_frequency_responses, plot_identification, plot_tracking
from rths.analysis.recording import loop_arrays, read_recording
from rths.analysis.recording_plots import plot_loop_timing, plot_recording, plot_tracking_response
from rths.experiments.benchmark_plots import plot_benchmark
from rths.identification.frequency_response import tracking_response
from rths.identification.siso import excitation, identify_from_record
from rths.sites.recording.recorder import Recorder

DT = 1 / 1024


def assert_figure(path, size_in):
    """A PNG of ``size_in`` inches at 110 dpi with something drawn on it."""
    img = image.imread(str(path))
    w, h = size_in
    assert img.shape[:2] == (round(h * 110), round(w * 110)), img.shape
    ink = np.mean(img[..., :3] < 0.9)        # share of pixels that are not (near) white
    assert ink > 0.01, f"{path} is blank"


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """x_m = x_d delayed by 5 samples, a spring force, and a late tick every 500 steps."""
    path = tmp_path_factory.mktemp("rec") / "exp.mcap"
    n = 4096
    k = np.arange(n)
    xd = 1e-3 * np.sin(2 * np.pi * 2.0 * DT * k) + 2e-4 * np.sin(2 * np.pi * 11.0 * DT * k)
    xm = np.concatenate([np.zeros(5), xd[:-5]])
    with Recorder(path, "exp", dt=DT) as rec:
        for i in range(n):
            rec.log_trial(i, i * DT, xd[i])
            if i + 1 < n:
                rec.log_daq(i, (i + 1) * DT, xm[i + 1], 1.0e6 * xm[i + 1])
            rec.log_timing(i, i * DT, 3e-5 + (2e-3 if i % 500 == 0 else 0.0), late=i % 500 == 0)
    return path


def test_every_figure_of_a_recording(recording, tmp_path):
    out = plot_recording(read_recording(recording), tmp_path / "figs")
    assert set(out) == {"tracking", "error", "hysteresis", "tracking_response", "timing"}
    sizes = {"tracking": (9, 4), "error": (10, 4), "hysteresis": (6, 5), "tracking_response": (8, 8),
             "timing": (11, 4)}
    for name, path in out.items():
        assert path.parent == tmp_path / "figs"
        assert_figure(path, sizes[name])


def test_a_record_too_short_to_estimate_and_a_timing_verdict(recording, tmp_path):
    a = loop_arrays(read_recording(recording))
    short = {**a, "xd": a["xd"][:8], "xm": a["xm"][:8], "t": a["t"][:8]}
    assert_figure(plot_tracking_response(short, tmp_path / "short.png"), (8, 8))   # says why on the figure
    timing = {"exp": {"k": np.arange(100), "lateness": np.full(100, 1e-5)}}
    assert_figure(plot_loop_timing(timing, DT, tmp_path / "t.png", ("pass", "no late tick")), (11, 4))


def test_tracking_and_frequency_response_figures(recording, tmp_path):
    a = loop_arrays(read_recording(recording))
    fr = tracking_response(a["xd"], a["xm"], 1 / DT, nperseg=1024)
    assert_figure(plot_tracking(a["t"], a["xd"], a["xm"], fr, tmp_path / "tr.png", band_hz=(0.5, 30.0)), (8, 9))
    curves = {"x_m / x_d": (fr.f_hz[1:], fr.response[1:]),
              "delay 5 samples": (fr.f_hz[1:], np.exp(-2j * np.pi * fr.f_hz[1:] * 5 * DT))}
    assert_figure(plot_frequency_responses(curves, tmp_path / "fr.png", title="delay", f_lines=(2.0, 11.0)), (8, 7))


def test_identification_figure_of_a_simulated_plant(tmp_path):
    u = excitation("blwn", 0.4e-3, (0.5, 60.0), 8.0, DT, seed=1)
    wn, z = 2 * np.pi * 20.0, 0.4
    plant = signal.cont2discrete(([wn**2], [1, 2 * z * wn, wn**2]), DT, method="zoh")
    xm = signal.lfilter(plant[0].ravel(), plant[1], u)
    res = identify_from_record(u, xm, 1.0e6 * xm, dt=DT, amplitude=0.4e-3, band_hz=(0.5, 60.0), duration_s=8.0,
                               orders=(0, 2), nperseg=2048)
    assert_figure(plot_identification(res, tmp_path / "id.png"), (8, 7))


def test_benchmark_figure_of_a_short_case(tmp_path):
    from rths.experiments.vrths import run_case
    from rths.structures.ground_motion import GroundMotion, elcentro

    g = elcentro()
    record = GroundMotion(dt=g.dt, accel=g.accel[:100], name="elcentro-2s").scaled(0.4)
    results = {1: run_case(1, "pi-lead", record, rate_hz=1024)}
    assert_figure(plot_benchmark(results, tmp_path / "b.png", title="case 1, 2 s"), (4.2, 8))
