"""Client commands (httpx against --url): `submit`, `ls`, `show`, `wait`, `results`,
`plot`, `download`, `cancel`, `retry`."""

import csv
import io
import re
import sys
import time
from pathlib import Path
from typing import Annotated, Literal

import typer

from .common import (EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_TIMEOUT,
                     JsonOption, UrlOption, connect, err, kind, load_file, looks_like_id,
                     print_json, write_atomic)
from .local import plot_local
from .progress import Watch
from .tables import (describe, pct, phase_key, print_summary, show_job, show_sweep,
                     sweep_done, sweep_ok, sweep_progress, sweep_table, table, tidy_table,
                     when)

RESULT_KINDS = ("summary", "void-ratio", "stress-path", "gsd", "fractal", "fabric", "k0")
ResultKind = Literal[RESULT_KINDS]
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
    """Submit an experiment (a job) or a sweep to the service; print the new ID."""
    data = load_file(file)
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
    limit: Annotated[int, typer.Option(min=1, help="at most this many, newest first")] = 100,
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """List jobs (newest first), or sweeps with --sweeps."""
    if state is not None:
        from ..models import JobState

        if state not in {s.value for s in JobState}:
            err(f"error: --state must be one of {', '.join(s.value for s in JobState)}, "
                f"not {state!r}")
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
        rows = c.jobs(state=state, sweep=sweep, limit=limit)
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
    from ..models import FINISHED

    k = kind(id_)
    deadline = None if timeout is None else time.monotonic() + timeout
    with connect(url) as c:
        get = c.sweep if k == "sweep" else c.job
        obj = get(id_)
        lost_since = None
        try:
            with Watch() as watch:
                while True:
                    watch.update(phase_key(k, obj), describe(k, obj),
                                 sweep_progress(obj) if k == "sweep" else obj["progress"],
                                 obj.get("eta_seconds"))
                    if sweep_done(obj) if k == "sweep" else obj["state"] in FINISHED:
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
        elif k == "sweep":
            err(f"{describe(k, obj)}; `wetdem ls --sweep {id_} --state failed` "
                f"lists the failed jobs")
    raise typer.Exit(EXIT_OK if ok else EXIT_FAILED)


@app.command()
def results(
    id_: IdArgument,
    what: Annotated[ResultKind, typer.Option(
        "--what", help="what of a job's results")] = "summary",
    as_json: JsonOption = False,
    as_csv: Annotated[bool, typer.Option("--csv", help="a sweep's table as CSV")] = False,
    tidy: Annotated[bool, typer.Option(
        "--tidy", help="a sweep in the long format: one row per job and wetting stress "
                       "(GET /v1/sweeps/ID/results)")] = False,
    aggregate: Annotated[str | None, typer.Option(
        help="a sweep: fold rows over this varied path (e.g. specimen.seed): mean, std, "
             "n, 95 % CI")] = None,
    url: UrlOption = None,
):
    """Print a job's results, or a sweep's summary table.

    A job: a table of the per-wetting-stress results, or --what KIND as JSON. A sweep:
    one row per job (the varied parameters and key results), --csv for all columns;
    --tidy for one row per job and wetting stress (with --aggregate, folded as the tidy
    route does). On a terminal, a table too wide is shown with the columns that fit (Δe
    always) and the others named, or one record per row; no number is ever cut.
    """
    k = kind(id_)
    if as_json and as_csv:
        err("error: give --json or --csv, not both")
        raise typer.Exit(EXIT_BAD_INPUT)
    if k == "job" and (as_csv or aggregate or tidy):
        err(f"error: --csv, --tidy and --aggregate are for sweeps; {id_} is a job")
        raise typer.Exit(EXIT_BAD_INPUT)
    if k == "sweep" and what != "summary":
        err(f"error: --what is for jobs; {id_} is a sweep (its summary has every job's "
            f"key results; --json for all of them)")
        raise typer.Exit(EXIT_BAD_INPUT)
    with connect(url) as c:
        if k == "sweep" and tidy:
            if as_csv:
                typer.echo(c.sweep_results_csv(id_, aggregate), nl=False)
            elif as_json:
                print_json(c.sweep_rows(id_, aggregate))
            else:
                tidy_table(c.sweep_rows(id_, aggregate), id_, aggregate)
            return
        if k == "sweep":
            if as_csv:
                typer.echo(c.sweep_summary(id_, "csv", aggregate), nl=False)
                return
            summary = c.sweep_summary(id_, "json", aggregate)
            if as_json:
                print_json(summary)
            else:
                sweep_table(summary)
            return
        data = c.results(id_, what)
    if as_json:
        print_json(data)
    elif what == "summary":
        print_summary(data)
    elif sys.stdout.isatty():
        from rich.console import Console

        Console().print_json(data=data)
    else:
        print_json(data)


FORMATS = ("png", "svg", "pdf")


def _formats(text):
    fmts = [f.strip().lower() for f in text.split(",") if f.strip()]
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        raise typer.BadParameter(f"formats are a comma-separated choice of "
                                 f"{', '.join(FORMATS)}; got {text!r}")
    return fmts


def _usable(name):
    if not name or Path(name).name != name or name.startswith("."):
        err(f"skipping a figure with an unusable name: {name!r}")
        return False
    return True


def _fetch_plots(c, job_id, out: Path, formats=("png",)):
    for name in c.plot_names(job_id):
        if not _usable(name):
            continue
        for fmt in formats:
            path = out / f"{name}.{fmt}"
            write_atomic(path, c.plot(job_id, name, fmt))
            typer.echo(str(path))


_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]")


def job_folder(job_id, params, varied):
    """`<job_id>_<path>=<value>_…` with characters unsafe in file names replaced by -."""
    parts = [job_id] + [f"{p}={_plain(params.get(p))}" for p in varied]
    return _UNSAFE.sub("-", "_".join(parts))[:200]


def _plain(v):
    if isinstance(v, list):
        return ",".join(_plain(x) for x in v)
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _plot_sweep(c, sweep_id, out: Path, formats):
    sweep = c.sweep(sweep_id)  # 404 for an unknown sweep
    varied = sweep["varied"]
    jobs = sorted(c.jobs(sweep=sweep_id, limit=100_000), key=lambda j: j["seq"])
    done = [j for j in jobs if j["state"] == "succeeded"]
    for j in jobs:
        if j["state"] != "succeeded":
            err(f"skipping job {j['id']}: {j['state']}")
    if not done:
        err(f"error: sweep {sweep_id} has no succeeded jobs")
        raise typer.Exit(EXIT_FAILED)
    for name in c.sweep_plot_names(sweep_id):  # the sweep's figures, at the top
        if _usable(name):
            for fmt in FORMATS:
                path = out / f"{name}.{fmt}"
                write_atomic(path, c.sweep_plot(sweep_id, name, fmt))
                typer.echo(str(path))
    index = io.StringIO()
    w = csv.writer(index, lineterminator="\n")
    w.writerow(["folder", "job_id", *varied])
    for j in done:
        folder = job_folder(j["id"], j["params"], varied)
        w.writerow([folder, j["id"], *(_plain(j["params"].get(p)) for p in varied)])
        _fetch_plots(c, j["id"], out / folder, formats)
    write_atomic(out / "index.csv", index.getvalue().encode())
    typer.echo(str(out / "index.csv"))


@app.command()
def plot(
    id_or_file: Annotated[str, typer.Argument(
        metavar="ID_OR_FILE", help="a job or sweep ID of the service, or a local HDF5 "
                                   "results file of `wetdem run`")],
    out: Annotated[Path, typer.Option("--out", help="directory for the figure files")],
    formats: Annotated[str, typer.Option(
        "--format", help="the job figures' formats, comma-separated: png, svg, pdf")]
    = "png",
    url: UrlOption = None,
):
    """Draw the paper's kinds of figures into a directory.

    ID_OR_FILE is a local HDF5 results file of `wetdem run`, or a job ID (the service's
    plots of it), or a sweep ID: the sweep's figures (trend_*, compression_overlay,
    map_*; PNG, SVG and PDF) at the top of OUT, each succeeded job's figures in
    OUT/<job_id>_<parameters>/, and OUT/index.csv mapping the folders to the parameters.
    """
    fmts = _formats(formats)
    if Path(id_or_file).exists() or not looks_like_id(id_or_file):
        plot_local(Path(id_or_file), out, fmts)
        return
    with connect(url) as c:
        if kind(id_or_file) == "job":
            _fetch_plots(c, id_or_file, out, fmts)
            return
        _plot_sweep(c, id_or_file, out, fmts)


@app.command()
def download(
    id_: Annotated[str, typer.Argument(metavar="ID", help="a job ID")],
    out: Annotated[Path | None, typer.Option("-o", "--out", help="the HDF5 file to write "
                                                                 "(default: ID.h5)")] = None,
    url: UrlOption = None,
):
    """Download a job's HDF5 results file.

    Written as FILE.tmp, checked against the job's SHA-256, then renamed to FILE.
    """
    if kind(id_) != "job":
        err(f"error: download takes a job ID; {id_} is a sweep (`wetdem ls --sweep {id_}` "
            f"lists its jobs)")
        raise typer.Exit(EXIT_BAD_INPUT)
    out = out or Path(f"{id_}.h5")
    with connect(url) as c:
        job = c.job(id_)
        bar = None
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import (BarColumn, DownloadColumn, Progress,
                                       TransferSpeedColumn)

            bar = Progress(BarColumn(), DownloadColumn(), TransferSpeedColumn(),
                           console=Console(stderr=True), transient=True)
            task = bar.add_task("download", total=None)
            bar.start()

        def on_chunk(n, total):
            if bar is not None:
                bar.update(task, advance=n, total=total)

        try:
            path, sha, size = c.download(id_, out, on_chunk=on_chunk,
                                         expect_sha256=job.get("result_checksum"))
        finally:
            if bar is not None:
                bar.stop()
    err(f"{size} bytes, sha256 {sha}")
    typer.echo(str(path))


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


@app.command()
def retry(id_: IdArgument, url: UrlOption = None, as_json: JsonOption = False):
    """Queue a failed or cancelled job again (a sweep: each failed or cancelled job)."""
    k = kind(id_)
    with connect(url) as c:
        if k == "job":
            job = c.retry_job(id_)
            if as_json:
                print_json(job)
            else:
                typer.echo(describe(k, job))
            return
        c.sweep(id_)  # 404 for an unknown sweep
        todo = [j for j in c.jobs(sweep=id_, limit=100_000)
                if j["state"] in ("failed", "cancelled")]
        if not todo:
            err(f"error: sweep {id_} has no failed or cancelled jobs")
            raise typer.Exit(EXIT_FAILED)
        retried = [c.retry_job(j["id"]) for j in todo]
    if as_json:
        print_json(retried)
    else:
        for j in retried:
            typer.echo(describe("job", j))
