"""Client commands (httpx against --url) that change jobs' states: `cancel`, `retry`
(a job, or each job of a sweep)."""

import typer

from .client_cmds import IdArgument
from .common import EXIT_FAILED, JsonOption, UrlOption, connect, err, kind, print_json
from .tables import describe, sweep_done

app = typer.Typer()


@app.command()
def cancel(id_: IdArgument, url: UrlOption = None, as_json: JsonOption = False):
    """Cancel a queued or running job, or every queued or running job of a sweep."""
    k = kind(id_)
    with connect(url) as c:
        if k == "sweep":
            if sweep_done(c.sweep(id_)):  # the service would answer 200 all the same
                err(f"error: sweep {id_} has no queued or running jobs to cancel")
                raise typer.Exit(EXIT_FAILED)
            obj = c.cancel_sweep(id_)
        else:
            obj = c.cancel_job(id_)
    if as_json:
        print_json(obj)
    else:
        typer.echo(describe(k, obj))


def _retried(before, job):
    """describe(job), and the re-pin if the service re-pinned it."""
    text = describe("job", job)
    if before is not None and before != job["engine_version"]:
        text += (f" (re-pinned from engine {before}, which no worker runs, to "
                 f"{job['engine_version']})")
    return text


@app.command()
def retry(id_: IdArgument, url: UrlOption = None, as_json: JsonOption = False):
    """Queue a failed, cancelled or suspect job again, or give a queued one fresh attempts;
    a job of an engine identity no worker has is re-pinned to the service's (a sweep: each
    such job)."""
    k = kind(id_)
    with connect(url) as c:
        if k == "job":
            before = c.job(id_).get("engine_version")
            job = c.retry_job(id_)
            if as_json:
                print_json(job)
            else:
                typer.echo(_retried(before, job))
            return
        c.sweep(id_)  # 404 for an unknown sweep
        todo = [j for j in c.jobs(sweep=id_, limit=100_000)
                if j["state"] in ("failed", "cancelled", "queued") or j.get("suspect")]
        if not todo:
            err(f"error: sweep {id_} has no failed, cancelled, suspect or queued jobs")
            raise typer.Exit(EXIT_FAILED)
        retried = [(j["engine_version"], c.retry_job(j["id"])) for j in todo]
    if as_json:
        print_json([j for _, j in retried])
    else:
        for before, j in retried:
            typer.echo(_retried(before, j))
