"""`wetdem schedule add|ls|pause|resume|rm`: cron schedules that submit a sweep."""

from pathlib import Path
from typing import Annotated

import typer

from .common import EXIT_BAD_INPUT, JsonOption, UrlOption, connect, err, load_file, print_json
from .tables import table, when_in

app = typer.Typer(no_args_is_help=True, help="Cron schedules that submit a sweep.")


@app.command("add")
def schedule_add(
    file: Annotated[Path, typer.Argument(help="a sweep file (TOML or JSON, with `base`)")],
    cron: Annotated[str, typer.Option(help="cron expression, e.g. '0 3 * * *' (five "
                                           "fields, or six with seconds last)")],
    timezone: Annotated[str, typer.Option(help="IANA time zone of the cron times")] = "UTC",
    name: Annotated[str | None, typer.Option(
        help="the schedule's name (default: the sweep's `name` in FILE, else FILE's "
             "name without its suffix)")] = None,
    paused: Annotated[bool, typer.Option("--paused", help="create it disabled")] = False,
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """Submit FILE's sweep on a cron schedule; print the schedule's ID (c…)."""
    data = load_file(file)
    if "base" not in data:
        err(f"error: {file} is not a sweep (it has no `base`)")
        raise typer.Exit(EXIT_BAD_INPUT)
    sweep = dict(data)
    sweep.setdefault("name", file.stem)
    body = {"name": name or sweep["name"], "cron": cron, "timezone": timezone,
            "sweep": sweep, "enabled": not paused}
    with connect(url) as c:
        sched = c.add_schedule(body)
    if as_json:
        print_json(sched)
        return
    err(f"schedule {sched['id']} ({sched['name']}): '{sched['cron']}' {sched['timezone']}, "
        f"{_next(sched)}")
    typer.echo(sched["id"])


@app.command("ls")
def schedule_ls(url: UrlOption = None, as_json: JsonOption = False):
    """List the schedules."""
    with connect(url) as c:
        rows = c.schedules()
    if as_json:
        print_json(rows)
        return
    table(["id", "name", "cron", "timezone", "enabled", "next", "last", "fired"],
          [[r["id"], r["name"], r["cron"], r["timezone"], "yes" if r["enabled"] else "no",
            next_fire(r), when_in(r["last_fire_at"], r["timezone"]), len(r["firings"])]
           for r in rows], title="schedules")


def next_fire(sched):
    """When it fires next, in its own time zone; nothing while it is paused."""
    if not sched["enabled"]:
        return "paused"
    return when_in(sched["next_fire_at"], sched["timezone"])


def _next(sched):
    return "paused" if not sched["enabled"] else f"next at {next_fire(sched)}"


def _set_enabled(schedule_id, enabled, url, as_json):
    with connect(url) as c:
        sched = c.edit_schedule(schedule_id, {"enabled": enabled})
    if as_json:
        print_json(sched)
    else:
        typer.echo(f"{sched['id']} {'resumed, ' if enabled else ''}{_next(sched)}")


@app.command("pause")
def schedule_pause(schedule_id: str, url: UrlOption = None, as_json: JsonOption = False):
    """Stop a schedule from firing (it keeps its definition)."""
    _set_enabled(schedule_id, False, url, as_json)


@app.command("resume")
def schedule_resume(schedule_id: str, url: UrlOption = None, as_json: JsonOption = False):
    """Let a paused schedule fire again, from its next tick."""
    _set_enabled(schedule_id, True, url, as_json)


@app.command("rm")
def schedule_rm(schedule_id: str, url: UrlOption = None):
    """Delete a schedule (the sweeps it submitted stay)."""
    with connect(url) as c:
        c.remove_schedule(schedule_id)
    typer.echo(f"{schedule_id} removed")
