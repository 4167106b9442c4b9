"""Client commands (httpx against --url) that submit and follow: `submit`, `ls`, `show`,
`wait`; results_cmds.py fetches results and figures (`results`, `plot`, `download`),
control_cmds.py cancels and retries (`cancel`, `retry`)."""

import time
from pathlib import Path
from typing import Annotated

import typer

from .common import (EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_TIMEOUT,
                     JsonOption, UrlOption, check_locally, connect, err, kind, load_file,
                     print_json)
from .progress import Watch
from .tables import (describe, pct, phase_key, show_job, show_sweep, sweep_done, sweep_ok,
                     sweep_progress, table, when)

IdArgument = Annotated[str, typer.Argument(metavar="ID", help="a job (j…) or sweep (s…) ID")]

app = typer.Typer()


@app.command()
def submit(
    file: Annotated[Path, typer.Argument(help="an experiment spec, or a sweep (a file with "
                                              "a top-level `base`), TOML or JSON")],
    priority: Annotated[int | None, typer.Option(help="higher runs first (default: 0, or "
                                                      "the sweep file's)")] = None,
    force: Annotated[bool, typer.Option("--force", help="run again even if the same spec "
                                                        "has results")] = False,
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """Submit an experiment (a job) or a sweep to the service; print the new ID.

    The spec or sweep is validated here first (every expanded job, against the work
    budget of the WETDEM_* settings): a bad one is reported and nothing is sent."""
    data = load_file(file)
    check_locally(data)
    with connect(url) as c:
        if "base" in data:
            body = dict(data)
            body.setdefault("name", file.stem)
            if priority is not None:
                body["priority"] = priority
            if force:
                body["force"] = True
            sweep = c.submit_sweep(body)
            if as_json:
                print_json(sweep)
                return
            err(f"submitted sweep {sweep['id']} ({sweep['name']}): {sweep['n_jobs']} "
                f"jobs, varying {', '.join(sweep['varied']) or 'nothing'}; "
                f"follow it with `wetdem wait {sweep['id']}`")
            typer.echo(sweep["id"])
            return
        job = c.submit_job(data, priority or 0, force)
        if as_json:
            print_json(job)
            return
        if job.get("reused_from"):
            err(f"job {job['id']} reuses the results of job {job['reused_from']} "
                f"(the same spec; --force runs it again)")
        else:
            err(f"submitted job {job['id']} ({job['state']}); follow it with "
                f"`wetdem wait {job['id']}`")
        typer.echo(job["id"])


@app.command("ls")
def list_(
    state: Annotated[str | None, typer.Option(help="only jobs (or sweeps) in this state: "
                                                   "queued, running, succeeded, failed, "
                                                   "cancelled")] = None,
    sweep: Annotated[str | None, typer.Option(help="only the jobs of this sweep")] = None,
    sweeps: Annotated[bool, typer.Option("--sweeps", help="list sweeps, not jobs")] = False,
    where: Annotated[list[str] | None, typer.Option(
        "--where", metavar="PATH=VALUE", help="only jobs whose spec has this value "
        "(e.g. protocol.wetting.friction=0.2; numbers match numerically); repeatable, "
        "all must match")] = None,
    limit: Annotated[int, typer.Option(min=1, help="at most this many, newest first")] = 100,
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """List jobs (newest first), or sweeps with --sweeps."""
    if state is not None:
        from ..contract.states import JobState

        if state not in {s.value for s in JobState}:
            err(f"error: --state must be one of {', '.join(s.value for s in JobState)}, "
                f"not {state!r}")
            raise typer.Exit(EXIT_BAD_INPUT)
    if sweeps and where:
        err("error: --where filters jobs; it does not apply to --sweeps")
        raise typer.Exit(EXIT_BAD_INPUT)
    if sweeps and sweep:
        err("error: give --sweeps (list sweeps) or --sweep ID (its jobs), not both")
        raise typer.Exit(EXIT_BAD_INPUT)
    with connect(url) as c:
        if sweeps:
            rows = c.sweeps(limit=limit)
            if state:
                rows = [s for s in rows if s["state"] == state]
            if as_json:
                print_json(rows)
                return
            table(["id", "name", "state", "progress", "jobs", "succeeded", "failed",
                   "cancelled", "created"],
                  [(s["id"], s["name"], s["state"], pct(sweep_progress(s)), s["n_jobs"],
                    s["counts"].get("succeeded", 0), s["counts"].get("failed", 0),
                    s["counts"].get("cancelled", 0), when(s["created_at"]))
                   for s in rows])
            return
        if sweep:
            c.sweep(sweep)  # the job list of an unknown sweep is empty, not a 404
        rows = c.jobs(state=state, sweep=sweep, limit=limit, where=where)
        if as_json:
            print_json(rows)
            return
        table(["id", "state", "progress", "phase", "attempts", "sweep", "created"],
              [(j["id"], j["state"], pct(j["progress"]), j["phase"],
                f"{j['attempts']}/{j['max_attempts']}", j["sweep_id"],
                when(j["created_at"])) for j in rows])


@app.command()
def show(id_: IdArgument, url: UrlOption = None, as_json: JsonOption = False):
    """Show a job (its state, parameters and recent events) or a sweep and its jobs."""
    k = kind(id_)
    with connect(url) as c:
        if k == "job":
            job = c.job(id_)
            if as_json:
                print_json(job)
            else:
                show_job(job)
            return
        sweep = c.sweep(id_)
        if as_json:
            print_json(sweep)
            return
        jobs = c.jobs(sweep=id_, limit=100_000)
        show_sweep(sweep, sorted(jobs, key=lambda j: (j["created_at"] or "", j["id"])))


@app.command()
def wait(
    id_: IdArgument,
    timeout: Annotated[float | None, typer.Option(help="give up after this many seconds "
                                                       "(exit 124)")] = None,
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """Follow a job or sweep with a live progress bar until it ends.

    Like `gh run watch`: the exit status is the outcome, 0 succeeded, 1 failed or
    cancelled (a sweep: any of its jobs), 124 --timeout ran out.
    """
    from ..client import Unreachable
    from ..contract.states import FINISHED

    k = kind(id_)
    deadline = None if timeout is None else time.monotonic() + timeout
    with connect(url) as c:
        get = c.sweep if k == "sweep" else c.job
        obj = get(id_)
        lost_since = None
        try:
            with Watch() as watch:
                while True:
                    ended = sweep_done(obj) if k == "sweep" else obj["state"] in FINISHED
                    watch.update(phase_key(k, obj), describe(k, obj),
                                 sweep_progress(obj) if k == "sweep" else obj["progress"],
                                 obj.get("eta_seconds"),
                                 obj["state"] if ended and obj["state"] != "succeeded"
                                 else None)
                    if ended:
                        break
                    if deadline is not None and time.monotonic() >= deadline:
                        err(f"timed out after {timeout:g} s: {describe(k, obj)}")
                        raise typer.Exit(EXIT_TIMEOUT)
                    time.sleep(0.5 if deadline is None else
                               max(0.0, min(0.5, deadline - time.monotonic())))
                    try:
                        obj = get(id_)
                        lost_since = None
                    except Unreachable:  # the service may be restarting: keep trying
                        lost_since = lost_since or time.monotonic()
                        if time.monotonic() - lost_since > 15:
                            raise
        except KeyboardInterrupt:
            err(f"interrupted; {k} {id_} goes on (`wetdem cancel {id_}` stops it)")
            raise typer.Exit(EXIT_INTERRUPTED)
    ok = sweep_ok(obj) if k == "sweep" else obj["state"] == "succeeded"
    if as_json:
        print_json(obj)
    else:
        typer.echo(f"{id_} {obj['state']}")
    if not ok:
        if k == "job" and obj.get("error"):
            err(f"error: {obj['error'].strip().splitlines()[0]}  "
                f"(`wetdem show {id_}` for more)")
        elif k == "sweep" and obj["counts"].get("failed", 0):
            err(f"{describe(k, obj)}; `wetdem ls --sweep {id_} --state failed` "
                f"lists the failed jobs")
        elif k == "sweep":
            c = obj["counts"]
            ran = c.get("succeeded", 0) + c.get("failed", 0)
            err(f"{describe(k, obj)}; {ran} of {obj['n_jobs']} jobs ran to an end before "
                f"it was cancelled")
    raise typer.Exit(EXIT_OK if ok else EXIT_FAILED)
