"""The summary contract (engine/io/results.py build_summary; README "The summary") as a
pydantic model: what the finish route checks a worker's summary against, and what every
reader of a stored summary uses to see only well-typed values.

Known keys are typed (numbers may be null: NaN is written as null); none is required,
since older workers send fewer, and unknown keys are kept, since later ones send more.
`parse_upload` refuses (with the dotted field name, e.g. `summary.wetting.0.delta_e`);
`stored` never raises: a stored summary that is not a JSON object reads as {}, and a
known key of the wrong type as null (an entry of a list that must hold objects, or a
wetting entry without a number `sigma_v_mpa`, is dropped), so no route answers 500
for what an old row or a direct database write holds.
"""

import json
from typing import Annotated

from pydantic import (BaseModel, BeforeValidator, ConfigDict, Field, StrictBool,
                      StrictStr, ValidationError)

from ..http import jsonbody

Num = Annotated[float | None, Field(allow_inf_nan=False)]   # the models are strict


def _integral(v):
    """An integer, or a float with an integral value (360.0); never a bool or a string."""
    if isinstance(v, float) and v.is_integer():
        return int(v)
    return v


Int = Annotated[int | None, BeforeValidator(_integral)]
Bool = StrictBool | None
Str = StrictStr | None
Numbers = list[Num] | None


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True)


class Curve(_Open):
    sigma_v_mpa: Numbers = None
    sigma_h_mpa: Numbers = None
    e: Numbers = None
    coordination: Numbers = None
    k0: Numbers = None
    n_particles: Numbers = None
    breakage_events: Numbers = None


class FabricFit(_Open):
    a_kn: Num = None
    b_kn: Num = None
    c_kn: Num = None
    c_abs_kn: Num = None


class Fractal(_Open):
    A: Num = None
    B: Num = None
    r2: Num = None
    cutoff_mm: Num = None
    points: list[list[Num]] | None = None


class Wetting(_Open):
    sigma_v_mpa: Annotated[float, Field(allow_inf_nan=False)]
    kind: Str = None
    e_before: Num = None
    e_after: Num = None
    delta_e: Num = None
    sigma_h_before_mpa: Num = None
    sigma_h_after_mpa: Num = None
    k0_before: Num = None
    k0_after: Num = None
    k0_lw_before: Num = None
    k0_lw_after: Num = None
    n_particles_before: Int = None
    n_particles_after: Int = None
    n_breakage_events: Int = None
    mean_fn_before_kn: Num = None
    mean_fn_after_kn: Num = None
    mean_abs_ft_before_kn: Num = None
    mean_abs_ft_after_kn: Num = None
    fabric_fit_after: FabricFit | None = None
    fabric_fit_before: FabricFit | None = None
    k0_eq10_after: Num = None
    k0_eq10_before: Num = None
    k0_eq10_abs_after: Num = None
    k0_eq10_abs_before: Num = None
    fractal_after: Fractal | None = None
    vertical_strain: Num = None
    solid_area_lost_fraction: Num = None
    coordination_before: Num = None
    coordination_after: Num = None
    breakage_rounds: Int = None
    converged: Bool = None
    steps: Int = None
    relax_steps: Int = None
    e_relaxed: Num = None
    k0_relaxed: Num = None


class StageMeasures(_Open):
    max_kinetic_to_elastic: Num = None
    max_inertial_number: Num = None


class QuasiStatic(StageMeasures):
    stages: dict[str, StageMeasures] | None = None


class Timing(_Open):
    wall_seconds: Num = None
    steps: Int = None
    steps_computed: Int = None
    reused_stages: list[StrictStr] | None = None


class Summary(_Open):
    spec_hash: Str = None
    compression: Curve | None = None
    reference_compression: Curve | None = None
    wetting: list[Wetting] | None = None
    quasi_static: QuasiStatic | None = None
    warnings: list[StrictStr] | None = None
    timing: Timing | None = None


def field_name(loc):
    return ".".join(["summary", *(str(p) for p in loc)])


def parse_upload(raw: bytes, max_depth=64):
    """(summary, []) or (None, [(loc, message)]) for a worker's summary JSON: the
    checks of a JSON body first (service.http.jsonbody: depth, NaN and Infinity, lone
    surrogates), then the contract's types."""
    bad = jsonbody.problems(raw, max_depth)
    if bad:
        return None, [(["body", "summary", *loc[1:]], f"{field_name(loc[1:])}: {msg}")
                      for loc, msg in bad[:20]]
    summary = json.loads(raw)
    if not isinstance(summary, dict):
        return None, [(["body", "summary"], "summary: not a JSON object")]
    try:
        Summary.model_validate(summary)
    except ValidationError as exc:
        return None, [(["body", "summary", *e["loc"]],
                       f"{field_name(e['loc'])}: {e['msg']}"[:300])
                      for e in exc.errors()[:20]]
    return summary, []


def _at(root, path):
    for p in path:
        root = root[p]
    return root


def _repair(summary, errors, tried):
    """Null the value at each error (a second time there: remove it); an entry whose
    required key is missing goes from its list. Removals last, highest index first."""
    drop = []
    for e in errors:
        loc = tuple(e["loc"])
        if e["type"] == "missing":
            loc = loc[:-1]
            tried.add(loc)
        if not loc:
            return False
        try:
            parent = _at(summary, loc[:-1])
        except (KeyError, IndexError, TypeError):
            continue
        if loc in tried:
            drop.append((loc[:-1], loc[-1], parent))
        else:
            tried.add(loc)
            parent[loc[-1]] = None
    for _path, key, parent in sorted(drop, key=lambda d: (str(d[0]), -d[1] if
                                                          isinstance(d[1], int) else 0)):
        try:
            del parent[key]
        except (KeyError, IndexError, TypeError):
            pass
    return True


def clean(summary, model=Summary):
    """`summary` with what the model refuses nulled or dropped (in place); {} if it is
    not a dict or cannot be repaired."""
    if not isinstance(summary, dict):
        return {}
    tried = set()
    for _ in range(12):
        try:
            model.model_validate(summary)
            return summary
        except ValidationError as exc:
            if not _repair(summary, exc.errors(), tried):
                return {}
        except RecursionError:
            return {}
    return {}


def _loads(text):
    """JSON text → value, NaN, Infinity and overflowing numbers (1e999) as None."""
    def number(s):
        v = float(s)
        return v if v - v == 0 else None

    return json.loads(text, parse_constant=lambda _c: None, parse_float=number)


def stored(text) -> dict:
    """A stored summary (the jobs.summary_json text, or already decoded) for a reader:
    {} when absent or not a JSON object; NaN and Infinity read as null."""
    if text is None:
        return {}
    if isinstance(text, (str, bytes)):
        try:
            text = _loads(text)
        except (ValueError, RecursionError):
            return {}
    return clean(text)


class _WettingOnly(_Open):
    wetting: list[Wetting] | None = None
    warnings: list[StrictStr] | None = None


def wetting_of(text) -> tuple[list[dict], list[str]]:
    """(wetting entries, warnings) of a stored summary, each well typed; for the readers
    that need only those (the sweep's wide table, its flags)."""
    if isinstance(text, (str, bytes)):
        try:   # json's own floats (NaN, 1e999 in a known key fail the model: null)
            text = json.loads(text)
        except (ValueError, RecursionError):
            return [], []
    s = clean(text, _WettingOnly)
    return s.get("wetting") or [], s.get("warnings") or []


__all__ = ["Summary", "Wetting", "clean", "field_name", "parse_upload", "stored",
           "wetting_of"]
