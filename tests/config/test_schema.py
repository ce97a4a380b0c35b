"""rths schema: the JSON Schemas editors check TOML with, judged by an independent validator
(jsonschema's Draft 4, the draft Taplo implements) against what rths's own loaders accept."""

import copy
import json
import tomllib
from pathlib import Path

import pytest
from jsonschema import Draft4Validator

from rths.cli import main
from rths.cli.schema import json_schema
from rths.config.definition import parse_test
from rths.errors import UserError
from rths.experiments import experiment_kind

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _examples(prefix: str | None = None):
    for path in sorted(EXAMPLES.glob("*.toml")):
        data = tomllib.loads(path.read_text())
        if prefix is None and not path.name.startswith(("campaign_", "emulator_")) and experiment_kind(data) is None:
            yield path.name, data
        elif prefix and path.name.startswith(prefix):
            yield path.name, data


@pytest.mark.parametrize("kind", ["test", "campaign", "emulator"])
def test_each_schema_is_a_valid_draft4_schema(kind):
    Draft4Validator.check_schema(json_schema(kind))


@pytest.mark.parametrize("kind, prefix", [("test", None), ("campaign", "campaign_"), ("emulator", "emulator_")])
def test_every_example_file_passes_its_schema(kind, prefix):
    validator = Draft4Validator(json_schema(kind))
    files = list(_examples(prefix))
    assert files
    for name, data in files:
        errors = [e.message for e in validator.iter_errors(data)]
        assert not errors, (name, errors)


BASE = {"test": {"name": "t", "mode": "lockstep", "rate_hz": 1024}, "identification": {"duration_s": 10}}

# a mistake in a test definition, as a (section, field, value) patch: the schema and the loader both refuse it
MISTAKES = [
    ("test", "nmae", "t"),                        # a misspelled field
    ("tset", "name", "t"),                        # a misspelled section
    ("test", "rate_hz", "fast"),                  # a string for a number
    ("test", "mode", "slow"),                     # not one of the choices
    ("identification", "duration_s", 0),          # an exclusive lower bound
    ("identification", "band_hz", [1.0]),         # a pair of one
    ("identification", "seed", -1),               # an inclusive lower bound
]


@pytest.mark.parametrize("section, field, value", MISTAKES)
def test_the_schema_and_the_loader_refuse_the_same_mistakes(section, field, value):
    data = copy.deepcopy(BASE)
    data.setdefault(section, {})[field] = value
    assert list(Draft4Validator(json_schema("test")).iter_errors(data)), "the schema accepts it"
    with pytest.raises(UserError):
        parse_test(data)


def test_the_schema_and_the_loader_accept_the_same_test():
    data = copy.deepcopy(BASE)
    data["identification"]["band_hz"] = [0.5, 50.0]
    assert not list(Draft4Validator(json_schema("test")).iter_errors(data))
    parse_test(data)


def test_rths_schema_writes_the_file_or_prints_it(tmp_path, capsys):
    out = tmp_path / "rths-test.schema.json"
    assert main(["schema", "--out", str(out)]) == 0
    assert capsys.readouterr().out == f"wrote {out}\n"
    schema = json.loads(out.read_text())
    assert schema["$schema"] == "http://json-schema.org/draft-04/schema#"
    assert "base_dir" not in schema["properties"]          # rths's own bookkeeping is no field of the file
    assert main(["schema", "campaign"]) == 0
    assert json.loads(capsys.readouterr().out)["title"] == "rths campaign"
    assert main(["schema", "--out", str(tmp_path)]) == 2   # a folder: refused before anything is written
    assert "is a directory" in capsys.readouterr().err
