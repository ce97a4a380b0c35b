"""Campaign files (rths.config.campaign): a TOML file written here, read back, its axes and
sweeps expanded (counted by itertools' product independently), its mistakes named."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from rths.config.campaign import BUILTIN_RECORDS, load_campaign, parse_campaign, record_path, variants
from rths.controllers.base import CONTROLLERS, available
from rths.errors import UserError

CAMPAIGN = """
[campaign]
name = "lead study"
records_dir = "records"
batch_size = 12

[axes]
records = ["elcentro", "quake.csv"]
scales = [0.2, 0.4]
cases = [1, 3]
seeds = [0, 7]
integrators = ["rk4", "cdm"]
controllers = [
  "pi-lead",
  { name = "lead", sweep = { ratio = [8.0, 16.0, 32.0], tau = [0.02, 0.024] } },
  { name = "lead", label = "short lead", options = { tau = 0.01 } },
]
"""


def _write(tmp_path: Path, text: str = CAMPAIGN) -> Path:
    (tmp_path / "records").mkdir(exist_ok=True)
    (tmp_path / "records" / "quake.csv").write_text("t,ag\n0,0\n")
    path = tmp_path / "study.toml"
    path.write_text(text)
    return path


def test_a_campaign_file_reads_back_with_every_axis(tmp_path):
    c = load_campaign(_write(tmp_path))
    assert c.campaign.name == "lead study" and c.campaign.batch_size == 12
    assert c.axes.scales == [0.2, 0.4] and c.axes.cases == [1, 3] and c.axes.integrators == ["rk4", "cdm"]
    assert c.axes.perturbed == 0 and c.axes.rates_hz == [4096.0]   # defaults
    assert record_path(c, "quake.csv") == tmp_path.resolve() / "records" / "quake.csv"
    assert record_path(c, "/abs/q.csv") == Path("/abs/q.csv")
    assert "elcentro" in BUILTIN_RECORDS


def test_variants_are_one_per_sweep_combination(tmp_path):
    c = load_campaign(_write(tmp_path))
    v = variants(c)
    swept = list(itertools.product([8.0, 16.0, 32.0], [0.02, 0.024]))
    assert len(v) == 1 + len(swept) + 1
    assert v[0] == {"label": "pi-lead", "name": "pi-lead", "options": {}, "model": None}
    assert [x["options"] for x in v[1:-1]] == [{"ratio": r, "tau": t} for r, t in swept]
    assert v[1]["label"] == "lead ratio=8.0 tau=0.02"
    assert v[-1] == {"label": "short lead", "name": "lead", "options": {"tau": 0.01}, "model": None}
    assert len({x["label"] for x in v}) == len(v)


def test_all_expands_to_every_single_actuator_controller():
    c = parse_campaign({"axes": {"controllers": ["all"]}})
    names = [e.name for e in c.axes.controllers]
    expected = [n for n in available() if CONTROLLERS[n].__module__ != "rths.controllers.mimo"]
    assert names == expected and len(names) > 5


@pytest.mark.parametrize("axes, words", [
    ({"cases": [1, 5]}, "axes.cases: benchmark cases are 1..4, got 5"),
    ({"cases": [2, 2]}, "a case is listed twice"),
    ({"scales": [0.0]}, "axes.scales: give positive scale factors"),
    ({"rates_hz": [10.0]}, "between 64 and 65536 Hz"),
    ({"seeds": [-1]}, "seeds are integers from 0"),
    ({"integrators": ["euler"]}, "unknown integrator 'euler'; choose from: "),
    ({"controllers": [{"name": "lead", "options": {"gain": 2}}]}, "controller 'lead' has no option 'gain'"),
    ({"controllers": [{"name": "lead", "options": {"tau": 0.02}, "sweep": {"tau": [0.01]}}]},
     "option 'tau' is both fixed (options) and swept (sweep)"),
    ({"controllers": [{"name": "lead", "sweep": {"tau": []}}]}, "sweep.tau lists no values"),
    ({"controllers": [{"name": "lead", "label": "x"}, {"name": "pi-lead", "label": "x"}]},
     "both labelled 'x'"),
    ({"speed": 3}, "axes.speed: unknown field"),
])
def test_each_mistake_is_named_with_its_field(axes, words):
    with pytest.raises(UserError, match="^my.toml: ") as exc:
        parse_campaign({"axes": axes}, "my.toml")
    assert words in str(exc.value)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(UserError, match=r"axes.records: no record file .*nope.csv"):
        parse_campaign({"axes": {"records": ["nope.csv"]}}, "c.toml", base_dir=tmp_path)
    with pytest.raises(UserError, match=r"campaign.model: no model file .*m.json"):
        parse_campaign({"campaign": {"model": "m.json"}}, "c.toml", base_dir=tmp_path)
    with pytest.raises(UserError, match=r"axes.controllers \(lead\): no model file"):
        parse_campaign({"axes": {"controllers": [{"name": "lead", "model": "g.json"}]}}, "c.toml", base_dir=tmp_path)
    bad = _write(tmp_path, "[axes\n")
    with pytest.raises(UserError, match="study.toml"):
        load_campaign(bad)
