"""The MR damper studies' evaluation (rths.experiments.mr_damper.studies): the normalised peak
drift of Ohtori, Christenson, Spencer & Dyke (2004, J1) and the benchmark goals, computed by hand
on small entries; one short record entry run for real (ideal-actuator reference alongside)."""

from __future__ import annotations

import numpy as np
import pytest

from rths.experiments.mr_damper.lab import design_actuator_controller
from rths.experiments.mr_damper.studies import (
    benchmark_goals,
    ideal_normalised_peak_drift,
    normalised_peak_drift,
    record_entry,
)
from rths.structures.ground_motion import GroundMotion, elcentro

UNC = [0.04, 0.03, 0.02]


def _entry(clipped, shaped, passive_off=(0.03, 0.025, 0.018), ideal_shaped=None, ideal_clipped=None):
    e = {"uncontrolled": {"peak_drift_m": UNC}, "passive_off": {"peak_drift_m": list(passive_off)},
         "clipped_optimal": {"peak_drift_m": list(clipped)}, "clipped_optimal_shaped": {"peak_drift_m": list(shaped)}}
    if ideal_clipped is not None:
        e["clipped_optimal"]["ideal_actuator"] = {"peak_drift_m": list(ideal_clipped)}
        e["clipped_optimal_shaped"]["ideal_actuator"] = {"peak_drift_m": list(ideal_shaped)}
    return e


def test_normalised_peak_drift_is_ohtoris_j1():
    e = _entry(clipped=(0.02, 0.024, 0.01), shaped=(0.018, 0.02, 0.012))
    assert normalised_peak_drift(e, "clipped_optimal") == pytest.approx(max(0.02 / 0.04, 0.024 / 0.03, 0.01 / 0.02))
    assert normalised_peak_drift(e, "clipped_optimal_shaped") == pytest.approx(0.02 / 0.03)
    assert normalised_peak_drift({"passive_off": {"peak_drift_m": UNC}}, "passive_off") is None  # no uncontrolled
    e["passive_off"]["void"] = True
    assert normalised_peak_drift(e, "passive_off") is None
    assert ideal_normalised_peak_drift(e, "clipped_optimal") is None


def test_benchmark_goals_per_record():
    good = _entry(clipped=(0.02, 0.024, 0.015), shaped=(0.018, 0.02, 0.012),
                  ideal_clipped=(0.02, 0.02, 0.01), ideal_shaped=(0.019, 0.019, 0.009))
    mixed = _entry(clipped=(0.02, 0.024, 0.015), shaped=(0.021, 0.02, 0.012),   # storey 1 worse
                   passive_off=(0.03, 0.02, 0.018))                              # storey 2 beats semi-active
    g = benchmark_goals({"good": good, "mixed": mixed})
    assert g["semiactive_below_passive_off_every_storey"] == {"good": True, "mixed": False}
    assert g["shaped_below_clipped_every_storey"] == {"good": True, "mixed": False}
    assert g["shaped_below_clipped_normalised_peak_drift"] == {"good": True, "mixed": True}  # 0.67 < 0.8
    assert g["shaped_below_clipped_normalised_peak_drift_ideal_actuator"] == {"good": True}


def test_a_short_record_entry_runs_each_strategy_and_its_ideal_reference():
    gm = elcentro()
    record = GroundMotion(gm.dt, gm.accel[: int(1.0 / gm.dt)], "elcentro-1s").scaled(0.4)
    seen, histories = [], {}
    none = design_actuator_controller("none", 1 / 512.0)   # no identification needed
    entry = record_entry(record, rate_hz=512.0, seed=0, controller=none, lqg=None,
                         strategies=("uncontrolled", "passive_on"), reference=True, histories=histories,
                         name="ec", progress=lambda name, s, m: seen.append((name, s)))
    assert seen == [("ec", "uncontrolled"), ("ec", "passive_on")]
    assert set(histories) == {("ec", "uncontrolled"), ("ec", "passive_on"), ("ec", "passive_on", "ideal")}
    on = entry["passive_on"]
    assert "ideal_actuator" in on and len(on["rths_error_nrms_percent"]) == 3
    assert np.all(np.isfinite(on["rths_error_nrms_percent"]))
    assert ideal_normalised_peak_drift(entry, "passive_on") == pytest.approx(
        max(np.array(on["ideal_actuator"]["peak_drift_m"]) / np.array(entry["uncontrolled"]["peak_drift_m"])))
