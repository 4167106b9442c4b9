"""Experiment specs: what to simulate, as a validated pydantic model (docs/spec.md).

Field names carry their units; the sweep service addresses fields by dotted path, so the
names are a contract. Unknown fields, NaN/inf, values of the wrong type ("20" or true for
a count; an int is fine for a float), values out of their documented ranges and
geometries past the limits of engine.io.spec_limits are rejected with the field's path. A
spec's identity is the SHA-256 of its canonical JSON (sorted keys, defaults filled in).
"""

import hashlib
import json
import tomllib
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (BaseModel, ConfigDict, Field, PrivateAttr, ValidationError,
                      field_validator, model_validator)
from pydantic_core import InitErrorDetails, PydanticCustomError

from ..physics import particles_csv as pcsv
from . import spec_hints
from . import spec_limits as limits

from .output_spec import Output

__all__ = ["Experiment", "SpecError", "canonical_json", "load_spec", "prune_defaults",
           "spec_hash"]

NonNegative = Annotated[float, Field(ge=0)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True,
                              frozen=True, strict=True)


def _fail(title, problems):
    """Raise a ValidationError with one error per (loc tuple, message), so that a
    model-level check still names the field it is about."""
    raise ValidationError.from_exception_data(title, [
        InitErrorDetails(type=PydanticCustomError("value_error", "{msg}", {"msg": m}),
                         loc=loc, input=None) for loc, m in problems])


def _loc(path):
    return tuple(path.split("."))


class Specimen(_Strict):
    """Seeded dense packing (radii_mm, fractions by number, count, width_mm, seed), or
    an inlined particles_csv with the header `x_mm,y_mm,r_mm` (it is part of the hash).

    particles_csv is CSV text, never a file path; every row is checked, and the box is
    the disks' bounding box, so every disk lies inside it."""

    radii_mm: list[Annotated[float, Field(gt=0, le=1000)]] | None = None
    fractions: list[NonNegative] | None = None
    count: Annotated[int, Field(ge=1, le=200_000)] | None = None
    width_mm: Annotated[float, Field(gt=0, le=1e5)] | None = None
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] | None = None
    particles_csv: str | None = None
    # (n, rmin, rmax, width, height) [mm]: from the rows, or of the random placement
    _geometry: tuple | None = PrivateAttr(None)

    @property
    def n_particles(self):
        """The initial particle count: `count`, or the rows of particles_csv."""
        return self._geometry[0]

    @property
    def geometry(self):
        """(n, rmin, rmax, width, height) [mm] of the initial specimen's box."""
        return self._geometry
    # μ while the packing is compacted (None: the material's); absent from the canonical
    # JSON when unset, so older specs keep their hashes
    compaction_friction: Annotated[float, Field(ge=0, le=100)] | None = None

    @model_validator(mode="after")
    def _one_source(self):
        five = ("radii_mm", "fractions", "count", "width_mm", "seed")
        given = [f for f in five if getattr(self, f) is not None]
        if self.particles_csv is not None:
            if given:
                raise ValueError(f"give either particles_csv or {', '.join(five)}, not both "
                                 f"(also given: {', '.join(given)})")
            if self.compaction_friction is not None:
                raise ValueError("compaction_friction is for a generated packing, not "
                                 "particles_csv")
            try:
                rows = pcsv.parse(self.particles_csv)
            except pcsv.CsvError as exc:
                _fail("Specimen", [(("particles_csv",), m) for m in exc.problems])
            x, y, r = rows[:, 0], rows[:, 1], rows[:, 2]
            self._geometry = (int(rows.shape[0]), float(r.min()), float(r.max()),
                              float((x + r).max() - (x - r).min()),
                              float((y + r).max() - (y - r).min()))
            return self
        missing = [f for f in five if getattr(self, f) is None]
        if missing:
            raise ValueError(f"missing {', '.join(missing)} (or give particles_csv)")
        if len(self.radii_mm) == 0:
            raise ValueError("radii_mm must not be empty")
        if len(self.fractions) != len(self.radii_mm):
            raise ValueError(f"fractions has {len(self.fractions)} entries, radii_mm has "
                             f"{len(self.radii_mm)}")
        if sum(self.fractions) <= 0:
            raise ValueError("fractions must have a positive sum")
        if self.width_mm <= 2 * max(self.radii_mm):
            raise ValueError("width_mm must exceed the largest diameter")
        used = [r for r, f in zip(self.radii_mm, self.fractions) if f > 0]
        width, height = limits.generated_box(self.radii_mm, self.fractions, self.count,
                                             self.width_mm)
        self._geometry = (self.count, min(used), max(used), width, height)
        return self


class Breakage(_Strict):
    """Breakage criterion, eqs. (2)–(4): T = (2/Nc)^a F1/(π L R) ≥ Tr (Rr/R)^b."""

    a: Annotated[float, Field(ge=0, le=10)] = 1.0
    b: Annotated[float, Field(ge=0, le=10)] = 1.0
    ref_radius_mm: Annotated[float, Field(gt=0, le=1000)] = 1.0
    ref_strength_mpa: Annotated[float, Field(gt=0, le=1e6)] = 10.0
    min_radius_mm: Annotated[float, Field(ge=0, le=1000)] = 0.5


class Material(_Strict):
    """Documented ranges: kn, kt in (0, 1e12] N/m with kt ≤ kn (the time step follows
    kn), density in (0, 1e10] kg/m³, damping in [0, 1e6] 1/s, friction in [0, 100]."""

    kn_n_per_m: Annotated[float, Field(gt=0, le=1e12)] = 3e8
    kt_n_per_m: Annotated[float, Field(gt=0, le=1e12)] = 1e8
    density_kg_m3: Annotated[float, Field(gt=0, le=1e10)] = 2.7e6
    damping_per_s: Annotated[float, Field(ge=0, le=1e6)] = 5.0
    friction: Annotated[float, Field(ge=0, le=100)] = 1.482
    wall_friction: Annotated[float, Field(ge=0, le=100)] = 0.0
    # bottom and top walls (None: wall_friction); rolling resistance μr (0: none)
    platen_friction: Annotated[float, Field(ge=0, le=100)] | None = None
    rolling_friction: Annotated[float, Field(ge=0, le=100)] = 0.0
    breakage: Breakage | None = None


class Wetting(_Strict):
    """kind = "none" | "lubrication" (friction) | "breakage" (ref_strength_mpa)."""

    kind: Literal["none", "lubrication", "breakage"] = "none"
    friction: Annotated[float, Field(ge=0, le=100)] | None = None
    ref_strength_mpa: Annotated[float, Field(gt=0, le=1e6)] | None = None

    @model_validator(mode="after")
    def _needs(self):
        if self.kind == "lubrication" and self.friction is None:
            raise ValueError("kind 'lubrication' needs friction (the wetted μ)")
        if self.kind == "breakage" and self.ref_strength_mpa is None:
            raise ValueError("kind 'breakage' needs ref_strength_mpa (the wetted Tr)")
        if self.kind != "lubrication" and self.friction is not None:
            raise ValueError(f"friction is only for kind 'lubrication', not {self.kind!r}")
        if self.kind != "breakage" and self.ref_strength_mpa is not None:
            raise ValueError(f"ref_strength_mpa is only for kind 'breakage', not {self.kind!r}")
        return self


class Equilibrium(_Strict):
    """A "stable step" (docs/model.md §7)."""

    tolerance: Annotated[float, Field(gt=0, lt=1)] = 1e-3
    check_interval_steps: Annotated[int, Field(ge=1, le=1_000_000)] = 100
    consecutive_checks: Annotated[int, Field(ge=1, le=1000)] = 3
    stress_tolerance: Annotated[float, Field(gt=0, lt=1)] = 0.01
    trim_fraction: Annotated[float, Field(ge=0, lt=0.5)] = 0.01
    max_steps: Annotated[int, Field(ge=1, le=10**10)] = 5_000_000
    # extra steps after a wetting stage's equilibrium; e and K0 are reported after them
    relax_steps: Annotated[int, Field(ge=0, le=10**8)] = 0


class Protocol(_Strict):
    wet_at_mpa: list[Annotated[float, Field(gt=0, le=1000)]] = [0.4, 0.8, 1.2]
    ramp_increment_mpa: Annotated[float, Field(gt=0, le=1000)] = 0.05
    reference_curve: bool = False
    wetting: Wetting = Wetting(kind="lubrication", friction=0.286)
    equilibrium: Equilibrium = Equilibrium()

    @field_validator("wet_at_mpa")
    @classmethod
    def _distinct(cls, v):
        if not v:
            raise ValueError("wet_at_mpa must list at least one stress")
        if len(set(v)) != len(v):
            raise ValueError("wet_at_mpa must not repeat a stress")
        by_label = {}
        for s in sorted(v):   # results name each wetting by this label (io/frames.label)
            by_label.setdefault(f"{float(s):.3f}MPa", []).append(s)
        clash = [(lab, ss) for lab, ss in by_label.items() if len(ss) > 1]
        if clash:
            raise ValueError("wet_at_mpa: " + "; ".join(
                f"{' and '.join(f'{s:g}' for s in ss)} would "
                f"{'both' if len(ss) == 2 else 'all'} be named {lab}" for lab, ss in clash)
                + " (results name a wetting stress to 0.001 MPa: make them differ there)")
        return sorted(v)


class Numerics(_Strict):
    dt_safety: Annotated[float, Field(ge=1e-3, le=0.5)] = 0.2
    mass_floor_radius_mm: Annotated[float, Field(ge=0, le=1000)] = 0.5
    checkpoint_every_s: Annotated[float, Field(ge=0.1, le=86400)] = 30.0
    # the stress servo of the top platen in the protocol's stages (not the preparation):
    # fraction of the force error corrected per step, speed cap in smallest radii per step
    servo_gain: Annotated[float, Field(gt=0, lt=1)] = 0.5
    servo_speed_cap: Annotated[float, Field(gt=0, le=0.1)] = 1e-3
    # numba threads of one specimen; the numbers do not depend on it, so it is left out
    # of the canonical JSON (the hash) and the stage keys
    threads: Annotated[int, Field(ge=1, le=256)] = 1


class Experiment(_Strict):
    """One oedometer experiment: specimen, material, protocol, numerics."""

    specimen: Specimen
    material: Material = Material()
    protocol: Protocol = Protocol()
    numerics: Numerics = Numerics()
    output: Output = Output()  # output-only (engine/io/output_spec.py): hashed only when on

    @model_validator(mode="after")
    def _consistent(self):
        w = self.protocol.wetting
        if w.kind == "breakage" and self.material.breakage is None:
            raise ValueError("protocol.wetting.kind 'breakage' needs material.breakage "
                             "(the breakage criterion)")
        problems = _limits(self)
        if problems:
            _fail("Experiment", [(_loc(p), m) for p, m in problems])
        return self


def _limits(exp):
    """The cell grid and the time step against engine.io.spec_limits."""
    s, m, nu = exp.specimen, exp.material, exp.numerics
    _, rmin, rmax, width, height = s.geometry
    csv = s.particles_csv is not None
    out = []
    if m.kt_n_per_m > m.kn_n_per_m:
        out.append(("material.kt_n_per_m", f"{m.kt_n_per_m:.4g} N/m exceeds kn_n_per_m "
                                           f"({m.kn_n_per_m:.4g}): the time step follows kn, "
                                           f"so kt must not exceed it"))
    b = m.breakage
    if b is not None and rmax / max(b.min_radius_mm, 1e-300) > limits.MAX_SIZE_RATIO:
        out.append(("material.breakage.min_radius_mm",
                    f"must be at least the largest radius / {limits.MAX_SIZE_RATIO:g} = "
                    f"{rmax / limits.MAX_SIZE_RATIO:.4g} mm, got {b.min_radius_mm:.4g} mm "
                    f"(fragments of smaller disks would pass the size-ratio limit)"))
    out += limits.check_geometry("specimen.particles_csv" if csv else "specimen.radii_mm",
                                 "specimen.particles_csv" if csv else "specimen.width_mm",
                                 rmin, rmax, width, height, generated=not csv)
    if rmin >= limits.MIN_RADIUS_MM:
        dt = limits.time_step(rmin, m.density_kg_m3, m.kn_n_per_m, nu.dt_safety,
                              nu.mass_floor_radius_mm)
        out += limits.check_time_step(dt, m.damping_per_s)
    return out


class SpecError(ValueError):
    """A spec that does not validate; `errors` lists (dotted path, message) pairs."""

    def __init__(self, errors):
        self.errors = errors
        super().__init__("; ".join(f"{p}: {m}" if p else m for p, m in errors))


def _path(loc):
    return ".".join(str(p) for p in loc)


def _as_mapping(source):
    if isinstance(source, Experiment):
        return source.model_dump()
    if isinstance(source, dict):
        return source
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source
                                    and Path(source).suffix in (".toml", ".json")):
        path = Path(source)
        if not path.exists():
            raise SpecError([("", f"no such spec file: {path}")])
        text = path.read_text(encoding="utf-8")
        kind = "json" if path.suffix == ".json" else "toml"
    else:
        text = str(source)
        kind = "json" if text.lstrip().startswith("{") else "toml"
    try:
        return json.loads(text) if kind == "json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SpecError([("", f"not valid {kind.upper()}: {exc}")]) from None


def load_spec(source):
    """An Experiment from a dict, JSON/TOML text or a .json/.toml path; raises SpecError
    naming every bad field by its dotted path (an unknown one with the field it may
    mean, a likely unit mistake first: engine/io/spec_hints.py)."""
    data = _as_mapping(source)
    try:
        return Experiment.model_validate(data)
    except ValidationError as exc:
        errors = []
        for e in exc.errors():
            msg = e["msg"].removeprefix("Value error, ")
            if e["type"] == "extra_forbidden":
                msg = "unknown field" + spec_hints.did_you_mean(Experiment, e["loc"])
            errors.append((_path(e["loc"]), msg))
        raise SpecError(spec_hints.explain(data, errors)) from None


# fields left out of the canonical JSON at these values (added after specs were
# hashed), so that every spec that does not use them keeps its hash and stage keys
OPTIONAL_DEFAULTS = {
    ("specimen", "compaction_friction"): None,
    ("material", "platen_friction"): None,
    ("material", "rolling_friction"): 0.0,
    ("numerics", "servo_gain"): 0.5,
    ("numerics", "servo_speed_cap"): 1e-3,
    ("protocol", "equilibrium", "relax_steps"): 0,
}


def prune_defaults(data, prefix=()):
    """Drop from `data` (a JSON dump of the spec, or of its part at `prefix`) the
    OPTIONAL_DEFAULTS fields at their default values. Changes `data`; returns it."""
    for path, default in OPTIONAL_DEFAULTS.items():
        if path[:len(prefix)] != prefix:
            continue
        *parents, name = path[len(prefix):]
        node = data
        for key in parents:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict) and name in node and node[name] == default:
            del node[name]
    return data


def canonical_json(experiment):
    """Sorted keys, defaults filled in, no whitespace: the spec's identity. `output` is
    left out when it records nothing, and OPTIONAL_DEFAULTS at their defaults, so such
    specs keep their hash; `numerics.threads` always (it changes no number)."""
    data = experiment.model_dump(mode="json")
    if not experiment.output.records():
        data.pop("output", None)
    prune_defaults(data)
    data["numerics"].pop("threads", None)
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def spec_hash(experiment):
    return hashlib.sha256(canonical_json(experiment).encode()).hexdigest()
