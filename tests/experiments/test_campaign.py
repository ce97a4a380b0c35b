"""Campaigns: the file, its runs and tasks, and their execution on a real Dask LocalCluster.

The same campaign file gives the same results in this process, on one worker and on two (a
``LocalCluster`` on 127.0.0.1); each run equals its serial run (:func:`rths.experiments.vrths.run_case`)
to round-off; a run that fails is recorded with its error; a worker killed mid-campaign loses no
run; a wrong campaign file is refused field by field.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import numpy as np
import pytest

from rths.errors import UserError
from rths.experiments.campaign import execute, expand, load_campaign, make_tasks, markdown_table, parse_campaign

pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def record_file(tmp_path_factory):
    """The first 1.6 s of the built-in El Centro 1940 record as a benchmark-style CSV."""
    from rths.structures.ground_motion import elcentro

    gm = elcentro()
    n = int(1.6 / gm.dt)
    path = tmp_path_factory.mktemp("records") / "short.csv"
    np.savetxt(path, np.column_stack([np.arange(n) * gm.dt, gm.accel[:n]]), delimiter=",",
               header="time_s,accel_m_per_s2", comments="")
    return path


def _campaign(record_file, **axes):
    data = {"campaign": {"name": "test", "records_dir": str(record_file.parent), "batch_size": 3},
            "axes": {"records": [record_file.name], "cases": [1, 3], "perturbed": 2,
                     "controllers": ["pi-lead", {"name": "pi-lead", "label": "pi", "options": {"lead": False}}],
                     **axes}}
    return parse_campaign(data, "test.toml", base_dir=record_file.parent)


@pytest.fixture(scope="module")
def in_process(record_file):
    return execute(_campaign(record_file), workers=0)


def test_runs_and_tasks_follow_the_file(record_file):
    c = _campaign(record_file, controllers=["pi-lead", "efc", {"name": "lead", "sweep": {"ratio": [8, 32]}}])
    runs = expand(c)
    assert len(runs) == 4 * 2 * 3   # 4 controller variants x 2 cases x (nominal + 2 perturbed)
    assert [r["run"] for r in runs] == list(range(len(runs)))
    assert {r["controller"] for r in runs} == {"pi-lead", "efc", "lead ratio=8", "lead ratio=32"}
    tasks = make_tasks(c, runs)
    assert all(len(t.runs) <= 3 for t in tasks)
    assert sum(len(t.runs) for t in tasks) == len(runs)
    # efc is designed for each case's numerical substructure: its tasks hold one case each
    assert all(len({r["case"] for r in t.runs}) == 1 for t in tasks if t.controller["name"] == "efc")
    # the tasks are the file's: the same file, the same tasks
    assert [[r["run"] for r in t.runs] for t in tasks] == [[r["run"] for r in t.runs] for t in make_tasks(c, expand(c))]


@pytest.mark.slow  # two LocalClusters: about 15 s
def test_one_worker_equals_two_workers_equals_this_process(record_file, in_process):
    c = _campaign(record_file)
    one = execute(c, workers=1)
    two = execute(c, workers=2)
    assert one["runs"] == in_process["runs"] == two["runs"]
    assert one["table"] == two["table"]
    assert one["execution"]["workers"] == 1 and two["execution"]["workers"] == 2
    assert not any(r["error"] for r in one["runs"])


def test_each_run_equals_its_serial_run(record_file, in_process):
    from rths.controllers.base import design_controller
    from rths.emulator import BENCHMARK_PARAMS, perturbed_set
    from rths.experiments.vrths import run_case
    from rths.structures.ground_motion import load_record

    dt = 1 / 4096
    rec = load_record(record_file).scaled(0.4)
    plants = perturbed_set(BENCHMARK_PARAMS, 2, 0)
    designs = {"pi-lead": design_controller("pi-lead", dt), "pi": design_controller("pi-lead", dt, options={"lead": False})}
    for r in in_process["runs"]:
        params = BENCHMARK_PARAMS if r["plant"] == 0 else plants[r["plant"] - 1]
        want = run_case(r["case"], designs[r["controller"]], rec, params=params, seed=r["seed"] + r["plant"]).criteria
        assert r["void"] == want["void"] and r["steps"] > 0
        for key in ("J1", "J1_signed", "J2", "J2_true", "J2_floor", "J3", "J4", "J9", "peak_force_N"):
            assert r[key] == pytest.approx(want[key], rel=1e-4, abs=1e-6), key


def test_a_failed_run_is_recorded_with_its_error(record_file):
    c = _campaign(record_file, controllers=["pi-lead", {"name": "pi-lead", "label": "broken", "options": {"kp": "two"}}])
    out = execute(c, workers=0)
    broken = [r for r in out["runs"] if r["controller"] == "broken"]
    assert len(broken) == 6 and all(r["error"].startswith("design failed") for r in broken)
    assert all(r["J2"] is None and r["void"] is None for r in broken)
    assert all(r["error"] is None and r["J2"] > 0 for r in out["runs"] if r["controller"] == "pi-lead")
    row = next(row for row in out["table"] if row["controller"] == "broken")
    assert row["nominal"]["errors"] == 2 and "(2 failed)" in markdown_table(out["table"])


def test_a_void_run_is_recorded_with_its_reason(record_file):
    c = _campaign(record_file, scales=[60.0], cases=[1], perturbed=0, controllers=["pi-lead"])
    (run,) = execute(c, workers=0)["runs"]
    assert run["void"] and "stroke" in run["void_reason"] and run["error"] is None and run["J2"] is None


@pytest.mark.slow  # a cluster of two workers, one of them killed: about 20 s
def test_a_killed_worker_loses_no_run(record_file, in_process):
    """SIGKILL one worker process while the campaign runs: its task is run again elsewhere."""
    from distributed import Client

    from rths.experiments.campaign import local_cluster

    c = _campaign(record_file)
    with local_cluster(2) as cluster, Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
        result = {}
        thread = threading.Thread(target=lambda: result.update(execute(c, scheduler=cluster.scheduler_address)))
        thread.start()
        deadline = time.monotonic() + 60
        while not client.processing() or not any(client.processing().values()):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.kill(pids[0], signal.SIGKILL)
        thread.join(timeout=300)
    assert result["runs"] == in_process["runs"]


# ---------------------------------------------------------------------------------------------
# bad campaign files, field by field
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("change,match", [
    ({"axes": {"cases": [1, 5]}}, r"axes\.cases: .*cases are 1\.\.4, got 5"),
    ({"axes": {"cases": [1, 1]}}, r"axes\.cases: .*twice"),
    ({"axes": {"rates_hz": [10]}}, r"axes\.rates_hz: .*between 64 and 65536"),
    ({"axes": {"integrators": ["euler"]}}, r"axes\.integrators: unknown integrator 'euler'"),
    ({"axes": {"controllers": ["pid"]}}, r"axes\.controllers\.0\.name: unknown controller 'pid'"),
    ({"axes": {"controllers": [{"name": "pi-lead", "options": {"gain": 2}}]}},
     r"axes\.controllers\.0: .*no option 'gain'; its options are: kp, ki"),
    ({"axes": {"controllers": [{"name": "lead", "options": {"ratio": 8}, "sweep": {"ratio": [8]}}]}},
     r"both fixed \(options\) and swept"),
    ({"axes": {"controllers": ["lead", {"name": "lead"}]}}, r"both labelled 'lead'"),
    ({"axes": {"controllers": [{"name": "lead", "sweep": {"ratio": []}}]}}, r"sweep\.ratio lists no values"),
    ({"axes": {"perturbed": -1}}, r"axes\.perturbed: "),
    ({"axes": {"scales": [0]}}, r"axes\.scales: .*positive"),
    ({"axes": {"seeds": [-3]}}, r"axes\.seeds: "),
    ({"axes": {"record": ["a.csv"]}}, r"axes\.record: unknown field"),
    ({"campaign": {"batch_size": 0}}, r"campaign\.batch_size: "),
    ({"axes": {"records": ["missing.csv"]}}, r"axes\.records: no record file .*missing\.csv"),
    ({"campaign": {"model": "nope.json"}}, r"campaign\.model: no model file .*nope\.json"),
])
def test_a_wrong_field_is_named_with_the_fix(record_file, change, match):
    data = {"campaign": {"records_dir": str(record_file.parent)}, "axes": {"records": [record_file.name]}}
    for section, fields in change.items():
        data[section] = {**data.get(section, {}), **fields}
    with pytest.raises(UserError, match=match):
        parse_campaign(data, "bad.toml", base_dir=record_file.parent)


def test_the_command_refuses_a_bad_file_in_one_line(tmp_path, rths_user_error):
    bad = tmp_path / "bad.toml"
    bad.write_text('[axes]\ncases = [9]\n')
    assert "axes.cases" in rths_user_error("campaign", str(bad), "--workers", "0")
    good = tmp_path / "good.toml"
    good.write_text('[axes]\nrecords = ["elcentro"]\n')
    assert "--json" in rths_user_error("campaign", str(good), "--json", str(tmp_path / "no" / "out.json"))


def test_a_file_that_is_not_a_campaign_is_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[axes\n')
    with pytest.raises(UserError, match="not valid TOML"):
        load_campaign(bad)
    with pytest.raises(UserError, match="no such campaign file"):
        load_campaign(tmp_path / "none.toml")


def test_the_command_writes_the_table_and_the_json(record_file, tmp_path, in_process):
    import subprocess
    import sys

    camp = tmp_path / "c.toml"
    camp.write_text(f'[campaign]\nname = "cli"\nbatch_size = 3\nrecords_dir = "{record_file.parent}"\n'
                    f'[axes]\nrecords = ["{record_file.name}"]\ncases = [1, 3]\nperturbed = 2\n'
                    'controllers = ["pi-lead", {name = "pi-lead", label = "pi", options = {lead = false}}]\n')
    done = subprocess.run([sys.executable, "-m", "rths", "campaign", str(camp), "--workers", "0", "--quiet",
                           "--json", str(tmp_path / "out.json"), "--table", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    assert "| pi-lead | short |" in done.stdout and "12 runs in" in done.stdout
    out = json.loads((tmp_path / "out.json").read_text())
    assert out["runs"] == in_process["runs"]
    assert (tmp_path / "out.md").read_text() == markdown_table(out["table"])


def test_the_examples_parse():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "examples"
    study = load_campaign(root / "campaign_fffb_study.toml")
    assert len(expand(study)) == 5 * 2 * 4 * 21


def test_the_controller_comparison_campaign_expands_over_the_shared_records(shared_data):
    from pathlib import Path

    shared_data("vrths-benchmark", "kobe.csv")   # the campaign names the benchmark's records
    data = Path(__file__).resolve().parents[2] / "examples" / "campaign_controller_comparison.toml"
    assert len(expand(load_campaign(data))) == 18 * 3 * 4 * 21
