"""rths.config.schema's Draft 2020-12 -> Draft 4 rewrite, judged by jsonschema: the rewritten
schema accepts and rejects the same instances under Draft 4 as the original under 2020-12."""

from __future__ import annotations

import copy

import pytest
from jsonschema import Draft4Validator, Draft202012Validator
from pydantic import BaseModel, Field

from rths.config.schema import draft4, model_schema

SCHEMA_2020 = {
    "type": "object",
    "properties": {
        "pair": {"type": "array", "prefixItems": [{"type": "number"}, {"type": "string"}]},
        "rate": {"type": "number", "exclusiveMinimum": 0, "exclusiveMaximum": 100},
        "kind": {"const": "vrths"},
        "note": {"anyOf": [{"type": "string"}, {"type": "null"}], "default": None},
    },
}

INSTANCES = [
    ({"pair": [1.0, "a"], "rate": 50.0, "kind": "vrths", "note": "x"}, True),
    ({"rate": 100.0}, False), ({"rate": 0.0}, False), ({"rate": 1e-9}, True),
    ({"pair": ["a", 1.0]}, False), ({"kind": "other"}, False), ({"note": 3}, False),
]


@pytest.mark.parametrize("instance, valid", INSTANCES)
def test_rewrite_keeps_what_the_schema_accepts(instance, valid):
    d4 = draft4(SCHEMA_2020)
    Draft4Validator.check_schema(d4)
    assert Draft202012Validator(SCHEMA_2020).is_valid(instance) is valid
    assert Draft4Validator(d4).is_valid(instance) is valid


def test_rewrite_drops_the_null_branch_and_leaves_its_input_alone():
    before = copy.deepcopy(SCHEMA_2020)
    d4 = draft4(SCHEMA_2020)
    assert SCHEMA_2020 == before
    assert d4["properties"]["note"] == {"type": "string"}   # TOML has no null: unset is absent
    assert d4["properties"]["rate"] == {"type": "number", "minimum": 0, "exclusiveMinimum": True,
                                        "maximum": 100, "exclusiveMaximum": True}


class _Run(BaseModel):
    name: str = Field(description="what the run is called")
    rate_hz: float = Field(4096.0, gt=0)
    window: tuple[float, float] | None = None
    scratch: str | None = Field(None, exclude=True)


def test_model_schema_validates_like_the_model():
    schema = model_schema(_Run, "run", "a run")
    Draft4Validator.check_schema(schema)
    assert schema["$schema"] == "http://json-schema.org/draft-04/schema#"
    assert (schema["title"], schema["description"]) == ("run", "a run")
    assert "scratch" not in schema["properties"]
    v = Draft4Validator(schema)
    for data in ({"name": "a"}, {"name": "a", "rate_hz": 10.0, "window": [0.0, 1.0]}):
        _Run.model_validate(data)
        assert v.is_valid(data)
    for data in ({"rate_hz": 10.0}, {"name": "a", "rate_hz": 0.0}, {"name": "a", "window": [0.0, "x"]}):
        with pytest.raises(ValueError):
            _Run.model_validate(data)
        assert not v.is_valid(data), data
