"""What the command modules share: exit statuses, common options, the service
connection (its errors become a message and an exit status) and input files."""

import datetime as dt
import json
import math
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_UNREACHABLE, EXIT_NOT_FOUND, EXIT_SERVICE = 3, 4, 5
EXIT_AUTH = 6    # 401/403: the service wants another token (WETDEM_API_TOKEN)
EXIT_TIMEOUT, EXIT_INTERRUPTED = 124, 130

UrlOption = Annotated[str | None, typer.Option(
    "--url", help="the wetdem service (default: WETDEM_URL or http://127.0.0.1:8000)",
    show_default=False)]
JsonOption = Annotated[bool, typer.Option("--json", help="print the service's JSON")]


def err(text):
    typer.echo(text, err=True)


def floats(text, name):
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise typer.BadParameter(f"{name} must be comma-separated numbers, got {text!r}")


def load_settings(**kw):
    from pydantic import ValidationError

    from ..settings import Settings

    try:
        return Settings(**kw)
    except ValidationError as exc:
        err("error: bad WETDEM_* settings:")
        for e in exc.errors():
            err(f"  {'.'.join(map(str, e['loc']))}: {e['msg']}")
        raise typer.Exit(EXIT_BAD_INPUT)


@contextmanager
def connect(url):
    """A Client for --url; the service's errors become a message and an exit status."""
    from .extras import require

    require("worker")
    from ..client import APIError, BadURL, Client, Unreachable

    url = url or load_settings().url
    try:
        with Client(url) as c:
            yield c
    except BadURL as exc:
        err(f"error: {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
    except Unreachable as exc:
        err(f"error: {exc}\n"
            f"  start one with `wetdem up`, or point --url or WETDEM_URL at it")
        raise typer.Exit(EXIT_UNREACHABLE)
    except APIError as exc:
        raise typer.Exit(report(exc))


def report(exc):
    """Print an APIError; return its exit status."""
    status = exc.status
    if status == 422:
        show_errors("error: the service rejected the request:", exc.errors)
        return EXIT_BAD_INPUT
    if status in (401, 403):
        detail = "; ".join(m for _, m in exc.errors)
        given = bool(os.environ.get("WETDEM_API_TOKEN"))
        if status == 401 and not given:
            hint = "set WETDEM_API_TOKEN to the service's API token"
        else:
            hint = ("WETDEM_API_TOKEN is set but not accepted: set it to the service's API "
                    "token (not the worker token)")
        err(f"error: the service answered {status} ({detail}): {hint}")
        return EXIT_AUTH
    detail = "; ".join(m for _, m in exc.errors)
    err(f"error: {detail}" if status < 400 or status in (404, 409, 410) else
        f"error: the service answered {status}: {detail}")
    if status in (404, 410):
        return EXIT_NOT_FOUND
    if status == 409:
        return EXIT_FAILED
    if status in (400, 413):
        return EXIT_BAD_INPUT
    return EXIT_SERVICE


def show_errors(title, errors):
    """A title and a line per (field, message)."""
    err(title)
    for loc, msg in errors:
        err(f"  {loc}: {msg}" if loc else f"  {msg}")


def check_locally(data):
    """Validate a job spec or a sweep (a table with `base`) as the service would, before
    anything is sent: a bad one is reported, with the same paths, and exit 2. What only
    the service can judge (its own WETDEM_* limits, if they differ) it still checks."""
    from engine.io.spec import SpecError, load_spec
    from engine.protocol import budget

    from ..client import loc_text

    if "base" in data:
        from ..sweeps.expansion import SweepError, expand

        axes = [data.get(k) for k in ("grid", "zip")]
        if not all(a is None or isinstance(a, dict) for a in axes) or not (
                data.get("overrides") is None or isinstance(data.get("overrides"), list)):
            return   # a malformed body: the service's schema says what is wrong
        try:
            expand(data["base"], axes[0], axes[1], data.get("overrides"))
        except SweepError as exc:
            show_errors("error: the sweep is not valid (nothing was sent):",
                        [(loc_text(loc), m) for loc, m in exc.errors])
            raise typer.Exit(EXIT_BAD_INPUT)
        return
    try:
        budget.enforce(load_spec(data))
    except SpecError as exc:
        show_errors("error: the spec is not valid (nothing was sent):", exc.errors)
        raise typer.Exit(EXIT_BAD_INPUT)


def looks_like_id(text):
    return text[:1] in ("j", "s") and text.isalnum()


def kind(id_):
    """'job' or 'sweep' from the ID's first letter; anything else is not found."""
    from ..client import kind_of

    k = kind_of(id_) if id_.isalnum() else None
    if k is None:
        err(f"error: no job or sweep {id_!r} (job IDs start with j, sweep IDs with s)")
        raise typer.Exit(EXIT_NOT_FOUND)
    return k


def print_json(obj):
    typer.echo(json.dumps(obj, indent=2))


def write_atomic(path: Path, data: bytes):
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


MAX_DEPTH = 32  # nesting of tables/arrays in an input file; a spec needs about 5


class BadFile(ValueError):
    """An input file that cannot be used, with a one-line reason."""


def parse_file(path: Path):
    """A JSON or TOML file (by its suffix; else JSON, then TOML) as a dict. Raises BadFile
    for text that is not UTF-8, that does not parse, that nests deeper than MAX_DEPTH or
    that holds a NaN or an infinity (TOML's nan/inf, JSON's NaN/Infinity)."""
    import tomllib

    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise BadFile(f"is not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line})")
    suffix = path.suffix.lower()
    kinds = {".json": ["JSON"], ".toml": ["TOML"]}.get(suffix, ["JSON", "TOML"])
    for i, kind_ in enumerate(kinds):
        try:
            data = (json.loads(text, parse_constant=_no_constant) if kind_ == "JSON"
                    else tomllib.loads(text))
            break
        except RecursionError:
            raise BadFile(f"nests tables or arrays too deeply (at most {MAX_DEPTH} levels)")
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
            if i == len(kinds) - 1:
                raise BadFile(f"is not valid {' or '.join(kinds)}: {exc}")
        except ValueError as exc:  # NaN or Infinity in JSON
            raise BadFile(str(exc))
    if not isinstance(data, dict):
        raise BadFile("must hold a table (an object) at its top level")
    _check_tree(data)
    return data


def _no_constant(name):
    raise ValueError(f"holds {name}: numbers must be finite")


def _check_tree(data):
    """Depth and finiteness, without recursion (so a deep tree cannot overflow)."""
    stack = [(data, "", 1)]
    while stack:
        obj, path, depth = stack.pop()
        if depth > MAX_DEPTH:
            where = path if len(path) <= 60 else path[:60] + "…"
            raise BadFile(f"nests tables or arrays too deeply at {where} (at most "
                          f"{MAX_DEPTH} levels)")
        items = obj.items() if isinstance(obj, dict) else enumerate(obj)
        for k, v in items:
            sub = f"{path}[{k}]" if isinstance(obj, list) else f"{path}.{k}" if path else k
            if isinstance(v, float) and not math.isfinite(v):
                raise BadFile(f"holds {v} at {sub}: numbers must be finite")
            if (isinstance(v, str) and not _utf8(v)) or not _utf8(str(k)):
                raise BadFile(f"holds a lone surrogate (\\ud800-\\udfff) in a string at "
                              f"{sub.encode('utf-8', 'replace').decode()}")
            if isinstance(v, (dt.date, dt.time)):  # TOML dates have no JSON form
                raise BadFile(f"holds the date or time {v} at {sub}: give it as a string")
            if isinstance(v, (dict, list)):
                stack.append((v, sub, depth + 1))


def _utf8(text):
    try:
        text.encode("utf-8")
        return True
    except UnicodeEncodeError:
        return False


def load_file(path: Path, missing="no such file"):
    """parse_file for a command: a bad file is a one-line error and exit 2."""
    if not path.is_file():
        err(f"error: {missing}: {path}")
        raise typer.Exit(EXIT_BAD_INPUT)
    try:
        return parse_file(path)
    except BadFile as exc:
        err(f"error: {path} {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
    except OSError as exc:
        err(f"error: cannot read {path}: {exc.strerror or exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
