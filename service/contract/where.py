"""The job filter `where=PATH=VALUE` (GET /v1/jobs, `wetdem ls --where`): PATH a dotted
field of the experiment spec (a value, not a table), VALUE a JSON scalar (a number,
true/false, "a quoted string") or else a bare string. Numbers match numerically
(0.2 == 0.20 == 2e-1), strings and booleans exactly; several filters are ANDed. The
filter reads the stored canonical spec of each job (defaults filled in), in SQL."""

import json
import math
import typing

from pydantic import BaseModel

from engine.io.spec import OPTIONAL_DEFAULTS, Experiment
from engine.io.spec_hints import did_you_mean


class WhereError(ValueError):
    pass


def _models(annotation):
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for a in typing.get_args(annotation) for m in _models(a)]


def _is_list(annotation):
    if typing.get_origin(annotation) in (list, tuple, set):
        return True
    return any(_is_list(a) for a in typing.get_args(annotation))


def _check_path(path):
    model, parts = Experiment, path.split(".")
    for i, part in enumerate(parts):
        field = model.model_fields.get(part)
        if field is None:
            where = ".".join(parts[:i]) or "the spec"
            raise WhereError(f"{path}: no field {part!r} in {where}"
                             f"{did_you_mean(Experiment, parts[:i + 1])}")
        inner = _models(field.annotation)
        if i == len(parts) - 1:
            if inner:
                raise WhereError(f"{path} is a table, not a value; name a field in it")
            if _is_list(field.annotation):
                raise WhereError(f"{path} is a list; filter on a single value")
            return
        if not inner:
            raise WhereError(f"{path}: {'.'.join(parts[:i + 1])} is a value, not a table")
        model = inner[0]
    if path.endswith("particles_csv"):
        raise WhereError(f"{path}: the particles' CSV text cannot be filtered on")


def parse(filters):
    """[(path, value)] of 'PATH=VALUE' texts, or WhereError naming the bad one."""
    out = []
    for f in filters or []:
        path, eq, raw = f.partition("=")
        path = path.strip()
        if not eq or not path or not raw.strip():
            raise WhereError(f"{f!r} is not PATH=VALUE (e.g. protocol.wetting.friction=0.2)")
        if path.endswith("particles_csv"):
            raise WhereError(f"{path}: the particles' CSV text cannot be filtered on")
        _check_path(path)
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw.strip()
        if isinstance(value, (list, dict)) or value is None:
            raise WhereError(f"{f!r}: the value must be a number, true/false or a string")
        if isinstance(value, float) and not math.isfinite(value):
            raise WhereError(f"{f!r}: the value must be finite")
        out.append((path, value))
    return out


def sql(filters, dialect):
    """(SQL condition on `spec_hash`, its bind parameters) for parsed filters."""
    conds, args = [], {}
    for k, (path, value) in enumerate(filters):
        parts = path.split(".")
        absent = ""
        if tuple(parts) in OPTIONAL_DEFAULTS and OPTIONAL_DEFAULTS[tuple(parts)] == value \
                and not isinstance(value, bool):
            absent = "IS NULL"        # left out of the canonical JSON at its default
        if dialect == "sqlite":
            jp = "$." + ".".join(f'"{p}"' for p in parts)
            args[f"wp{k}"] = jp
            t, x = f"json_type(spec_json, :wp{k})", f"json_extract(spec_json, :wp{k})"
            if isinstance(value, bool):
                c = f"{t} = '{'true' if value else 'false'}'"
            elif isinstance(value, (int, float)):
                c = f"({t} IN ('integer', 'real') AND {x} = :wv{k})"
                args[f"wv{k}"] = value
            else:
                c = f"({t} = 'text' AND {x} = :wv{k})"
                args[f"wv{k}"] = value
            if absent:
                c = f"({c} OR {t} IS NULL)"
        else:
            args[f"wp{k}"] = "{" + ",".join(parts) + "}"
            args[f"wv{k}"] = json.dumps(value)
            x = f"(CAST(spec_json AS jsonb) #> CAST(:wp{k} AS text[]))"
            c = f"{x} = CAST(:wv{k} AS jsonb)"
            if absent:
                c = f"({c} OR {x} IS NULL)"
        conds.append(c)
    if not conds:
        return "", {}
    return ("spec_hash IN (SELECT spec_hash FROM experiments WHERE "
            + " AND ".join(conds) + ")"), args
