"""The MR damper experiments end to end on a short record: the semi-active RTHS, force tracking,
control-structure interaction, the test definition and the benchmark command."""

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

import rths.cli.mr_damper as mr_cli
import rths.experiments.mr_damper as mr
from rths.errors import UserError
from rths.seams import ExperimentalSite
from rths.structures.ground_motion import GroundMotion, elcentro

DT = 1 / mr.RATE_HZ
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "mr_damper_building.toml"


@pytest.fixture(scope="module")
def controller():
    """model-based-fffb from a 20-s identification at 1 A (the benchmark uses 40 s)."""
    model = mr.identify_damper_actuator(DT, 1.0, duration_s=20.0)
    return mr.design_actuator_controller("model-based-fffb", DT, model=model)


def _short_elcentro(seconds=10.0):
    gm = elcentro()
    return GroundMotion(gm.dt, gm.accel[: int(seconds / gm.dt)], "elcentro-short")


def test_site_carries_the_current_in_the_trial_and_is_an_experimental_site():
    controller = mr.design_actuator_controller("none", DT)
    site = mr.MRDamperSite(controller, mr.damper_setup(DT, seed=1))
    assert isinstance(site, ExperimentalSite)
    site.reset()
    site.set_trial(0, 0.0, 0.0, 0.0, aux=np.array([1.5]))
    site.set_trial(1, 0.0, 0.0, 0.0, aux=np.array([0.5]))  # the loop sends trial k + 1 first
    site.get_daq(0)
    assert site.setup.transfer_system.current_command == 1.5  # the set-point of step 0, not of 1
    site.get_daq(1)
    assert site.setup.transfer_system.current_command == 0.5
    for k in range(2, 200):
        site.set_trial(k, 0.0, aux=[1.5])
        site.get_daq(k)
    assert site.current == pytest.approx(1.5, rel=1e-3)
    site.reset()
    assert site.setup.transfer_system.current_command == 0.0
    with pytest.raises(ValueError, match="current"):
        from rths.emulator.setup import benchmark_setup

        mr.MRDamperSite(controller, benchmark_setup())


@pytest.fixture(scope="module")
def short_benchmark(controller):
    histories = {}
    record = _short_elcentro().scaled(0.4)
    entry = mr.record_entry(record, rate_hz=mr.RATE_HZ, seed=0, controller=controller, lqg=None,
                             strategies=mr.STRATEGIES, reference=True, histories=histories,
                             name="elcentro-short", progress=None)
    return {"records": {"elcentro-short": entry}}, histories


@pytest.mark.slow
def test_semiactive_building_orders_as_the_physics_says(short_benchmark):
    result, _ = short_benchmark
    entry = result["records"]["elcentro-short"]
    drift = {s: np.array(m["peak_drift_m"]) for s, m in entry.items()}
    assert not any(m["void"] for m in entry.values())
    # the damper helps at every storey, semi-active control more than passive-off
    assert np.all(drift["passive_off"] < drift["uncontrolled"])
    for s in ("clipped_optimal", "clipped_optimal_shaped"):
        assert np.all(drift[s] < drift["passive_off"]), s
    assert drift["passive_on"][0] < 0.5 * drift["passive_off"][0]
    # the actuator tracks the damper's displacement (model-based control) at every current
    for s in mr.STRATEGIES[1:]:
        assert entry[s]["J2"] < 8.0 and entry[s]["J2_true"] < entry[s]["J2"] + 1.0, s
    # the RTHS reproduces the building with an ideal actuator (the numerical reference)
    for s in ("passive_off", "passive_on", "clipped_optimal"):
        np.testing.assert_allclose(entry[s]["peak_drift_m"], entry[s]["ideal_actuator"]["peak_drift_m"],
                                   rtol=0.08, err_msg=s)
        assert max(entry[s]["rths_error_nrms_percent"]) < 10.0, s
    # the clipping law switches the current on and off many times a second
    assert entry["clipped_optimal"]["law_switches_per_s"] > 5.0
    goals = mr.benchmark_goals(result["records"])
    assert goals["semiactive_below_passive_off_every_storey"]["elcentro-short"]


@pytest.mark.slow
def test_plots_of_a_short_run(short_benchmark, tmp_path):
    from rths.experiments.mr_damper.plots import plot_all

    result, histories = short_benchmark
    traj = mr.force_tracking_trajectory(DT, duration_s=4.0, current_period_s=2.0)
    histories[("force_tracking", "clipped")] = mr.run_force_tracking("clipped", trajectory=traj,
                                                                     controller=mr.design_actuator_controller(
                                                                         "none", DT))
    paths = plot_all(result, histories, tmp_path / "mr")
    assert len(paths) == 4
    for p in paths:
        assert p.stat().st_size > 10_000


@pytest.mark.slow
def test_force_tracking_with_command_shaping_is_closest(controller):
    traj = mr.force_tracking_trajectory(DT, duration_s=6.0, current_period_s=3.0)
    nrms = {law: mr.run_force_tracking(law, controller=controller, trajectory=traj)["metrics"]["force_nrms_percent"]
            for law in mr.FORCE_LAWS}
    assert nrms["inverse_model_shaped"] < nrms["inverse_model"] < 10.0
    assert nrms["inverse_model_shaped"] < nrms["clipped"]


@pytest.mark.slow
def test_csi_delay_grows_with_the_current_and_model_based_control_keeps_tracking():
    out = mr.run_csi(currents=(0.0, 2.5), duration_s=8.0, identification_s=12.0)
    lo, hi = out["currents"]["0"], out["currents"]["2.5"]
    assert hi["frf"]["equivalent_delay_ms"] > lo["frf"]["equivalent_delay_ms"] + 3.0
    assert hi["tracking"]["none"]["delay_ms"] > lo["tracking"]["none"]["delay_ms"] + 3.0
    for entry in (lo, hi):
        fffb, none = entry["tracking"]["model-based-fffb"], entry["tracking"]["none"]
        assert abs(fffb["delay_ms"]) <= 2.0
        assert fffb["nrms_percent"] < 0.5 * none["nrms_percent"]
    assert set(out["frf_curves"]) == {"0", "2.5"}


@pytest.mark.slow
def test_example_test_definition_runs():
    import tomllib

    definition = tomllib.loads(EXAMPLE.read_text())
    definition["test"].update(duration_s=6.0)
    definition["identification"].update(duration_s=20.0)
    out = mr.run_definition(definition)
    assert out["strategy"] == "clipped_optimal_shaped" and out["test"] == "mr-damper-building"
    assert len(out["metrics"]["peak_drift_m"]) == 3 and not out["metrics"]["void"]
    bad = dict(definition, semiactive={"law": "skyhook"})
    with pytest.raises(UserError, match="skyhook"):
        mr.run_definition(bad)
    with pytest.raises(UserError, match="unknown sections"):
        mr.run_definition(dict(definition, extra={}))
    with pytest.raises(UserError, match="stiffness"):
        mr.run_definition(dict(definition, structure={"stiffness": 1.0}))
    # the definition's sections are those of rths run's schema where they apply
    from rths.config.definition import TestDefinition

    for section in ("test", "record", "controller", "identification", "experimental"):
        assert section in TestDefinition.model_fields


def _parser():
    parser = argparse.ArgumentParser(prog="rths benchmark")
    mr_cli.add_benchmark_parser(parser.add_subparsers(dest="problem"))
    return parser


def test_benchmark_command_rejects_bad_input_with_one_line(tmp_path):
    args = _parser().parse_args(["mr-damper", "--scale", "-1"])
    with pytest.raises(UserError, match="--scale"):
        mr_cli.benchmark_command(args)
    args = _parser().parse_args(["mr-damper", "--records", "kobe"])
    with pytest.raises(UserError, match="kobe.csv"):
        mr_cli.benchmark_command(args)
    args = _parser().parse_args(["mr-damper", "--record-dir", str(tmp_path / "none")])
    with pytest.raises(UserError, match="record-dir"):
        mr_cli.benchmark_command(args)


@pytest.mark.slow
def test_benchmark_command_writes_the_json_layout(tmp_path, capsys):
    gm = _short_elcentro(4.0)
    rec = tmp_path / "short.csv"
    rec.write_text("time_s,accel_m_per_s2\n" + "".join(f"{k * gm.dt},{a}\n" for k, a in enumerate(gm.accel)))
    out = tmp_path / "out.json"
    args = _parser().parse_args(["mr-damper", "--records", "short", "--record-dir", str(tmp_path),
                                 "--no-csi", "--no-force-tracking", "--no-reference", "--quiet",
                                 "--controller", "none", "--json", str(out)])
    assert mr_cli.benchmark_command(args) == 0
    data = json.loads(out.read_text())
    entry = data["records"]["short"]
    assert list(entry) == list(mr.STRATEGIES)
    for strategy, m in entry.items():
        assert len(m["peak_drift_m"]) == 3 and len(m["peak_accel_mps2"]) == 3
        assert ("J2" in m) and (m["J2"] is None) == (strategy == "uncontrolled")
    assert "semiactive_below_passive_off_every_storey" in data["goals"]
    assert "passive_off" in capsys.readouterr().out


def test_shaping_diagnostics_of_a_square_wave_target():
    # a target holding 2.5 A and 0 A for 50 ms each, the current following it exactly
    dwell = int(round(0.05 / DT))
    n = 40 * dwell                                         # whole dwells only
    target = np.where((np.arange(n) // dwell) % 2 == 0, 2.5, 0.0)
    drift = np.zeros((n, 3))
    drift[1000, :] = 1.0                                   # every storey peaks at step 1000
    x = np.cumsum(drift, axis=1)
    res = mr.SemiActiveResult("clipped_optimal", DT, x, np.zeros((n, 3)), current=target.copy(),
                              current_target=target, f_true=np.full(n, 1e5), desired_force=np.full(n, 2e5))
    d = mr.shaping_diagnostics(res)
    # over-driving at 5 A reaches 2.5 A after tau ln 2, back-driving at -5 A reaches 0 after tau ln 1.5
    assert d["rise_ms"] == pytest.approx(25.0 * np.log(2.0)) and d["fall_ms"] == pytest.approx(25.0 * np.log(1.5))
    assert d["target_dwell_ms_median"] == pytest.approx(1e3 * dwell * DT)
    assert d["target_on_fraction"] == pytest.approx(np.mean(target > 0))
    assert d["on_time_in_dwells_longer_than_rise"] == 1.0 and d["off_time_in_dwells_longer_than_fall"] == 1.0
    assert d["current_at_rating_fraction"] == pytest.approx(np.mean(target > 0))
    w = d["peak_window"][0]
    assert w["t_s"] == pytest.approx(1000 * DT) and w["desired_over_damper_force"] == pytest.approx(2.0)
    k = slice(1000 - int(round(0.5 / DT)), 1001)
    assert w["current_at_rating_fraction"] == pytest.approx(np.mean(target[k] > 0))


def test_weight_sweep_chooses_each_law_on_both_records_together():
    ctrl = mr.design_actuator_controller("none", DT)
    records = {"a": _short_elcentro(3.0).scaled(0.4), "b": _short_elcentro(2.0).scaled(0.6)}
    sweep = mr.weight_sweep(records, (0.3, 3.0), controller=ctrl)
    for law in mr.SHAPING_PAIR:
        worst = [max(sweep["records"][n][law][j]["normalised_peak_drift"] for n in records) for j in range(2)]
        assert sweep["best"][law]["q_drift"] == (0.3, 3.0)[int(np.argmin(worst))]
        assert sweep["best"][law]["worst_normalised_peak_drift"] == min(worst)
        for n in records:
            row = sweep["records"][n][law][0]
            assert row["normalised_peak_drift"] == pytest.approx(max(row["normalised_drift"]))
            assert row["shaping"]["rise_ms"] > 0 and row["law_switches_per_s"] > 0
    goals = sweep["goals"]
    assert set(goals["shaped_below_clipped_same_weight_normalised_peak_drift"]["a"]) == {"0.3", "3"}
    with pytest.raises(ValueError, match="q_values"):
        mr.weight_sweep(records, (0.0,), controller=ctrl)


def test_oil_column_study_a_stiffer_column_tracks_the_shaped_law_better(tmp_path):
    """The shaped law's fast force changes cost tracking through the oil column's give, F / k_oil:
    with a column ten times stiffer (the controller identified again on it) the same RTHS tracks
    the shaped law better, and a run made already with the lab's actuator is reused, not rerun."""
    records = {"elcentro": _short_elcentro(6.0).scaled(0.4)}
    study = mr.oil_column_study(records, (1.0, 10.0))
    assert study["oil_column_N_per_m"][1] == pytest.approx(10 * study["oil_column_N_per_m"][0])
    lab, stiff = (study["records"]["elcentro"][key] for key in ("1", "10"))
    shaped = "clipped_optimal_shaped"
    assert not lab[shaped]["void"] and not stiff[shaped]["void"]
    assert stiff[shaped]["J2_true"] < 0.8 * lab[shaped]["J2_true"]
    for entry in (lab, stiff):
        for law in mr.SHAPING_PAIR:
            assert 0 < entry[law]["normalised_peak_drift"] < 1   # the damper reduces the drift
    assert set(study["goals"]) == {"1", "10"}
    from rths.experiments.mr_damper.plots import plot_oil_column_study

    png = plot_oil_column_study(study, {"elcentro": {shaped: 0.7}}, tmp_path / "oil.png")
    assert png.stat().st_size > 10_000
    done = {("elcentro", law): {"void": False, "peak_drift_m": [1.0, 1.0, 1.0], "J2": 9.0, "J2_true": 9.0}
            for law in mr.SHAPING_PAIR}
    again = mr.oil_column_study(records, (1.0,), done=done)
    assert again["records"]["elcentro"]["1"][shaped]["J2_true"] == 9.0
    with pytest.raises(ValueError, match="factors"):
        mr.oil_column_study(records, (0.0,))
