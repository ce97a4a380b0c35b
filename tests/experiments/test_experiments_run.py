"""The seed's experiments through ``rths run``: each shipped definition runs (shortened) and writes
its run directory; ``rths run --check`` recognises them."""

import json
import re
from pathlib import Path

import pytest

from rths.cli import main

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _short(src: Path, dst: Path, edits: dict) -> Path:
    text = src.read_text()
    for pattern, repl in edits.items():
        text, n = re.subn(pattern, repl, text, count=1, flags=re.M)
        assert n == 1, pattern
    dst.write_text(text)
    return dst


@pytest.mark.slow
@pytest.mark.parametrize("name, edits, kind", [
    ("shake_table.toml", {r"^# duration_s = 20\.0.*$": "duration_s = 3.0",
                          r"^identification_s = 80\.0": "identification_s = 16.0"}, "shake-table"),
    ("mr_damper_building.toml", {r"^# duration_s = 20\.0.*$": "duration_s = 3.0"}, "mr-damper"),
    ("multi_actuator.toml", {r"^# duration_s = 30\.0.*$": "duration_s = 2.0",
                             r"^duration_s = 20\.0 ": "duration_s = 6.0 "}, "multi-actuator"),
])
def test_each_experiment_runs_with_rths_run(tmp_path, name, edits, kind):
    path = _short(EXAMPLES / name, tmp_path / name, edits)
    out = tmp_path / "summary.json"
    assert main(["run", str(path), "--runs-dir", str(tmp_path / "runs"), "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["experiment"] == kind and summary["state"] == "completed"
    assert (Path(summary["run_dir"]) / "summary.json").is_file() and summary["results"]


@pytest.mark.parametrize("name", ["shake_table.toml", "mr_damper_building.toml", "multi_actuator.toml"])
def test_check_recognises_the_experiments(name, capsys):
    assert main(["run", "--check", str(EXAMPLES / name)]) == 0
    assert "experiment" in capsys.readouterr().err
