"""The MR damper experiments' building blocks (rths.experiments.mr_damper.runs) against closed
forms and scipy: the shaped current transitions of a first-order driver (solve_ivp), the
uncontrolled building's metrics (lsim), the force-tracking trajectory (its formula, and a
damper that dissipates), record lookup."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, signal

from rths.emulator.mr_damper import LARGE_SCALE_DRIVER
from rths.experiments.mr_damper.model import SemiActiveResult, building
from rths.experiments.mr_damper.runs import (
    force_tracking_trajectory,
    load_record_by_name,
    run_uncontrolled,
    shaping_diagnostics,
)
from rths.structures.ground_motion import GroundMotion, elcentro


def _transition_time(i0, setpoint, target, tau):
    """Time for i' = (setpoint - i)/tau to go from i0 to target, by solve_ivp with an event."""
    event = lambda t, i: i[0] - target  # noqa: E731
    event.terminal = True
    sol = integrate.solve_ivp(lambda t, i: (setpoint - i) / tau, (0, 10 * tau), [i0], events=event,
                              rtol=1e-10, atol=1e-12)
    return sol.t_events[0][0]


def test_shaped_transitions_and_dwells():
    tau, rated, span = LARGE_SCALE_DRIVER.time_constant, LARGE_SCALE_DRIVER.rated_current, LARGE_SCALE_DRIVER.setpoint_range
    dt = 1e-3
    # target: off 100 ms, on 30 ms, off 20 ms, on 250 ms (0.4 s), three storeys peaking at 50, 200, 390 ms
    target = np.concatenate([np.zeros(100), np.full(30, rated), np.zeros(20), np.full(250, rated)])
    n = target.size
    drift = np.zeros((n, 3))
    drift[[50, 200, 390], [0, 1, 2]] = [0.01, -0.02, 0.03]
    force = np.full(n, 1e5)
    res = SemiActiveResult("clipped_optimal_shaped", dt, np.cumsum(drift, axis=1), np.zeros((n, 3)),
                           current=target.copy(), current_target=target, f_true=force, desired_force=2 * force)
    d = shaping_diagnostics(res, window_s=0.05)
    # over-driving at the set-point range to the rating; back-driving from the rating to zero
    assert d["rise_ms"] == pytest.approx(1e3 * _transition_time(0.0, span, rated, tau), rel=1e-6)
    assert d["fall_ms"] == pytest.approx(1e3 * _transition_time(rated, -span, 0.0, tau), rel=1e-6)
    assert d["target_on_fraction"] == pytest.approx(280 / 400)
    assert d["target_dwell_ms_median"] == pytest.approx(1e3 * dt * np.median([100, 30, 20, 250]))
    rise = d["rise_ms"] / 1e3
    assert d["on_time_in_dwells_longer_than_rise"] == pytest.approx(
        sum(m for m in (30, 250) if m * dt >= rise) / 280)
    assert d["current_at_rating_fraction"] == pytest.approx(280 / 400)
    assert [w["desired_over_damper_force"] for w in d["peak_window"]] == pytest.approx([2.0] * 3)


def test_uncontrolled_building_metrics_match_lsim():
    gm = elcentro()
    record = GroundMotion(gm.dt, gm.accel[: int(4.0 / gm.dt)], "elcentro-4s").scaled(0.4)
    res = run_uncontrolled(record, rate_hz=512.0)
    s = building()
    Minv = np.linalg.inv(s.M)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ s.K, -Minv @ s.C]])
    B = np.vstack([np.zeros((3, 1)), -np.ones((3, 1))])
    t = res.t
    ag = record.resampled(512.0).accel[: t.size]
    _, x, _ = signal.lsim(signal.StateSpace(A, B, np.hstack([np.eye(3), np.zeros((3, 3))]), np.zeros((3, 1))), ag, t)
    drift = np.diff(np.column_stack([np.zeros(t.size), x]), axis=1)
    assert res.metrics["peak_drift_m"] == pytest.approx(np.abs(drift).max(axis=0), rel=1e-3)
    assert res.metrics["rms_drift_m"] == pytest.approx(drift.std(axis=0), rel=1e-3)
    assert res.metrics["J2"] is None and not res.metrics["void"]


def test_force_tracking_trajectory_is_its_formula_and_dissipates():
    tr = force_tracking_trajectory(duration_s=3.0, current_period_s=3.0)
    t, dt = tr["t"], tr["dt"]
    assert t.size == 3 * 1024 and tr["x"][0] == 0.0 and abs(tr["x"][-1]) < 1e-12
    mid = slice(int(1.0 / dt), int(2.0 / dt))                          # past the 1-s ramps
    np.testing.assert_allclose(tr["x"][mid], 0.02 * np.sin(2 * np.pi * t[mid]), atol=1e-12)
    np.testing.assert_allclose(tr["current"], 0.5 * 2.5 * (1 - np.cos(2 * np.pi * t / 3.0)))
    dissipated = np.sum(tr["force"] * tr["v"]) * dt
    assert dissipated > 0                                              # a passive device
    assert 1e4 < np.abs(tr["force"]).max() < 2.5e5                     # a 200 kN-class damper


def test_records_by_name(tmp_path):
    rows = "".join(f"{0.01 * i:.2f},{0.1 * math.sin(i):.6f}\n" for i in range(10))
    (tmp_path / "kobe.csv").write_text("time_s,accel_g\n" + rows)
    kobe = load_record_by_name("kobe", tmp_path)
    assert kobe.name == "kobe" and kobe.dt == pytest.approx(0.01)
    assert kobe.accel[1] == pytest.approx(0.1 * math.sin(1) * 9.80665, rel=1e-5)   # g to m/s^2
    assert load_record_by_name("elcentro").dt == pytest.approx(0.02)
    with pytest.raises(ValueError, match=r"record 'kobe': no kobe.csv; give --record-dir"):
        load_record_by_name("kobe")
