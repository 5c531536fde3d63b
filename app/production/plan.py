"""Inspection plans: what is inspected on every part of a line, in one file (JSON or YAML).

    {"name": "bracket-A", "version": 3, "cad": "bracket.step",
     "options": {"tolerance": 0.1, "pass_pct": 99.5, "align": "datums", "section": ["z=12.5"], ...},
     "callouts": [{"name": "boss top", "point": [12.0, 4.5, 30.0]}],
     "regions": [{"name": "flange", "center": [0, 0, 5], "radius": 15}]}

``options`` are exactly the options of ``scanqc inspect`` (the request model every front end shares:
tolerance band, pass share, units, alignment method, features and GD&T, sections, flexible, ...),
validated by it; ``cad`` is relative to the plan file. A plan's characteristics (the statistics,
every feature and every GD&T item of the part) follow from the CAD and the options; ``callouts``
(named CAD-frame points: the deviation there, on every part's report too) and ``regions`` (named
balls: their mean and largest |deviation|) add named ones. A field the plan does not know, or a bad
value, is refused with the field's name.
"""

from __future__ import annotations

import json
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from scanqc.app.requests import InspectOptions, RequestError, problem

TOP = ("name", "version", "cad", "options", "callouts", "regions")


class Callout(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    name: str = Field(min_length=1, max_length=100)
    point: tuple[float, float, float]


class Region(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    name: str = Field(min_length=1, max_length=100)
    center: tuple[float, float, float]
    radius: float = Field(gt=0, allow_inf_nan=False)


class Plan(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    name: str = Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9][A-Za-z0-9 ._-]*$")
    version: int = Field(1, ge=1)
    cad: str = Field(min_length=1, description="the nominal, relative to the plan file (or absolute)")
    options: InspectOptions
    callouts: tuple[Callout, ...] = ()
    regions: tuple[Region, ...] = ()

    @field_validator("callouts", "regions")
    @classmethod
    def _unique(cls, v):
        names = [x.name for x in v]
        if len(set(names)) != len(names):
            raise ValueError("names must be unique")
        return v

    @field_validator("options", mode="before")
    @classmethod
    def _known(cls, v):
        if isinstance(v, dict):
            unknown = sorted(set(v) - set(InspectOptions.model_fields))
            if unknown:
                raise ValueError(f"unknown option(s) {', '.join(unknown)} (the options of scanqc inspect)")
            if v.get("part"):
                raise ValueError("options.part: a part's serial is not a plan's; give it with each part (--part)")
        return v

    def cad_path(self, plan_file: Path | None) -> Path:
        p = Path(self.cad)
        return p if p.is_absolute() or plan_file is None else Path(plan_file).parent / p


def read_plan(path: Path) -> Plan:
    """A plan from its file; a RequestError naming the file and every bad field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RequestError(f"{p}: cannot be read ({getattr(exc, 'strerror', None) or type(exc).__name__})") from None
    try:
        data = _parse(text, p.suffix.lower())
    except ValueError as exc:
        raise RequestError(f"{p}: not a plan ({exc})") from None
    if not isinstance(data, dict):
        raise RequestError(f"{p}: a plan is an object with {', '.join(TOP)}")
    try:
        return Plan(**data)
    except ValidationError as exc:
        raise RequestError(f"{p}: {problem(exc.errors())}") from None


def _parse(text: str, ext: str):
    if ext in (".yaml", ".yml"):
        import yaml

        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"YAML: {str(exc).splitlines()[0]}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"JSON: {exc.msg} at line {exc.lineno}") from None


def write_plan(plan: Plan, path: Path) -> None:
    data = plan.model_dump(mode="json", by_alias=True)
    defaults = InspectOptions.model_fields
    data["options"] = {k: v for k, v in data["options"].items() if v != defaults[k].default}  # what the plan sets
    text = (
        __import__("yaml").safe_dump(data, sort_keys=False)
        if Path(path).suffix.lower() in (".yaml", ".yml")
        else json.dumps(data, indent=1) + "\n"
    )
    Path(path).write_text(text, encoding="utf-8")
