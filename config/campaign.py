"""Campaign files: the axes of many benchmark runs, read and validated in one place.

A campaign file (TOML, :mod:`rths.experiments.campaign` shows one and runs it) names a
``[campaign]`` (its name, where the records and the model come from, the task size) and its
``[axes]``; every combination of the axes is a run, and every controller entry with a sweep is
one variant per combination of its options (:func:`variants`).  :func:`load_campaign` reads the
file through the one loader (:func:`rths.config.loader.read_toml_file`) and reports every wrong
field in one line (:func:`rths.config.loader.validation_message`).
"""

from __future__ import annotations

import inspect
import itertools
import math
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from rths.config.loader import read_toml_file, validation_message
from rths.errors import UserError

__all__ = ["Campaign", "ControllerEntry", "CampaignSection", "AxesSection", "load_campaign", "parse_campaign",
           "record_path", "variants", "BUILTIN_RECORDS"]

BUILTIN_RECORDS = ("elcentro",)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ControllerEntry(_Section):
    """One controller of ``axes.controllers``: a name, or a table with options and a sweep."""

    name: str
    label: str | None = None
    options: dict[str, Any] = Field(default_factory=dict)
    sweep: dict[str, list[Any]] = Field(default_factory=dict, description="option -> values: one variant per combination")
    model: str | None = Field(None, description="an identified model file for this controller (model-error studies)")

    @field_validator("name")
    @classmethod
    def _known(cls, v: str) -> str:
        from rths.config.definition import known_controller

        return known_controller(v, ' (or "all")')

    @field_validator("sweep")
    @classmethod
    def _sweep(cls, v: dict) -> dict:
        for key, values in v.items():
            if not values:
                raise ValueError(f"sweep.{key} lists no values")
        return v

    @model_validator(mode="after")
    def _options(self) -> ControllerEntry:
        from rths.controllers.base import CONTROLLERS

        params = inspect.signature(CONTROLLERS[self.name].__init__).parameters
        takes_any = any(p.kind is p.VAR_KEYWORD for p in params.values())
        valid = [n for n in params if n not in ("self", "dt", "model")]
        for key in [*self.options, *self.sweep]:
            if key not in params and not takes_any:
                raise ValueError(f"controller {self.name!r} has no option {key!r}; its options are: "
                                 f"{', '.join(valid) or 'none'} (`rths controllers {self.name}`)")
        both = set(self.options) & set(self.sweep)
        if both:
            raise ValueError(f"option {sorted(both)[0]!r} is both fixed (options) and swept (sweep); give it once")
        return self


class CampaignSection(_Section):
    """``[campaign]``: the name, where records and the model come from, the task size."""

    name: str = "campaign"
    records_dir: str | None = Field(None, description="folder of the record files (relative: to the campaign file)")
    model: str = Field("identify", description='"identify" (the nominal emulated plant, seed 12345) or a model file')
    batch_size: int = Field(84, ge=1, le=4096, description="runs per task, at most")


def _names_or_entries(schema: dict) -> None:
    """The JSON Schema of ``axes.controllers``: its ``before`` validator also takes names (and "all")."""
    schema["items"] = {"anyOf": [{"type": "string", "description": 'a controller name, or "all"'}, schema["items"]]}


class AxesSection(_Section):
    """``[axes]``: every combination of these is a run."""

    records: list[str] = Field(default_factory=lambda: ["elcentro"], min_length=1)
    scales: list[float] = Field(default_factory=lambda: [0.4], min_length=1)
    cases: list[int] = Field(default_factory=lambda: [1, 2, 3, 4], min_length=1)
    perturbed: int = Field(0, ge=0, le=1000)
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    rates_hz: list[float] = Field(default_factory=lambda: [4096.0], min_length=1)
    integrators: list[str] = Field(default_factory=lambda: ["rk4"], min_length=1)
    controllers: list[ControllerEntry] = Field(default_factory=lambda: [ControllerEntry(name="pi-lead")], min_length=1,
                                               json_schema_extra=lambda schema: _names_or_entries(schema))

    @field_validator("scales")
    @classmethod
    def _scales(cls, v: list[float]) -> list[float]:
        for s in v:
            if not (math.isfinite(s) and 0 < s <= 100):
                raise ValueError(f"give positive scale factors up to 100 (the benchmark uses 0.4), got {s!r}")
        return v

    @field_validator("cases")
    @classmethod
    def _cases(cls, v: list[int]) -> list[int]:
        bad = [c for c in v if c not in (1, 2, 3, 4)]
        if bad:
            raise ValueError(f"benchmark cases are 1..4, got {bad[0]!r}")
        if len(set(v)) != len(v):
            raise ValueError("a case is listed twice; give each once")
        return v

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v: list[int]) -> list[int]:
        for s in v:
            if not 0 <= s < 2 ** 32:
                raise ValueError(f"seeds are integers from 0 to 2**32 - 1, got {s!r}")
        return v

    @field_validator("rates_hz")
    @classmethod
    def _rates(cls, v: list[float]) -> list[float]:
        for r in v:
            if not (math.isfinite(r) and 64.0 <= r <= 65536.0):
                raise ValueError(f"give loop rates between 64 and 65536 Hz (the benchmark runs at 4096), got {r!r}")
        return v

    @field_validator("integrators")
    @classmethod
    def _integrators(cls, v: list[str]) -> list[str]:
        from rths.structures.integrators import INTEGRATORS

        for name in v:
            if name not in INTEGRATORS:
                raise ValueError(f"unknown integrator {name!r}; choose from: {', '.join(INTEGRATORS)}")
        return v

    @field_validator("controllers", mode="before")
    @classmethod
    def _controllers(cls, v):
        from rths.controllers.base import available

        if not isinstance(v, list):
            return v
        out = []
        for item in v:
            if item == "all":   # the benchmark drives one actuator: the multi-actuator designs are not for it
                out.extend({"name": n} for n, cls in _registry(available()).items()
                           if cls.__module__ != "rths.controllers.mimo")
            elif isinstance(item, str):
                out.append({"name": item})
            else:
                out.append(item)
        return out


def _registry(names) -> dict:
    from rths.controllers.base import CONTROLLERS

    return {n: CONTROLLERS[n] for n in names}


class Campaign(BaseModel):
    """A campaign file, validated; paths resolved against ``base_dir``."""

    model_config = ConfigDict(extra="forbid")

    campaign: CampaignSection = Field(default_factory=CampaignSection)
    axes: AxesSection = Field(default_factory=AxesSection)
    base_dir: str | None = Field(None, exclude=True)
    source: str | None = Field(None, exclude=True)

    @model_validator(mode="after")
    def _labels(self) -> Campaign:
        labels = [v["label"] for v in variants(self)]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ValueError(f"two controllers of axes.controllers are both labelled {dup[0]!r}: give each a label")
        return self

    def path(self, value: str) -> Path:
        p = Path(value).expanduser()
        return p if p.is_absolute() or self.base_dir is None else Path(self.base_dir) / p


def parse_campaign(data: dict, source: str = "campaign", base_dir: str | Path | None = None) -> Campaign:
    """A :class:`Campaign` from a dict; :class:`UserError` names each wrong field and the fix."""
    try:
        c = Campaign.model_validate(data)
    except ValidationError as exc:
        raise UserError(validation_message(exc, source, "examples/campaign_controller_comparison.toml")) from None
    c.base_dir = None if base_dir is None else str(base_dir)
    c.source = source
    for rec in c.axes.records:
        if rec not in BUILTIN_RECORDS and not record_path(c, rec).is_file():
            raise UserError(f"{source}: axes.records: no record file {record_path(c, rec)} (give a .csv or .AT2 file, "
                            "or 'elcentro' for the built-in El Centro 1940 record; campaign.records_dir says where "
                            "they are)")
    if c.campaign.model != "identify" and not c.path(c.campaign.model).is_file():
        raise UserError(f"{source}: campaign.model: no model file {c.path(c.campaign.model)} "
                        "(write one with `rths identify --out`, or give \"identify\")")
    for v in c.axes.controllers:
        if v.model is not None and not c.path(v.model).is_file():
            raise UserError(f"{source}: axes.controllers ({v.name}): no model file {c.path(v.model)}")
    return c


def load_campaign(path: str | Path) -> Campaign:
    """Read a campaign file (TOML); one line names the file and the problem."""

    p = Path(path)
    return parse_campaign(read_toml_file(p, "campaign"), str(p), base_dir=p.resolve().parent)


def record_path(c: Campaign, name: str) -> Path:
    """Where the record file ``name`` is: under ``campaign.records_dir`` (or next to the file)."""
    p = Path(name).expanduser()
    if p.is_absolute():
        return p
    if c.campaign.records_dir is not None:
        return c.path(c.campaign.records_dir) / p
    return c.path(name)


def variants(c: Campaign) -> list[dict]:
    """The controller variants: one per entry of ``axes.controllers`` and combination of its sweep."""
    out = []
    for entry in c.axes.controllers:
        if isinstance(entry, str):  # before validation of the list (the labels check)
            entry = ControllerEntry(name=entry)
        keys = list(entry.sweep)
        for values in itertools.product(*(entry.sweep[k] for k in keys)):
            swept = dict(zip(keys, values))
            options = {**entry.options, **swept}
            label = entry.label or entry.name
            if swept:
                label += " " + " ".join(f"{k}={v}" for k, v in swept.items())
            elif entry.options and entry.label is None:
                label += " " + " ".join(f"{k}={v}" for k, v in entry.options.items())
            out.append({"label": label, "name": entry.name, "options": options, "model": entry.model})
    return out
