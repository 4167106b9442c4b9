"""Client commands (httpx against --url) that fetch a job's or sweep's outputs:
`results`, `plot` (a job or sweep ID; a local file goes to local.plot_local),
`download`."""

import csv
import io
import re
import sys
from pathlib import Path
from typing import Annotated, Literal

import typer

from .client_cmds import IdArgument
from .common import (EXIT_BAD_INPUT, EXIT_FAILED, JsonOption, UrlOption, connect, err, kind,
                     looks_like_id, print_json, write_atomic)
from .local import plot_local
from .tables import print_summary, sweep_table, tidy_table

RESULT_KINDS = ("summary", "void-ratio", "stress-path", "gsd", "fractal", "fabric", "k0")
ResultKind = Literal[RESULT_KINDS]

app = typer.Typer()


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


def _fetch_plots(c, job_id, out: Path, formats=("png",), style=None):
    for name in c.plot_names(job_id):
        if not _usable(name):
            continue
        for fmt in formats:
            path = out / f"{name}.{fmt}"
            write_atomic(path, c.plot(job_id, name, fmt, **(style or {})))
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


def _plot_sweep(c, sweep_id, out: Path, formats, x=None, by=None, only=None, style=None,
                every=False):
    style = style or {}
    sweep = c.sweep(sweep_id)  # 404 for an unknown sweep
    if only:   # one sweep figure, in the formats asked for
        for fmt in formats:
            path = out / f"{only}.{fmt}"
            write_atomic(path, c.sweep_plot(sweep_id, only, fmt, x=x, by=by, **style))
            typer.echo(str(path))
        return
    varied = sweep["varied"]
    jobs = sorted(c.jobs(sweep=sweep_id, limit=100_000), key=lambda j: j["seq"])
    done = [j for j in jobs if j["state"] == "succeeded"]
    for j in jobs:
        if j["state"] != "succeeded":
            err(f"skipping job {j['id']}: {j['state']}")
    if not done:
        err(f"error: sweep {sweep_id} has no succeeded jobs")
        raise typer.Exit(EXIT_FAILED)
    index = c.sweep_plot_index(sweep_id)
    main = set(index.get("main", index["plots"]))
    for name in index["plots"]:  # the sweep's figures, at the top
        if _usable(name) and (every or name in main):
            for fmt in FORMATS:
                path = out / f"{name}.{fmt}"
                write_atomic(path, c.sweep_plot(sweep_id, name, fmt, x=x, by=by, **style))
                typer.echo(str(path))
    index = io.StringIO()
    w = csv.writer(index, lineterminator="\n")
    w.writerow(["folder", "job_id", *varied])
    for j in done:
        folder = job_folder(j["id"], j["params"], varied)
        w.writerow([folder, j["id"], *(_plain(j["params"].get(p)) for p in varied)])
        _fetch_plots(c, j["id"], out / folder, formats, style)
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
    x: Annotated[str | None, typer.Option(
        "--x", help="a sweep's trend figures against this varied path (default: "
                    "sigma_v_mpa)")] = None,
    by: Annotated[str | None, typer.Option(
        "--by", help="a sweep's trend lines coloured by this varied path (or "
                     "sigma_v_mpa)")] = None,
    figure: Annotated[str | None, typer.Option(
        "--figure", help="a sweep: only this figure (e.g. trend_b_over_a), in --format's "
                         "formats")] = None,
    size: Annotated[str | None, typer.Option(
        "--size", help="every figure's size in inches, WIDTHxHEIGHT (e.g. 3.5x2.8)")] = None,
    dpi: Annotated[int | None, typer.Option("--dpi", help="PNG resolution (default 110)")]
    = None,
    style: Annotated[str | None, typer.Option(
        "--style", help="default, paper, talk or grayscale")] = None,
    every: Annotated[bool, typer.Option(
        "--all-metrics", help="a sweep: the trend of every tidy metric, not only the "
                              "page's main figures")] = False,
    url: UrlOption = None,
):
    """Draw the paper's kinds of figures into a directory.

    ID_OR_FILE is a local HDF5 results file of `wetdem run`, or a job ID (the service's
    plots of it), or a sweep ID: the sweep's main figures (the trends and maps of Δe,
    vertical strain, K0, particles, B and b/a, compression_overlay; with --all-metrics
    the trend of every tidy metric; PNG, SVG and PDF) at the top of OUT, each succeeded job's figures in
    OUT/<job_id>_<parameters>/, and OUT/index.csv mapping the folders to the parameters.
    With --figure only that sweep figure; --x and --by choose a trend's axes, e.g.
    `wetdem plot SWEEP --out figs --figure trend_b_over_a --x protocol.wetting.friction
    --by sigma_v_mpa`.
    """
    fmts = _formats(formats)
    opts = _style(size, dpi, style)
    if (x or by or figure) and not (looks_like_id(id_or_file) and kind(id_or_file) ==
                                    "sweep" and not Path(id_or_file).exists()):
        err("error: --x, --by and --figure are for a sweep ID")
        raise typer.Exit(EXIT_BAD_INPUT)
    if Path(id_or_file).exists() or not looks_like_id(id_or_file):
        plot_local(Path(id_or_file), out, fmts,
                   {"size": (opts["width"], opts["height"]) if "width" in opts else None,
                    "dpi": dpi, "style": style})
        return
    with connect(url) as c:
        if kind(id_or_file) == "job":
            _fetch_plots(c, id_or_file, out, fmts, opts)
            return
        _plot_sweep(c, id_or_file, out, fmts, x, by, figure, opts, every)


def _style(size, dpi, style):
    """The figure style options as the routes take them (width, height, dpi, style)."""
    from engine.viz.plots.figures import check_options

    opts = {}
    if size is not None:
        try:
            w, h = (float(v) for v in size.lower().split("x"))
        except ValueError:
            raise typer.BadParameter(f"--size is WIDTHxHEIGHT in inches (e.g. 3.5x2.8); "
                                     f"got {size!r}")
        opts.update(width=w, height=h)
    try:
        check_options((opts["width"], opts["height"]) if opts else None, dpi, style)
    except ValueError as exc:
        raise typer.BadParameter(str(exc))
    return {**opts, **({"dpi": dpi} if dpi else {}), **({"style": style} if style else {})}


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
