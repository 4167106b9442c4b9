"""`wetdem extend SWEEP [FILE] [--seeds 6-10] [--set PATH=VALUES …]`: new values of a
stored sweep's axes (POST /v1/sweeps/{id}/extend). FILE is TOML or JSON with `grid`
(and/or `zip`) tables as a sweep file writes them; --seeds adds to `specimen.seed`;
--set PATH=V1,V2 adds to the grid axis PATH (each value a JSON number, true/false or
"string", else a bare string). Several sources add up; the sweep id goes to stdout."""

import json
from pathlib import Path
from typing import Annotated

import typer

from .common import (EXIT_BAD_INPUT, JsonOption, UrlOption, connect, err, load_file,
                     print_json)

app = typer.Typer()


def seeds(text):
    """'6-10' or '1,3,7-9' → [6, 7, 8, 9, 10] / [1, 3, 7, 8, 9]."""
    out = []
    for part in text.split(","):
        part = part.strip()
        lo, dash, hi = part.partition("-")
        try:
            if dash:
                a, b = int(lo), int(hi)
                if b < a:
                    raise ValueError
                out += list(range(a, b + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise typer.BadParameter(f"--seeds takes integers and ranges like 6-10 or "
                                     f"1,3,7-9, not {text!r}")
    return out


def scalar(raw):
    try:
        v = json.loads(raw)
    except ValueError:
        return raw.strip()
    return v


def set_values(text):
    path, eq, values = text.partition("=")
    if not eq or not path.strip() or not values.strip():
        raise typer.BadParameter(f"--set takes PATH=V1,V2 (e.g. "
                                 f"protocol.wetting.friction=0.15,0.45), not {text!r}")
    return path.strip(), [scalar(v) for v in values.split(",") if v.strip()]


@app.command()
def extend(
    sweep: Annotated[str, typer.Argument(metavar="SWEEP", help="the sweep's ID (s…)")],
    file: Annotated[Path | None, typer.Argument(metavar="FILE", help="TOML or JSON with `grid` and/or "
                                                     "`zip` tables of values to add")] = None,
    seed_range: Annotated[str | None, typer.Option("--seeds", help="seeds to add to "
                                                   "specimen.seed: 6-10 or 1,3,7-9")] = None,
    sets: Annotated[list[str] | None, typer.Option("--set", metavar="PATH=VALUES",
                                                   help="values to add to a grid axis, "
                                                        "comma-separated; repeatable")] = None,
    priority: Annotated[int | None, typer.Option(help="of the new jobs (default: the "
                                                      "sweep's)")] = None,
    force: Annotated[bool, typer.Option("--force", help="run the new state points even "
                                                        "where results exist")] = False,
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """Add seeds or grid values to a sweep: the existing jobs keep their IDs and
    results, only the new state points become jobs (reusing any stored result).

    A path the sweep does not vary or a value it has already is refused (exit 2) and
    nothing is stored."""
    grid, zip_ = {}, {}
    if file is not None:
        data = load_file(file)
        extra = sorted(set(data) - {"grid", "zip"})
        if extra:
            err(f"error: {file}: an extension holds only grid and zip tables, not "
                f"{', '.join(extra)}")
            raise typer.Exit(EXIT_BAD_INPUT)
        for name, into in (("grid", grid), ("zip", zip_)):
            table = data.get(name) or {}
            if not isinstance(table, dict):
                err(f"error: {file}: {name} must be a table of PATH = [values]")
                raise typer.Exit(EXIT_BAD_INPUT)
            into.update(table)
    if seed_range is not None:
        grid.setdefault("specimen.seed", []).extend(seeds(seed_range))
    for text in sets or []:
        path, values = set_values(text)
        grid.setdefault(path, []).extend(values)
    if not grid and not zip_:
        err("error: nothing to add: give FILE, --seeds or --set PATH=VALUES")
        raise typer.Exit(EXIT_BAD_INPUT)
    with connect(url) as c:
        out = c.extend_sweep(sweep, grid=grid, zip=zip_ or None, priority=priority,
                             force=force)
    if as_json:
        print_json(out)
        return
    n = len(out["job_ids"])
    err(f"extended sweep {out['id']} ({out['name']}): {n} new job{'s' * (n != 1)} "
        f"({out['reused']} reusing stored results), {out['n_jobs']} in all; follow it "
        f"with `wetdem wait {out['id']}`")
    typer.echo(out["id"])
