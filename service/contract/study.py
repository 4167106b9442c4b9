"""A sweep's `study` table: what the sweep is for, stored with the sweep and never part of
any spec, spec hash or stage key.

    display     {parameter path or metric: {name, unit}}: names and units for figures,
                tables and pages (a string = the name alone)
    replicates  the varied paths that are replicate dimensions (default specimen.seed):
                what the pages and figures average over
    margins     {quantity: equivalence margin}, declared before the run
    notes       free text
    kind, parameter, settings, paper   a convergence study's axis (bench/convergence.py)
"""

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

DEFAULT_REPLICATES = ("specimen.seed",)
KEYS = ("display", "replicates", "margins", "notes", "kind", "parameter", "settings",
        "paper")

Name = Field(..., min_length=1, max_length=200)
Key = Field(min_length=1, max_length=200)


class Display(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    name: str = Name
    unit: str = Field("", max_length=50)

    @model_validator(mode="before")
    @classmethod
    def _name_alone(cls, v):
        return {"name": v} if isinstance(v, str) else v


class StudyIn(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    display: dict[str, Display] = Field(default_factory=dict, max_length=500)
    replicates: list[str] = Field(default_factory=lambda: list(DEFAULT_REPLICATES),
                                  max_length=50)
    margins: dict[str, float] = Field(default_factory=dict, max_length=2000)
    notes: str = Field("", max_length=20_000)
    kind: str | None = Field(None, min_length=1, max_length=100)
    parameter: str | None = Field(None, min_length=1, max_length=200)
    settings: list[Any] | None = Field(None, max_length=1000)
    paper: Any = None

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, v):
        if isinstance(v, dict):
            unknown = sorted(str(k) for k in v if k not in KEYS)
            if unknown:
                raise ValueError(f"unknown key{'s' if len(unknown) > 1 else ''} in study: "
                                 f"{', '.join(unknown)} (known: {', '.join(KEYS)})")
        return v

    @model_validator(mode="after")
    def _values(self):
        for path in [*self.display, *self.replicates, *self.margins]:
            if not path or len(path) > 200:
                raise ValueError("study keys and replicate paths must be 1 to 200 "
                                 "characters")
        for key, m in self.margins.items():
            if not m >= 0 or m == float("inf"):
                raise ValueError(f"study.margins[{key!r}] must be a finite number ≥ 0")
        if len(set(self.replicates)) != len(self.replicates):
            raise ValueError("study.replicates lists a path twice")
        return self

    def stored(self):
        """The JSON form kept with the sweep: what was given, display entries as tables."""
        return self.model_dump(exclude_unset=True, mode="json")


def replicate_dims(study, varied):
    """The varied paths that are replicate dimensions: the study's replicates (default
    specimen.seed) that the sweep varies, in the sweep's order."""
    reps = (study or {}).get("replicates", DEFAULT_REPLICATES)
    return [p for p in varied if p in reps]


def display(study):
    """{key: (name, unit)} of a stored study's display table."""
    out = {}
    for k, v in ((study or {}).get("display") or {}).items():
        out[k] = (v, "") if isinstance(v, str) else (v.get("name") or k, v.get("unit", ""))
    return out
