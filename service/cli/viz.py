"""`wetdem export` and `wetdem movie`: a run's states and snapshots for ParaView and
OVITO, and movies of its snapshots — from a local results file (engine.viz.export,
engine.viz.movie, with a progress bar) or from a job of the service (its export and movie
routes)."""

import io
import sys
import zipfile
from pathlib import Path
from typing import Annotated

import typer

from .common import (EXIT_BAD_INPUT, EXIT_NOT_FOUND, EXIT_TIMEOUT, UrlOption, connect, err,
                     looks_like_id)

app = typer.Typer()

StageOption = Annotated[str | None, typer.Option(
    "--stage", help="a snapshot series: compress, wet (with --sigma) or reference")]
SigmaOption = Annotated[float | None, typer.Option(
    "--sigma", help="the wetting stress of --stage wet [MPa]")]


class Bar:
    """A progress bar on a terminal stderr (rich), else a line per 10 %."""

    def __init__(self, what):
        self.what, self.live, self.last = what, sys.stderr.isatty(), -1

    def __enter__(self):
        if self.live:
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)

            self.bar = Progress(TextColumn(self.what), BarColumn(), MofNCompleteColumn(),
                                TimeElapsedColumn(), TimeRemainingColumn(),
                                console=Console(stderr=True), transient=True)
            self.bar.start()
            self.task = self.bar.add_task(self.what, total=None)
        return self

    def __call__(self, done, total):
        if self.live:
            self.bar.update(self.task, completed=done, total=total)
            return
        tenth = int(10 * done / total) if total else 0
        if tenth != self.last:
            self.last = tenth
            err(f"{self.what}: {done}/{total} ({100 * done / max(total, 1):.0f} %)")

    def __exit__(self, *exc):
        if self.live:
            self.bar.stop()


def _group(stage, sigma):
    from engine.io import snapshots

    if stage is None and sigma is None:
        return None
    try:
        return snapshots.resolve(stage or "wet", sigma)
    except ValueError as exc:
        err(f"error: {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)


def _local(path):
    """A local results file, or None if the argument is a job ID."""
    p = Path(path)
    if p.exists():
        return p
    if looks_like_id(path):
        return None
    err(f"error: no such results file: {path} (nor a job ID: those start with j)")
    raise typer.Exit(EXIT_BAD_INPUT)


@app.command()
def export(
    job_or_file: Annotated[str, typer.Argument(
        metavar="JOB_OR_FILE", help="a job ID of the service, or a local HDF5 results file")],
    out: Annotated[Path, typer.Option("--out", help="the directory to write")],
    format: Annotated[str, typer.Option(
        "--format", help="vtk (ParaView: .vtp + .pvd), vtkhdf (ParaView: three .vtkhdf "
                          "files a series) or lammps-dump (OVITO)")] = "vtk",
    stage: StageOption = None,
    sigma: SigmaOption = None,
    timeout: Annotated[float, typer.Option(
        "--timeout", help="how long to wait for the service's export [s]")] = 3600.0,
    url: UrlOption = None,
):
    """Write a run's states and snapshots for ParaView (vtk) or OVITO (lammps-dump).

    vtk: OUT/<series>.pvd (open it in ParaView) with one .vtp per state or snapshot
    (point data radius, velocity, omega, diameter_mm, force, torque, stress; field data
    sigma_v_mpa, e, steps, round, t), OUT/<series>_contacts.pvd (the contact network as
    lines, cell data fn, ft) and OUT/<series>_walls.pvd (the four walls). vtkhdf: the
    same in OUT/<series>.vtkhdf, <series>_contacts.vtkhdf, <series>_walls.vtkhdf.
    lammps-dump: OUT/<series>.dump. Series:
    `states` and each snapshot group (compress, wet_<σ>MPa, reference); --stage/--sigma
    pick one. For a job of the service, the service writes the files (in the
    background, once per result) and this waits for them.
    """
    from engine.viz import export as ex

    if format not in ex.FORMATS:
        err(f"error: --format must be one of {', '.join(ex.FORMATS)}, not {format!r}")
        raise typer.Exit(EXIT_BAD_INPUT)
    group = _group(stage, sigma)
    path = _local(job_or_file)
    if path is None:
        content = _remote(job_or_file, timeout, url, "export", lambda c, wait: c.export(
            job_or_file, format, stage=None if group is None else stage or "wet",
            sigma=sigma if group is not None else None, timeout=timeout, on_wait=wait))
        prefix = f"{job_or_file}/"
        with zipfile.ZipFile(io.BytesIO(content)) as z:
            names = [n for n in z.namelist() if n.startswith(prefix)]
            for n in names:
                target = out / n[len(prefix):]
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(z.read(n))
        files = [n[len(prefix):] for n in names]
    else:
        try:
            with Bar(f"export {format}") as bar:
                files = ex.export(path, out, format, only=None if group is None else [group],
                                  progress=bar)
        except KeyError as exc:
            err(f"error: {exc.args[0]}")
            raise typer.Exit(EXIT_NOT_FOUND)
    for f in files:
        if f.endswith((".pvd", ".dump", ".vtkhdf")):
            typer.echo(str(out / f))
    err(f"{len(files)} files in {out}")


@app.command()
def movie(
    job_or_file: Annotated[str, typer.Argument(
        metavar="JOB_OR_FILE", help="a job ID of the service, or a local HDF5 results file")],
    out: Annotated[Path, typer.Option("--out", help="the movie to write: .mp4 or .gif")],
    stage: Annotated[str, typer.Option(
        "--stage", help="the snapshot series: compress, wet (with --sigma) or "
                        "reference")] = "wet",
    sigma: SigmaOption = None,
    color_by: Annotated[str, typer.Option(
        "--color-by", help="size (diameter), speed or omega")] = "size",
    force_chains: Annotated[bool, typer.Option(
        "--force-chains", help="draw the normal forces as lines")] = False,
    fps: Annotated[int, typer.Option("--fps", min=1, max=120)] = 12,
    timeout: Annotated[float, typer.Option(
        "--timeout", help="how long to wait for the service's render [s]")] = 3600.0,
    url: UrlOption = None,
):
    """Render a movie of a run's snapshots (one frame per snapshot).

    The disks coloured by size or a chosen field, force chains optional, σv, e and the
    particle count in the corner. MP4 needs ffmpeg; GIF needs only pillow. For a job of
    the service, the service renders it (in the background, once per result) and this
    waits for it.
    """
    from engine.viz import movie as mv
    from engine.io import snapshots

    if out.suffix not in mv.FORMATS:
        err(f"error: --out must end in .mp4 or .gif, not {out.name!r}")
        raise typer.Exit(EXIT_BAD_INPUT)
    if color_by not in mv.COLOR_BY:
        err(f"error: --color-by must be one of {', '.join(mv.COLOR_BY)}, not {color_by!r}")
        raise typer.Exit(EXIT_BAD_INPUT)
    group = _group(stage, sigma)
    path = _local(job_or_file)
    if path is None:
        _remote_movie(job_or_file, out, stage, sigma, color_by, force_chains, timeout, url)
        return
    have = snapshots.groups(path)
    if group not in have:
        err(f"error: {path} has no snapshots {group!r} (it has: "
            f"{', '.join(have) or 'none: run with [output] snapshot_every_checks'})")
        raise typer.Exit(EXIT_NOT_FOUND)
    try:
        with Bar(f"movie {group}") as bar:
            n = mv.render(path, out, group, color_by, force_chains, fps, progress=bar)
    except RuntimeError as exc:   # no ffmpeg
        err(f"error: {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
    err(f"{n} frames")
    typer.echo(str(out))


def _remote(job_id, timeout, url, what, fetch):
    """fetch(client, on_wait) of a job's export or movie, saying once that the service
    is at it; EXIT_TIMEOUT if it still is after `timeout` s."""
    from ..client import StillRendering

    told = []

    def on_wait(answer):
        if not told:
            told.append(1)
            err(f"the service is writing the {what} of job {job_id} …"
                if answer.get("state") != "queued" else
                f"the {what} of job {job_id} waits for a free renderer of the service …")

    with connect(url) as c:
        try:
            return fetch(c, on_wait)
        except StillRendering:
            err(f"error: the {what} was still being written after {timeout:.0f} s")
            raise typer.Exit(EXIT_TIMEOUT)


def _remote_movie(job_id, out, stage, sigma, color_by, force_chains, timeout, url):
    from .common import write_atomic

    content = _remote(job_id, timeout, url, "movie", lambda c, wait: c.movie(
        job_id, out.suffix.lstrip("."), stage, sigma, color_by, force_chains,
        timeout=timeout, on_wait=wait))
    write_atomic(out, content)
    err(f"{len(content)} bytes")
    typer.echo(str(out))
