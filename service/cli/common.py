"""What the command modules share: exit statuses, common options, the service
connection (its errors become a message and an exit status) and input files."""

import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_UNREACHABLE, EXIT_NOT_FOUND, EXIT_SERVICE = 3, 4, 5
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
    from ..client import APIError, BadURL, Client, Unreachable

    url = url or load_settings().url
    try:
        with Client(url) as c:
            yield c
    except BadURL as exc:
        err(f"error: {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
    except Unreachable as exc:
        err(f"error: cannot reach the wetdem service at {url}: {exc}\n"
            f"  start one with `wetdem up`, or point --url or WETDEM_URL at it")
        raise typer.Exit(EXIT_UNREACHABLE)
    except APIError as exc:
        raise typer.Exit(report(exc))


def report(exc):
    """Print an APIError; return its exit status."""
    status = exc.status
    if status == 422:
        err("error: the service rejected the request:")
        for loc, msg in exc.errors:
            err(f"  {loc}: {msg}" if loc else f"  {msg}")
        return EXIT_BAD_INPUT
    detail = "; ".join(m for _, m in exc.errors)
    err(f"error: {detail}" if status < 400 or status in (404, 409, 410) else
        f"error: the service answered {status}: {detail}")
    if status in (404, 410):
        return EXIT_NOT_FOUND
    if status == 409:
        return EXIT_FAILED
    if status in (400, 401, 403, 413):
        return EXIT_BAD_INPUT
    return EXIT_SERVICE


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


def load_file(path: Path):
    import tomllib

    if not path.is_file():
        err(f"error: no such file: {path}")
        raise typer.Exit(EXIT_BAD_INPUT)
    text = path.read_text()
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            data = json.loads(text)
        elif suffix == ".toml":
            data = tomllib.loads(text)
        else:
            try:
                data = json.loads(text)
            except json.JSONDecodeError:
                data = tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind_ = "JSON" if suffix == ".json" else "TOML" if suffix == ".toml" else \
            "JSON or TOML"
        err(f"error: {path} is not valid {kind_}: {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
    if not isinstance(data, dict):
        err(f"error: {path} must hold a table (an object) at its top level")
        raise typer.Exit(EXIT_BAD_INPUT)
    return data
