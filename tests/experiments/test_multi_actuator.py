"""The multi-actuator benchmark end to end on a short record, its test definition, and the CAN wire."""

import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rths.experiments.multi_actuator import MultiActuatorTest, from_definition, run_can_check, run_multi_actuator_benchmark
from rths.sites.lab.identification import identify_mimo

# each file identifies the three-actuator lab once (about 10-40 s on a loaded 2-core machine)
pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "multi_actuator.toml"
SHORT = MultiActuatorTest(duration_s=4.0, identification_s=10.0)


@pytest.fixture(scope="module")
def model():
    return identify_mimo(SHORT.setup(), dt=SHORT.dt, duration_s=10.0, seed=11).model


def test_mimo_beats_decentralised_on_every_actuator():
    # identification, both designs and the tracking test, measured in the same run
    res = run_multi_actuator_benchmark(SHORT, hybrid=False, nonlinear=False)
    dec, mimo = res["decentralised"], res["mimo"]
    assert not dec["void"] and not mimo["void"]
    for d, m, floor in zip(dec["J2_true"], mimo["J2_true"], mimo["J2_floor"]):
        assert m < d            # the goal: lower J2_true on every actuator
        assert m < 0.5 * d      # and by a margin, not by noise
        assert floor > m        # J2 (measured) is dominated by the sensor floor; J2_true is not
    assert res["goal_met"]
    assert res["identification"]["states"] == 15
    assert max(res["closed_loop_radius"].values()) < 1.0


def test_degrading_frame_and_hybrid_sections(model):
    test = replace(SHORT, duration_s=2.0)
    res = run_multi_actuator_benchmark(test, model=model)
    nl = res["nonlinear"]
    assert min(nl["mimo"]["final_stiffness_factor"]) < 0.999  # the frame softened during the test
    assert nl["mimo"]["rediscretisations"] > 1
    assert all(m < d for d, m in zip(nl["decentralised"]["J2_true"], nl["mimo"]["J2_true"]))
    assert not res["hybrid"]["mimo"]["void"]
    assert res["hybrid"]["mimo"]["J2_true"] is not None  # ran to the end (2 s: too small a response for NRMS figures)


def test_can_wire_matches_in_process(model):
    # the same MIMO test through three CiA 408 nodes on a virtual CAN bus: the wire carries
    # displacements in nanometres, so the loops differ by that rounding, which now and then
    # moves a converter reading by one LSB (0.23 um)
    out = run_can_check(SHORT, model, url="virtual:mimo-test", duration_s=0.25)
    assert not out["void"] and out["steps"] == int(0.25 * 4096) + 1
    assert out["max_abs_xm_difference_m"] < 1e-6
    np.testing.assert_allclose(out["J2_can"], out["J2_in_process"], atol=0.05)


def test_example_definition_parses():
    test = from_definition(tomllib.loads(EXAMPLE.read_text()))
    assert test == MultiActuatorTest()  # the example spells out the defaults


def test_definition_errors_name_the_field():
    with pytest.raises(ValueError, match=r"\[record\].*unknown key.*'scal'"):
        from_definition({"record": {"scal": 0.2}})
    with pytest.raises(ValueError, match="specimen.kind"):
        from_definition({"experimental": {"specimen": {"kind": "spring"}}})
    with pytest.raises(ValueError, match="numerical_mass_kg"):
        from_definition({"structure": {"numerical_mass_kg": -1}})
    with pytest.raises(ValueError, match=r"\[structure\] kind"):
        from_definition({"structure": {"kind": "vrths"}})
    with pytest.raises(ValueError, match="unknown table"):
        from_definition({"run": {}})
    with pytest.raises(ValueError, match=r"\[controller\] options.*'tau'"):
        from_definition({"controller": {"options": {"tau": 0.02}}})


def test_command_line_entry(model, tmp_path, capsys):
    # what `rths benchmark multi-actuator` runs (the lead's CLI registers add_arguments/run_cli)
    import argparse
    import json

    from rths.experiments.multi_actuator import add_arguments, run_cli

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    path = model.save(tmp_path / "mimo.json")
    out = tmp_path / "out.json"
    args = parser.parse_args(["--definition", str(EXAMPLE), "--duration", "0.5", "--model", str(path),
                              "--no-nonlinear", "--json", str(out), "--plot", str(tmp_path / "fig")])
    assert run_cli(args) == 0
    res = json.loads(out.read_text())
    assert set(res["decentralised"]) >= {"J1", "J2", "J2_true", "J3"} and len(res["mimo"]["J2_true"]) == 3
    assert (tmp_path / "fig_transfer.png").stat().st_size > 0 and (tmp_path / "fig_tracking.png").exists()
    assert "J2_true reduction by MIMO" in capsys.readouterr().out
