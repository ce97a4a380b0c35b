"""The one loader and the one validation-error formatter: each user mistake is one line that names
the file, the field and the fix."""

import pytest
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from rths.config.loader import read_toml_file, validation_message
from rths.errors import UserError


class _Inner(BaseModel):
    model_config = ConfigDict(extra="forbid")
    kind: str = "a"
    mode: int | str = 1

    @model_validator(mode="after")
    def _check(self):
        if self.kind == "bad":
            raise ValueError("kind bad needs mode = 2")
        return self


class _File(BaseModel):
    model_config = ConfigDict(extra="forbid")
    structure: _Inner = Field(default_factory=_Inner)
    rate: float = Field(1.0, gt=0)


def _message(data) -> str:
    with pytest.raises(ValidationError) as info:
        _File.model_validate(data)
    return validation_message(info.value, "t.toml", "examples/x.toml")


def test_a_toml_file_reads_into_its_table(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text('[structure]\nkind = "a"\n')
    assert read_toml_file(p, "test definition") == {"structure": {"kind": "a"}}


@pytest.mark.parametrize("content, says", [
    (None, "no such campaign file"),
    (b"\xff\xfe\x00", "not a text file; a campaign is TOML"),
    (b"[structure\nkind = 1", "not valid TOML"),
])
def test_a_file_that_is_not_a_campaign_is_named(tmp_path, content, says):
    p = tmp_path / "c.toml"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(UserError, match=says) as info:
        read_toml_file(p, "campaign")
    assert str(p) in str(info.value)


def test_the_message_names_the_field_even_one_that_starts_like_a_validator():
    """A section named "structure" starts like pydantic's "str" union member: it is still named."""
    assert _message({"structure": {"kind": "bad"}}) == "t.toml: structure: kind bad needs mode = 2"
    assert _message({"rate": -1}) == "t.toml: rate: Input should be greater than 0"


def test_an_unknown_field_points_to_the_example_and_more_errors_are_counted():
    msg = _message({"structure": {"knd": 1}, "rate": 0, "x": 1, "y": 2})
    assert msg.startswith("t.toml: ")
    assert "structure.knd: unknown field; remove it or check its spelling (see examples/x.toml)" in msg
    assert msg.endswith("(and 1 more)")
