"""The shake-table experiment end to end: the goal (2x) on a short record, the JSON layout, the
plots, the test definition, the command line, and the table accelerometer over CAN."""

import argparse
import json

import numpy as np
import pytest

from rths.errors import UserError
from rths.experiments import shake_table as st
from rths.structures.ground_motion import GroundMotion, elcentro

EXAMPLE = __import__("pathlib").Path(__file__).resolve().parents[2] / "examples" / "shake_table.toml"


def short_record(seconds=14.0) -> GroundMotion:
    """The strong part of the built-in El Centro record (from 1 s), with 2 s of rest either side."""
    gm = elcentro()
    k0 = int(1.0 / gm.dt)
    return GroundMotion(gm.dt, gm.accel[k0:k0 + int(seconds / gm.dt)], "elcentro-short").padded(2.0, 2.0)


@pytest.mark.slow
def test_goal_met_on_a_short_record_with_the_benchmark_layout(tmp_path):
    out = st.run_shake_table_benchmark(record=short_record(10.0), identification_s=30.0,
                                       plot=tmp_path / "st")
    json.dumps(out)  # the JSON of `rths benchmark shake-table --json`
    assert set(out["specimens"]) == set(st.SPECIMENS)
    for name, r in out["specimens"].items():
        base, mb = r["baseline"], r["model_based"]
        for key in ("accel_nrms", "accel_peak", "spectrum_max_error", "accel_nrms_floor"):
            assert np.isfinite(base[key]) and np.isfinite(mb[key]), (name, key)
        assert not base["void"] and not mb["void"]
        assert r["ratio"] == pytest.approx(base["accel_nrms"] / mb["accel_nrms"])
        assert r["ratio"] >= st.GOAL_RATIO, name
        assert mb["accel_nrms"] > mb["accel_nrms_floor"]  # nothing beats the accelerometer's noise
    assert out["goal"]["met"]
    assert out["specimens"]["yielding"]["model_based"]["peak_ductility"] > 1.5  # it did yield
    assert out["specimens"]["yielding"]["identification"]["identification_peak_ductility"] < 1.0
    for path in out["plots"]:
        with open(path, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_scale_keeps_the_table_within_its_capacity():
    dt = 1 / 4096
    motion, scale, _ = st.table_motion(short_record(), dt)
    pk = motion.peaks()
    lim = st.TABLE_LIMITS
    assert max(pk["x_m"] / lim.stroke, pk["v_m_per_s"] / lim.velocity) == pytest.approx(0.8)
    motion2, scale2, _ = st.table_motion(short_record(), dt, scale=2 * scale)
    assert motion2.peaks()["x_m"] == pytest.approx(2 * pk["x_m"])
    with pytest.raises(UserError, match="scale"):
        st.table_motion(short_record(), dt, scale="big")


def test_definition_example_and_bad_fields(tmp_path):
    defn = st.load_definition(EXAMPLE)
    assert defn.experimental.specimen.payload == "two_storey"
    assert defn.controller.name == st.MODEL_BASED and defn.record.scale == "auto"
    bad = tmp_path / "bad.toml"
    bad.write_text(EXAMPLE.read_text().replace('payload = "two_storey"', 'payload = "three_storey"'))
    with pytest.raises(UserError, match="experimental.specimen.payload"):
        st.load_definition(bad)
    bad.write_text(EXAMPLE.read_text().replace('name = "model-based-mm"', 'name = "pid"'))
    with pytest.raises(UserError, match="controller.name: unknown shake-table controller 'pid'"):
        st.load_definition(bad)
    bad.write_text(EXAMPLE.read_text().replace("[record]", "[record]\nunits = 'g'"))
    with pytest.raises(UserError, match="record.units: unknown field"):
        st.load_definition(bad)
    bad.write_text(EXAMPLE.read_text().replace('mode = "lockstep"', 'mode = "realtime"'))
    with pytest.raises(UserError, match="test.mode"):
        st.load_definition(bad)


def test_definition_and_command_line_run(tmp_path):
    rec = tmp_path / "rec.csv"
    gm = short_record(4.0)
    np.savetxt(rec, np.column_stack([gm.time, gm.accel]), delimiter=",", header="time_s,accel_m_per_s2",
               comments="")
    defn = tmp_path / "bare.toml"
    defn.write_text(EXAMPLE.read_text().replace('payload = "two_storey"', 'payload = "bare"')
                    .replace('name = "elcentro"', 'name = "rec.csv"')  # relative to the definition
                    .replace("identification_s = 80.0", "identification_s = 15.0"))
    out = st.run_definition(defn)
    assert out["specimen"] == "bare" and out["ratio"] > st.GOAL_RATIO
    parser = argparse.ArgumentParser()
    st.add_arguments(parser)
    args = parser.parse_args(["--record", str(rec), "--specimens", "bare", "--identification-s", "15",
                              "--json",
                              str(tmp_path / "out.json"), "--quiet"])
    assert st.main(args) == 0
    data = json.loads((tmp_path / "out.json").read_text())
    assert data["specimens"]["bare"]["ratio"] > st.GOAL_RATIO
    with pytest.raises(UserError, match="specimens"):
        st.main(parser.parse_args(["--record", str(rec), "--specimens", "attic", "--quiet"]))


@pytest.mark.slow
def test_accelerometer_over_can(bus_url):
    """The table behind a real python-can bus: TPDO3 carries the acceleration the controller uses."""
    r = st.can_accelerometer_check(bus_url("virtual", "table"), duration_s=1.5)
    assert not r["can"].void
    assert r["peak_accel"] > 0.5  # the motion arrived, in m/s^2
    # against the in-process twin: the accelerations agree to the wire's resolution effects ...
    assert r["max_accel_difference"] < 0.01 * r["peak_accel"]
    assert r["max_command_difference"] < 1e-6
    # ... the commands sent are those the controller computes from the CAN accelerations ...
    assert r["replay_difference"] == 0.0
    # ... and without them it commands something else (here the multi-metric loop even diverges)
    assert r["without_accelerometer_difference"] > 1e-4 or r["blind"].void
