"""The MR damper test through the distributed sites: the building and its semi-active law in the
numerical site's process, the damper in the lab's, the current set-point carried over zenoh with
every trial (``examples/mr_damper_sites.toml``)."""

import json
from pathlib import Path

import numpy as np
import pytest

from rths.cli import main
from rths.config.definition import load_test, parse_test
from rths.errors import UserError
from rths.experiments import experiment_kind
from rths.experiments import mr_damper as mr
from rths.structures.ground_motion import GroundMotion, load_record

EXAMPLE = Path(__file__).parents[2] / "examples" / "mr_damper_sites.toml"
DT = 1.0 / mr.RATE_HZ
SECONDS = 4.0


@pytest.fixture(scope="module")
def model():
    return mr.identify_damper_actuator(DT, 1.0, duration_s=20.0)


def _definition(tmp_path, model, *, law="clipped-optimal", shaping=True, setup="emulated", name="mrd"):
    """The example, shortened to a few seconds in lockstep, with a given controller model."""
    text = EXAMPLE.read_text()
    text = text.replace('name = "mr-damper-sites"', f'name = "{name}"')
    text = text.replace('mode = "realtime"', f'mode = "lockstep"\nduration_s = {SECONDS}')
    text = text.replace('name = "model-based-fffb"', f'name = "model-based-fffb"\nmodel = "{tmp_path / "model.json"}"')
    text = text.replace('setup = "emulated"', f'setup = "{setup}"')
    text = text.replace('law = "clipped-optimal"', f'law = "{law}"')
    text = text.replace("command_shaping = true", f"command_shaping = {str(shaping).lower()}")
    model.save(tmp_path / "model.json")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _summary(tmp_path, path):
    out = tmp_path / f"{path.stem}.json"
    code = main(["run", str(path), "--runs-dir", str(tmp_path / "runs"), "--json", str(out), "--quiet"])
    return code, json.loads(out.read_text())


def _record(seconds: float) -> GroundMotion:
    gm = load_record("elcentro").scaled(0.4).resampled(mr.RATE_HZ)
    n = int(round(seconds * mr.RATE_HZ))
    return GroundMotion(gm.dt, gm.accel[:n], gm.name, gm.source, gm.scale)


def test_the_example_is_a_distributed_test_and_the_one_process_examples_stay_so():
    import tomllib

    assert experiment_kind(tomllib.loads(EXAMPLE.read_text())) is None
    defn = load_test(EXAMPLE)
    assert defn.structure.kind == "mr-damper-building"
    assert defn.semiactive.command_shaping and defn.experimental.driver.node_id == 2
    one = EXAMPLE.parent / "mr_damper_building.toml"
    assert experiment_kind(tomllib.loads(one.read_text())) == "mr-damper"


def test_the_damper_test_defaults_to_a_dissipative_specimen_s_energy_threshold():
    from rths.analysis.energy import DEFAULT_THRESHOLD, DISSIPATIVE_THRESHOLD

    damper = {"structure": {"kind": "mr-damper-building"}, "experimental": {"specimen": {"kind": "mr_damper"}}}
    assert parse_test(damper).safety.energy_threshold == DISSIPATIVE_THRESHOLD == 0.5
    assert parse_test({**damper, "safety": {"energy_threshold": 0.3}}).safety.energy_threshold == 0.3
    assert parse_test({}).safety.energy_threshold == DEFAULT_THRESHOLD == 0.2


@pytest.mark.parametrize("change, field", [
    ({"experimental": {"setup": "emulated", "specimen": {"kind": "mr_damper"}}}, "go together"),
    ({"structure": {"kind": "mr-damper-building"}}, "go together"),
    ({"experimental": {"setup": "emulated", "driver": {"time_constant": 0.02}}}, "experimental: driver"),
    ({"semiactive": {"law": "clipped-optimal"}}, "semiactive"),
    ({"structure": {"kind": "mr-damper-building"}, "experimental": {"specimen": {"kind": "mr_damper"}},
      "semiactive": {"law": "passive-on", "command_shaping": True}}, "command_shaping applies"),
    ({"identification": {"current_A": 1.0}}, "identification.current_A"),
    ({"structure": {"damping": 0.02}}, "structure: damping"),
    ({"structure": {"kind": "mr-damper-building"}, "experimental": {"specimen": {"kind": "mr_damper"},
                                                                     "driver": {"rated_current": -1}}},
     "experimental.driver.rated_current"),
])
def test_a_wrong_mr_damper_field_is_named(change, field):
    with pytest.raises(UserError, match=field.replace(".", r"\.")):
        parse_test(change)


def test_lockstep_over_zenoh_equals_the_one_process_experiment(tmp_path, model):
    """Real processes, zenoh on 127.0.0.1: clipped-optimal with command shaping, 4 s of El Centro
    x0.4.  The experiment's own one-process runner (``run_building``: ``MRDamperSite``, the law's
    output handed over in memory) with the same controller model and noise seed gives the same
    building: the current set-point crossed the link with its trial, every step.  Without it the
    damper would run passive-off, whose first-storey drift is 25 % larger here."""
    code, summary = _summary(tmp_path, _definition(tmp_path, model))
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    crit = summary["criteria"]
    ctrl = mr.design_actuator_controller("model-based-fffb", DT, model=model)
    local = mr.run_building(_record(SECONDS), "clipped_optimal_shaped", controller=ctrl, seed=0)
    np.testing.assert_allclose(crit["peak_drift_m"], local.metrics["peak_drift_m"], rtol=1e-9)
    np.testing.assert_allclose(crit["peak_accel_mps2"], local.metrics["peak_accel_mps2"], rtol=1e-9)
    assert crit["J2"] == pytest.approx(local.metrics["J2"], rel=1e-9)
    ctrl = mr.design_actuator_controller("model-based-fffb", DT, model=model)
    off = mr.run_building(_record(SECONDS), "passive_off", controller=ctrl, seed=0)
    assert off.metrics["peak_drift_m"][0] > 1.1 * crit["peak_drift_m"][0]
    # the peak drifts are judged against the uncontrolled building under the same motion
    unc = mr.run_uncontrolled(_record(SECONDS))
    np.testing.assert_allclose(crit["uncontrolled_peak_drift_m"], unc.metrics["peak_drift_m"], rtol=1e-12)
    entry = {"uncontrolled": unc.metrics, "clipped_optimal_shaped": local.metrics}
    assert crit["normalised_peak_drift"] == pytest.approx(mr.normalised_peak_drift(entry, "clipped_optimal_shaped"),
                                                          rel=1e-9)
    assert summary["actuators"] and (Path(summary["run_dir"]) / "numerical.mcap").is_file()
    # the lab's recording has the set-point in force at every step: the law's, step for step
    from rths.analysis.recording import read_recording

    trial = read_recording(Path(summary["run_dir"])).sites["experimental"].stream("trial")
    m = local.current_command.size
    assert trial["aux"].shape[1] == 1 and np.count_nonzero(local.current_command[:m]) > 50
    np.testing.assert_allclose(trial["aux"][:m, 0], local.current_command, rtol=1e-12, atol=1e-12)


def test_over_can_the_driver_node_takes_the_setpoints_from_the_link(tmp_path, model):
    """The lab behind CAN (the actuator's node 1, the current driver's node 2 in an rths emulator
    process on a private ff11:: group), passive-on: the driver holds the rated 2.5 A, and the
    building matches the one-process CAN-free run to the wire's rounding."""
    code, summary = _summary(tmp_path, _definition(tmp_path, model, law="passive-on", shaping=False, setup="can",
                                                   name="mrd-can"))
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    ctrl = mr.design_actuator_controller("model-based-fffb", DT, model=model)
    local = mr.run_building(_record(SECONDS), "passive_on", controller=ctrl, seed=0)
    np.testing.assert_allclose(summary["criteria"]["peak_drift_m"], local.metrics["peak_drift_m"], rtol=1e-3)
    ctrl = mr.design_actuator_controller("model-based-fffb", DT, model=model)
    off = mr.run_building(_record(SECONDS), "passive_off", controller=ctrl, seed=0)
    assert off.metrics["peak_drift_m"][0] > 1.1 * summary["criteria"]["peak_drift_m"][0]


def test_continuous_testing_hands_the_damper_its_current(tmp_path, model):
    """Continuous testing (the lab's clock paced by the data) carries each trial's current set-point
    to the damper too: passive-on, 1 s in real time, the lab's recording holds the rated 2.5 A in
    force at every step it published."""
    text = _definition(tmp_path, model, law="passive-on", shaping=False, name="mrd-cont").read_text()
    text = text.replace('mode = "lockstep"', 'mode = "realtime"').replace(f"duration_s = {SECONDS}", "duration_s = 1.0")
    path = tmp_path / "mrd-cont.toml"
    path.write_text(text)
    out = tmp_path / "cont.json"
    code = main(["run", str(path), "--runs-dir", str(tmp_path / "runs"), "--json", str(out), "--quiet",
                 "--policy", "continuous"])
    summary = json.loads(out.read_text())
    assert code == 0 and summary["state"] == "completed", summary["reason"]
    assert summary["loop"]["policy"] == "continuous"
    from rths.analysis.recording import read_recording

    trial = read_recording(Path(summary["run_dir"])).sites["experimental"].stream("trial")
    assert trial["k"].size == 1024
    np.testing.assert_array_equal(trial["aux"][:, 0], 2.5)
