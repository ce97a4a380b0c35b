"""``rths analyze`` (analyze_main) on a recorded run directory: the JSON's criteria equal the live
summary's, the figures are written, user mistakes are one clear error."""

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from rths.errors import UserError
from rths.sites.recording.analyze import add_analyze_arguments, analyze_main
from rths.sites.recording.recorder import Recorder, record_run
from rths.structures.ground_motion import GroundMotion, elcentro


def _args(*argv):
    return add_analyze_arguments(argparse.ArgumentParser()).parse_args([str(a) for a in argv])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A run directory as ``rths run`` leaves it: one MCAP per site and summary.json."""
    from rths.experiments.vrths import run_case

    g = elcentro()
    res = run_case(1, "pi-lead", GroundMotion(dt=g.dt, accel=g.accel[:300]).scaled(0.4), rate_hz=1024)
    d = tmp_path_factory.mktemp("run")
    num = Recorder(d / "numerical.mcap", "numerical", dt=res.run.dt, streams=("trial", "response", "timing"))
    exp = Recorder(d / "experimental.mcap", "experimental", dt=res.run.dt,
                   streams=("trial", "command", "daq", "timing", "events"))
    for r in (num, exp):
        record_run(r, res.run, res.x_reference, outcome=r is num)
        rng = np.random.default_rng(1)
        for k in range(res.run.steps):   # a loop clock's lateness, for the timing figure
            r.log_timing(k, k * res.run.dt, float(rng.exponential(20e-6)), late=bool(k % 500 == 0))
        r.close()
    summary = {"criteria": res.criteria, "sites": {"numerical": "numerical.mcap", "experimental": "experimental.mcap"}}
    (d / "summary.json").write_text(json.dumps(summary))
    return d, res.criteria


def test_analyze_writes_the_live_criteria_and_every_figure_into_the_run_directory(run_dir, tmp_path, capsys):
    d, live = run_dir
    out = tmp_path / "analysis.json"
    assert analyze_main(_args(d, "--json", out)) == 0
    res = json.loads(out.read_text())
    summary = json.loads((d / "summary.json").read_text())
    assert set(res["criteria"]) == set(summary["criteria"])
    for key, v in summary["criteria"].items():
        if isinstance(v, float):
            assert res["criteria"][key] == pytest.approx(v, rel=1e-9, abs=1e-12), key
        else:
            assert res["criteria"][key] == v
    assert set(res["sites"]) == {"numerical", "experimental"}
    assert res["sites"]["experimental"]["complete"] is True
    assert set(res["plots"]) == {"tracking", "error", "hysteresis", "tracking_response", "timing"}
    for p in res["plots"].values():
        assert Path(p).parent == d            # a run directory gets its figures by default
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "J2 " in text and "experimental:" in text


def test_user_mistakes_are_user_errors(tmp_path):
    with pytest.raises(UserError, match="no such run directory"):
        analyze_main(_args(tmp_path / "missing"))
    (tmp_path / "x.mcap").write_bytes(b"garbage")
    with pytest.raises(UserError, match="not an MCAP file"):
        analyze_main(_args(tmp_path / "x.mcap", "--no-plots"))
