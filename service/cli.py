"""The `wetdem` command line.

Local: `pack`, `run`, `plot FILE`. Server side: `serve`, `worker`, `up`. Client side
(httpx against --url, default WETDEM_URL or http://127.0.0.1:8000): `submit`, `ls`,
`show`, `wait`, `results`, `plot ID`, `download`, `cancel`, `retry`.

Progress and logs go to stderr, results to stdout (a table on a terminal, tab-separated
lines when piped, JSON with --json); the exit status (HTTPie's ExitStatus, gh's
`run watch`):
  0 ok, 1 the job/sweep failed or was cancelled (or the service refused: 409),
  2 bad input (a bad file or option, or the service answered 422), 3 cannot reach the
  service, 4 not found, 5 the service failed (5xx or an unexpected answer),
  124 `wait --timeout` ran out, 130 interrupted.
"""

import json
import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Literal

import typer

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_UNREACHABLE, EXIT_NOT_FOUND, EXIT_SERVICE = 3, 4, 5
EXIT_TIMEOUT, EXIT_INTERRUPTED = 124, 130

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="wetdem: 2D DEM of wetting-induced collapse in an oedometer.",
                  epilog="Exit status: 0 ok, 1 job/sweep failed or cancelled (or refused), "
                         "2 bad input, 3 cannot reach the service, 4 not found, "
                         "5 service error, 124 wait timed out.")

UrlOption = Annotated[str | None, typer.Option(
    "--url", help="the wetdem service (default: WETDEM_URL or http://127.0.0.1:8000)",
    show_default=False)]
JsonOption = Annotated[bool, typer.Option("--json", help="print the service's JSON")]


def _floats(text, name):
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise typer.BadParameter(f"{name} must be comma-separated numbers, got {text!r}")


@app.command()
def pack(
    out: Annotated[Path, typer.Option("-o", "--out", help="write the specimen CSV here")],
    radii_mm: Annotated[str, typer.Option(help="disk radii [mm], comma-separated")] = "4,3,2",
    fractions: Annotated[str, typer.Option(help="number fractions, comma-separated")] = "1,1,1",
    count: Annotated[int, typer.Option(help="number of disks")] = 400,
    width_mm: Annotated[float, typer.Option(help="box width [mm]")] = 150.0,
    seed: Annotated[int, typer.Option(help="random seed")] = 1,
    friction: Annotated[float, typer.Option(help="inter-particle friction μ")] = 1.482,
    sigma_v_mpa: Annotated[float, typer.Option(help="vertical stress to compact to [MPa]")] = 0.4,
    kn_n_per_m: Annotated[float, typer.Option(help="normal contact stiffness [N/m]")] = 3e8,
    kt_n_per_m: Annotated[float, typer.Option(help="tangential contact stiffness [N/m]")] = 1e8,
    density_kg_m3: Annotated[float, typer.Option(help="density (mass-scaled) [kg/m³]")] = 2.7e6,
    damping_per_s: Annotated[float, typer.Option(help="global damping α [1/s]")] = 5.0,
    tolerance: Annotated[float, typer.Option(help="equilibrium tolerance (physics.md §3a)")] = 1e-3,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
):
    """Generate a seeded dense specimen, compacted by the servo platen to σv, as CSV."""
    import engine
    from engine.analysis import coordination, void_ratio, wall_stresses

    try:
        mat = engine.Material(kn=kn_n_per_m, kt=kt_n_per_m, friction=friction,
                              density=density_kg_m3, damping=damping_per_s)
        radii = [r * 1e-3 for r in _floats(radii_mm, "radii-mm")]
        fr = _floats(fractions, "fractions")
        t0 = time.perf_counter()
        typer.echo(f"packing {count} disks in a {width_mm:g} mm wide box, compacting to "
                   f"{sigma_v_mpa:g} MPa ...", err=True)
        scene = engine.dense_packing(radii, fr, count, width_mm * 1e-3, mat, seed=seed,
                                     sigma_v=sigma_v_mpa * 1e6, tolerance=tolerance)
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    seconds = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    engine.save_csv(scene, out)
    sv, sh, k0 = wall_stresses(engine.wall_forces(scene, mat), scene.width, scene.height)
    c = engine.contacts(scene, mat)
    w = engine.wall_contacts(scene, mat)
    result = {
        "out": str(out), "n_particles": scene.n, "width_mm": scene.width * 1e3,
        "height_mm": scene.height * 1e3, "e": void_ratio(scene.r, scene.width, scene.height),
        "sigma_v_mpa": sv / 1e6, "sigma_h_mpa": sh / 1e6, "k0": k0,
        "coordination": coordination(c["i"], c["j"], scene.n, w["p"]),
        "steps": scene.steps, "simulated_s": scene.t, "wall_s": seconds,
    }
    if as_json:
        typer.echo(json.dumps(result, indent=2))
    else:
        for k, v in result.items():
            typer.echo(f"{k:>14}  {v:.6g}" if isinstance(v, float) else f"{k:>14}  {v}")


def _progress_printer():
    """A progress callback that writes one line per update to stderr."""
    t0 = time.perf_counter()

    def progress(fraction, phase, message):
        typer.echo(f"[{time.perf_counter() - t0:7.1f} s {100 * fraction:5.1f} %] {phase}: "
                   f"{message}", err=True)

    return progress


def _print_summary(summary):
    typer.echo(f"spec {summary['spec_hash'][:12]}  steps {summary['timing']['steps']}  "
               f"wall {summary['timing']['wall_seconds']:.1f} s")
    header = (f"{'sigma_v':>8} {'kind':>11} {'e_before':>9} {'e_after':>9} {'delta_e':>9} "
              f"{'K0_before':>9} {'K0_after':>9} {'n_before':>8} {'n_after':>8} "
              f"{'B':>6} {'K0_eq10':>8}")
    typer.echo(header)
    for w in summary["wetting"]:
        b = w["fractal_after"]["B"]
        k10 = w["k0_eq10_after"]
        typer.echo(f"{w['sigma_v_mpa']:>8.3f} {w['kind']:>11} {w['e_before']:>9.4f} "
                   f"{w['e_after']:>9.4f} {w['delta_e']:>9.4f} {w['k0_before']:>9.3f} "
                   f"{w['k0_after']:>9.3f} {w['n_particles_before']:>8} "
                   f"{w['n_particles_after']:>8} "
                   f"{'-' if b is None else format(b, '.3f'):>6} "
                   f"{'-' if k10 is None else format(k10, '.3f'):>8}")
    for warning in summary["warnings"]:
        typer.echo(f"warning: {warning}", err=True)


@app.command()
def run(
    spec: Annotated[Path, typer.Argument(help="experiment spec, TOML or JSON")],
    out: Annotated[Path, typer.Option("-o", "--out", help="HDF5 results file")],
    checkpoint: Annotated[Path | None, typer.Option(
        help="checkpoint file: resume from it if present (default: OUT.ckpt)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as JSON")] = False,
):
    """Run one experiment locally: compression, wetting, analysis; write OUT (HDF5)."""
    import engine
    from engine.spec import SpecError, load_spec

    try:
        experiment = load_spec(spec)
    except SpecError as exc:
        typer.echo(f"error: bad spec {spec}:", err=True)
        for path, msg in exc.errors:
            typer.echo(f"  {path or '(spec)'}: {msg}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    out.parent.mkdir(parents=True, exist_ok=True)
    ckpt = checkpoint if checkpoint is not None else out.with_name(out.name + ".ckpt")
    try:
        summary = engine.run(experiment, out, progress=_progress_printer(), checkpoint=ckpt)
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        typer.echo(f"interrupted; resume with the same command (checkpoint {ckpt})", err=True)
        raise typer.Exit(EXIT_FAILED)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    else:
        _print_summary(summary)


def _plot_local(results_file: Path, out: Path):
    from engine import plots, results

    if not results_file.is_file():
        typer.echo(f"error: no such results file: {results_file}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    try:
        res = results.load(results_file)
    except (OSError, KeyError) as exc:
        typer.echo(f"error: {results_file} is not a wetdem results file ({exc})", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    for path in plots.write_all(res, out):
        typer.echo(str(path))


@app.command()
def plot(
    id_or_file: Annotated[str, typer.Argument(
        metavar="ID_OR_FILE", help="a job or sweep ID of the service, or a local HDF5 "
                                   "results file of `wetdem run`")],
    out: Annotated[Path, typer.Option("--out", help="directory for the PNG files")],
    url: UrlOption = None,
):
    """Draw the paper's kinds of figures into a directory (PNG files).

    ID_OR_FILE is a local HDF5 results file of `wetdem run`, or a job ID (the service's
    plots of it), or a sweep ID (the plots of each succeeded job, in OUT/<job_id>/).
    """
    if Path(id_or_file).exists() or not _looks_like_id(id_or_file):
        _plot_local(Path(id_or_file), out)
        return
    with _service(url) as c:
        if _kind(id_or_file) == "job":
            _fetch_plots(c, id_or_file, out)
            return
        c.sweep(id_or_file)  # 404 for an unknown sweep
        jobs = c.jobs(sweep=id_or_file, limit=100_000)
        done = [j for j in jobs if j["state"] == "succeeded"]
        for j in sorted(jobs, key=lambda j: j["id"]):
            if j["state"] != "succeeded":
                _err(f"skipping job {j['id']}: {j['state']}")
        for j in done:
            _fetch_plots(c, j["id"], out / j["id"])
        if not done:
            _err(f"error: sweep {id_or_file} has no succeeded jobs")
            raise typer.Exit(EXIT_FAILED)


@app.command()
def version():
    """Print the wetdem version."""
    import engine

    typer.echo(engine.__version__)


# ====================================================================== server side


@app.command()
def serve(
    host: Annotated[str | None, typer.Option(help="address to bind (default: WETDEM_HOST "
                                                  "or 127.0.0.1)")] = None,
    port: Annotated[int | None, typer.Option(help="port (default: WETDEM_PORT or 8000)")]
    = None,
):
    """Run the API service (no workers; start them with `wetdem worker`)."""
    from .server import serve as serve_

    settings = _settings()
    serve_(settings, host or settings.host, port or settings.port)


@app.command()
def worker(
    concurrency: Annotated[int, typer.Option(min=1, help="jobs run at once, each in its own "
                                                         "process")] = os.cpu_count() or 1,
    burst: Annotated[bool, typer.Option("--burst", help="drain the queue, then exit")]
    = False,
):
    """Run a worker that claims jobs from the service's queue (same WETDEM_* settings)."""
    cmd = [sys.executable, "-m", "worker", "--concurrency", str(concurrency)]
    if burst:
        cmd.append("--burst")
    sys.stdout.flush()
    sys.stderr.flush()
    if os.name == "posix":
        os.execv(sys.executable, cmd)  # signals reach the worker; its status is ours
    import subprocess

    raise typer.Exit(subprocess.call(cmd))


@app.command()
def up(
    host: Annotated[str | None, typer.Option(help="address to bind (default: WETDEM_HOST "
                                                  "or 127.0.0.1)")] = None,
    port: Annotated[int | None, typer.Option(help="port (default: WETDEM_PORT or 8000)")]
    = None,
    workers: Annotated[int, typer.Option(min=1, help="worker slots (jobs at once)")]
    = os.cpu_count() or 1,
    data_dir: Annotated[Path | None, typer.Option(
        help="database, results and checkpoints (default: WETDEM_DATA_DIR or "
             "./wetdem-data)")] = None,
):
    """Run the service and its workers in one command.

    On the embedded defaults (SQLite in the data directory). Ctrl-C stops both; running
    jobs are released.
    """
    from .server import up as up_

    settings = _settings(**({"data_dir": data_dir} if data_dir is not None else {}))
    up_(settings, host or settings.host, port or settings.port, workers)


# ====================================================================== client side

RESULT_KINDS = ("summary", "void-ratio", "stress-path", "gsd", "fractal", "fabric", "k0")
ResultKind = Literal[RESULT_KINDS]
HEADLINE = ("delta_e", "e_after", "k0_after", "fractal_B")  # sweep table columns


def _err(text):
    typer.echo(text, err=True)


def _settings(**kw):
    from pydantic import ValidationError

    from .settings import Settings

    try:
        return Settings(**kw)
    except ValidationError as exc:
        _err("error: bad WETDEM_* settings:")
        for e in exc.errors():
            _err(f"  {'.'.join(map(str, e['loc']))}: {e['msg']}")
        raise typer.Exit(EXIT_BAD_INPUT)


@contextmanager
def _service(url):
    """A Client for --url; the service's errors become a message and an exit status."""
    from .client import APIError, BadURL, Client, Unreachable

    url = url or _settings().url
    try:
        with Client(url) as c:
            yield c
    except BadURL as exc:
        _err(f"error: {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
    except Unreachable as exc:
        _err(f"error: cannot reach the wetdem service at {url}: {exc}\n"
             f"  start one with `wetdem up`, or point --url or WETDEM_URL at it")
        raise typer.Exit(EXIT_UNREACHABLE)
    except APIError as exc:
        raise typer.Exit(_report(exc))


def _report(exc):
    """Print an APIError; return its exit status."""
    status = exc.status
    if status == 422:
        _err("error: the service rejected the request:")
        for loc, msg in exc.errors:
            _err(f"  {loc}: {msg}" if loc else f"  {msg}")
        return EXIT_BAD_INPUT
    detail = "; ".join(m for _, m in exc.errors)
    _err(f"error: {detail}" if status < 400 or status in (404, 409, 410) else
         f"error: the service answered {status}: {detail}")
    if status in (404, 410):
        return EXIT_NOT_FOUND
    if status == 409:
        return EXIT_FAILED
    if status in (400, 401, 403, 413):
        return EXIT_BAD_INPUT
    return EXIT_SERVICE


def _looks_like_id(text):
    return text[:1] in ("j", "s") and text.isalnum()


def _kind(id_):
    """'job' or 'sweep' from the ID's first letter; anything else is not found."""
    from .client import kind_of

    kind = kind_of(id_) if id_.isalnum() else None
    if kind is None:
        _err(f"error: no job or sweep {id_!r} (job IDs start with j, sweep IDs with s)")
        raise typer.Exit(EXIT_NOT_FOUND)
    return kind


def _print_json(obj):
    typer.echo(json.dumps(obj, indent=2))


def _cell(v):
    if v is None or v == "":
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return ";".join(_cell(x) for x in v)
    if isinstance(v, dict):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def _table(columns, rows, title=None):
    """A table on a terminal; tab-separated lines (header first) when piped."""
    cells = [[_cell(v) for v in r] for r in rows]
    if not sys.stdout.isatty():
        typer.echo("\t".join(columns))
        for r in cells:
            typer.echo("\t".join(c.replace("\t", " ").replace("\n", " ") for c in r))
        return
    from rich import box
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    t = Table(title=title, box=box.SIMPLE_HEAD, title_justify="left")
    for i, col in enumerate(columns):
        numeric = all(isinstance(r[i], (int, float)) and not isinstance(r[i], bool)
                      for r in rows if r[i] is not None) and rows
        t.add_column(col, justify="right" if numeric else "left",
                     no_wrap=col not in WRAPPING, overflow="fold")
    for r in cells:
        t.add_row(*(Text(c) for c in r))  # Text: no markup in the service's strings
    Console().print(t)


WRAPPING = ("detail", "message", "params", "phase", "name")  # columns that may wrap


def _fields(pairs, title=None):
    """Key-value lines of the fields that have a value: aligned on a terminal,
    tab-separated when piped."""
    pairs = [(k, _cell(v)) for k, v in pairs if v is not None and v != ""]
    if not sys.stdout.isatty():
        for k, v in pairs:
            typer.echo(f"{k}\t{v}")
        return
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    console = Console()
    if title:
        console.print(Text(title, style="bold"))
    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="dim", no_wrap=True)
    grid.add_column(overflow="fold")
    for k, v in pairs:
        grid.add_row(k, Text(v))
    console.print(grid)


def _when(iso):
    """ISO time as local time on a terminal, as is when piped."""
    if not iso or not sys.stdout.isatty():
        return iso
    import datetime as dt

    return dt.datetime.fromisoformat(iso).astimezone().strftime("%Y-%m-%d %H:%M:%S")


def _pct(fraction):
    return f"{100 * (fraction or 0):.0f}%"


def _load_file(path: Path):
    import tomllib

    if not path.is_file():
        _err(f"error: no such file: {path}")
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
        kind = "JSON" if suffix == ".json" else "TOML" if suffix == ".toml" else "JSON or TOML"
        _err(f"error: {path} is not valid {kind}: {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
    if not isinstance(data, dict):
        _err(f"error: {path} must hold a table (an object) at its top level")
        raise typer.Exit(EXIT_BAD_INPUT)
    return data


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
    data = _load_file(file)
    with _service(url) as c:
        if "base" in data:
            body = dict(data)
            body.setdefault("name", file.stem)
            if priority is not None:
                body["priority"] = priority
            if force:
                body["force"] = True
            sweep = c.submit_sweep(body)
            if as_json:
                _print_json(sweep)
                return
            _err(f"submitted sweep {sweep['id']} ({sweep['name']}): {sweep['n_jobs']} "
                 f"jobs, varying {', '.join(sweep['varied']) or 'nothing'}; "
                 f"follow it with `wetdem wait {sweep['id']}`")
            typer.echo(sweep["id"])
            return
        job = c.submit_job(data, priority or 0, force)
        if as_json:
            _print_json(job)
            return
        if job.get("reused_from"):
            _err(f"job {job['id']} reuses the results of job {job['reused_from']} "
                 f"(the same spec; --force runs it again)")
        else:
            _err(f"submitted job {job['id']} ({job['state']}); follow it with "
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
        from .models import JobState

        if state not in {s.value for s in JobState}:
            _err(f"error: --state must be one of {', '.join(s.value for s in JobState)}, "
                 f"not {state!r}")
            raise typer.Exit(EXIT_BAD_INPUT)
    if sweeps and sweep:
        _err("error: give --sweeps (list sweeps) or --sweep ID (its jobs), not both")
        raise typer.Exit(EXIT_BAD_INPUT)
    with _service(url) as c:
        if sweeps:
            rows = c.sweeps(limit=limit)
            if state:
                rows = [s for s in rows if s["state"] == state]
            if as_json:
                _print_json(rows)
                return
            _table(["id", "name", "state", "progress", "jobs", "succeeded", "failed",
                    "cancelled", "created"],
                   [(s["id"], s["name"], s["state"], _pct(s["progress"]), s["n_jobs"],
                     s["counts"].get("succeeded", 0), s["counts"].get("failed", 0),
                     s["counts"].get("cancelled", 0), _when(s["created_at"]))
                    for s in rows])
            return
        if sweep:
            c.sweep(sweep)  # the job list of an unknown sweep is empty, not a 404
        rows = c.jobs(state=state, sweep=sweep, limit=limit)
        if as_json:
            _print_json(rows)
            return
        _table(["id", "state", "progress", "phase", "attempts", "sweep", "created"],
               [(j["id"], j["state"], _pct(j["progress"]), j["phase"],
                 f"{j['attempts']}/{j['max_attempts']}", j["sweep_id"],
                 _when(j["created_at"])) for j in rows])


def _show_job(job, n_events=10):
    eta = job.get("eta_seconds")
    _fields([
        ("id", job["id"]), ("state", job["state"]), ("progress", _pct(job["progress"])),
        ("phase", job["phase"]), ("message", job["message"]),
        ("eta", None if eta is None else f"{eta:.0f} s"),
        ("attempts", f"{job['attempts']}/{job['max_attempts']}"),
        ("priority", job["priority"]), ("sweep", job["sweep_id"]),
        ("params", job["params"] or None), ("spec_hash", job["spec_hash"]),
        ("engine_version", job["engine_version"]), ("reused_from", job["reused_from"]),
        ("result_checksum", job["result_checksum"]), ("worker", job["lease_owner"]),
        ("created", _when(job["created_at"])), ("started", _when(job["started_at"])),
        ("finished", _when(job["finished_at"])), ("heartbeat", _when(job["heartbeat_at"])),
    ], title=f"job {job['id']}")
    events = job.get("events") or []
    if events:
        recent = events[-n_events:]
        title = "events" if len(recent) == len(events) else \
            f"events (last {len(recent)} of {len(events)})"
        if sys.stdout.isatty():
            typer.echo()
        _table(["at", "actor", "event", "detail"],
               [(_when(e["at"]), e["actor"], e["event"], e.get("detail")) for e in recent],
               title=title)
    if job.get("error"):
        typer.echo("\nerror:")
        typer.echo(job["error"].rstrip())


def _show_sweep(sweep, jobs):
    counts = sweep["counts"]
    _fields([
        ("id", sweep["id"]), ("name", sweep["name"]), ("state", sweep["state"]),
        ("progress", _pct(sweep["progress"])), ("jobs", sweep["n_jobs"]),
        ("counts", ", ".join(f"{n} {s}" for s, n in counts.items() if n) or None),
        ("varied", ", ".join(sweep["varied"]) or None), ("cancelled", sweep["cancelled"]),
        ("created", _when(sweep["created_at"])),
    ], title=f"sweep {sweep['id']}")
    if jobs:
        if sys.stdout.isatty():
            typer.echo()
        varied = sweep["varied"]
        _table(["id", "state", "progress", *varied, "attempts"],
               [(j["id"], j["state"], _pct(j["progress"]),
                 *(j["params"].get(p) for p in varied), f"{j['attempts']}/{j['max_attempts']}")
                for j in jobs], title="jobs")


@app.command()
def show(
    id_: Annotated[str, typer.Argument(metavar="ID", help="a job (j…) or sweep (s…) ID")],
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """Show a job (its state, parameters and recent events) or a sweep and its jobs."""
    kind = _kind(id_)
    with _service(url) as c:
        if kind == "job":
            job = c.job(id_)
            if as_json:
                _print_json(job)
            else:
                _show_job(job)
            return
        sweep = c.sweep(id_)
        if as_json:
            _print_json(sweep)
            return
        jobs = c.jobs(sweep=id_, limit=100_000)
        _show_sweep(sweep, sorted(jobs, key=lambda j: (j["created_at"] or "", j["id"])))


def _sweep_done(s):
    return s["counts"].get("queued", 0) + s["counts"].get("running", 0) == 0


def _sweep_ok(s):
    return not s["counts"].get("failed", 0) and not s["counts"].get("cancelled", 0)


def _describe(kind, obj):
    if kind == "sweep":
        n = obj["counts"]
        done = n.get("succeeded", 0) + n.get("failed", 0) + n.get("cancelled", 0)
        text = f"sweep {obj['id']} {obj['state']}: {done}/{obj['n_jobs']} done"
        extra = [f"{n[s]} {s}" for s in ("running", "failed", "cancelled") if n.get(s)]
        return text + (f" ({', '.join(extra)})" if extra else "")
    text = f"job {obj['id']} {obj['state']}"
    if obj["state"] == "running" and obj.get("phase"):
        text += f" · {obj['phase']}"
    return text


def _phase_key(kind, obj):
    """What must change for a new log line (when stderr is not a terminal)."""
    if kind == "sweep":
        return tuple(sorted(obj["counts"].items()))
    return obj["state"], obj.get("phase")


class _Watch:
    """A live progress bar on a terminal stderr (rich), else a line per change."""

    def __init__(self):
        self.live = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.last = None

    def __enter__(self):
        if self.live:
            from rich.console import Console
            from rich.progress import (BarColumn, Progress, SpinnerColumn, TaskProgressColumn,
                                       TextColumn, TimeElapsedColumn)

            self.bar = Progress(SpinnerColumn(),
                                TextColumn("{task.description}", markup=False),
                                BarColumn(), TaskProgressColumn(), TimeElapsedColumn(),
                                TextColumn("{task.fields[eta]}"),
                                console=Console(stderr=True))
            self.bar.start()
            self.task = self.bar.add_task("", total=1.0, eta="")
        return self

    def update(self, key, text, fraction, eta=None):
        if self.live:
            self.bar.update(self.task, description=text, completed=fraction,
                            eta="" if eta is None else f"eta {eta:.0f} s")
            return
        key = (key, int(10 * fraction))  # a line per change, and per 10 %
        if key != self.last:
            self.last = key
            _err(f"[{time.monotonic() - self.t0:7.1f} s {100 * fraction:5.1f} %] {text}")

    def __exit__(self, *exc):
        if self.live:
            self.bar.stop()


@app.command()
def wait(
    id_: Annotated[str, typer.Argument(metavar="ID", help="a job (j…) or sweep (s…) ID")],
    timeout: Annotated[float | None, typer.Option(help="give up after this many seconds "
                                                       "(exit 124)")] = None,
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """Follow a job or sweep with a live progress bar until it ends.

    Like `gh run watch`: the exit status is the outcome, 0 succeeded, 1 failed or
    cancelled (a sweep: any of its jobs), 124 --timeout ran out.
    """
    from .client import Unreachable
    from .models import FINISHED

    kind = _kind(id_)
    deadline = None if timeout is None else time.monotonic() + timeout
    with _service(url) as c:
        get = c.sweep if kind == "sweep" else c.job
        obj = get(id_)
        lost_since = None
        try:
            with _Watch() as watch:
                while True:
                    watch.update(_phase_key(kind, obj), _describe(kind, obj),
                                 obj["progress"], obj.get("eta_seconds"))
                    if _sweep_done(obj) if kind == "sweep" else obj["state"] in FINISHED:
                        break
                    if deadline is not None and time.monotonic() >= deadline:
                        _err(f"timed out after {timeout:g} s: {_describe(kind, obj)}")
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
            _err(f"interrupted; {kind} {id_} goes on (`wetdem cancel {id_}` stops it)")
            raise typer.Exit(EXIT_INTERRUPTED)
    ok = _sweep_ok(obj) if kind == "sweep" else obj["state"] == "succeeded"
    if as_json:
        _print_json(obj)
    else:
        typer.echo(f"{id_} {obj['state']}")
    if not ok:
        if kind == "job" and obj.get("error"):
            _err(f"error: {obj['error'].strip().splitlines()[0]}  "
                 f"(`wetdem show {id_}` for more)")
        elif kind == "sweep":
            _err(f"{_describe(kind, obj)}; `wetdem ls --sweep {id_} --state failed` "
                 f"lists the failed jobs")
    raise typer.Exit(EXIT_OK if ok else EXIT_FAILED)


def _sweep_table(summary):
    rows = summary["rows"]
    cols = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    plain = [k for k in cols if "@" not in k]
    aggregated = any(k.endswith(":mean") for k in cols)
    if aggregated:
        means = [k for k in cols if k.endswith(":mean") and k.split("@")[0] in HEADLINE]
        heads = [k.removesuffix(":mean") for k in means]

        def cell(r, k):
            mean, lo, hi = r.get(k + ":mean"), r.get(k + ":ci95_low"), r.get(k + ":ci95_high")
            if mean is None:
                return None
            return f"{mean:.4g}" if lo is None else f"{mean:.4g} ± {(hi - lo) / 2:.2g}"

        _table(plain + heads, [[r.get(k) for k in plain] + [cell(r, k) for k in heads]
                               for r in rows],
               title=f"sweep {summary['sweep_id']}: mean ± 95 % CI")
        return
    heads = [k for k in cols if "@" in k and k.split("@")[0] in HEADLINE]
    _table(plain + heads, [[r.get(k) for k in plain + heads] for r in rows],
           title=f"sweep {summary['sweep_id']}")


@app.command()
def results(
    id_: Annotated[str, typer.Argument(metavar="ID", help="a job (j…) or sweep (s…) ID")],
    what: Annotated[ResultKind, typer.Option(
        "--what", help="what of a job's results")] = "summary",
    as_json: JsonOption = False,
    as_csv: Annotated[bool, typer.Option("--csv", help="a sweep's table as CSV")] = False,
    aggregate: Annotated[str | None, typer.Option(
        help="a sweep: fold rows over this varied path (e.g. specimen.seed): mean, std, "
             "n, 95 % CI")] = None,
    url: UrlOption = None,
):
    """Print a job's results, or a sweep's summary table.

    A job: a table of the per-wetting-stress results, or --what KIND as JSON. A sweep:
    one row per job (the varied parameters and key results), --csv for all columns.
    """
    kind = _kind(id_)
    if as_json and as_csv:
        _err("error: give --json or --csv, not both")
        raise typer.Exit(EXIT_BAD_INPUT)
    if kind == "job" and (as_csv or aggregate):
        _err(f"error: --csv and --aggregate are for sweeps; {id_} is a job")
        raise typer.Exit(EXIT_BAD_INPUT)
    if kind == "sweep" and what != "summary":
        _err(f"error: --what is for jobs; {id_} is a sweep (its summary has every job's "
             f"key results; --json for all of them)")
        raise typer.Exit(EXIT_BAD_INPUT)
    with _service(url) as c:
        if kind == "sweep":
            if as_csv:
                typer.echo(c.sweep_summary(id_, "csv", aggregate), nl=False)
                return
            summary = c.sweep_summary(id_, "json", aggregate)
            if as_json:
                _print_json(summary)
            else:
                _sweep_table(summary)
            return
        data = c.results(id_, what)
    if as_json:
        _print_json(data)
    elif what == "summary":
        _print_summary(data)
    elif sys.stdout.isatty():
        from rich.console import Console

        Console().print_json(data=data)
    else:
        _print_json(data)


def _write_atomic(path: Path, data: bytes):
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _fetch_plots(c, job_id, out: Path):
    for name in c.plot_names(job_id):
        if not name or Path(name).name != name or name.startswith("."):
            _err(f"skipping a plot with an unusable name: {name!r}")
            continue
        path = out / f"{name}.png"
        _write_atomic(path, c.plot(job_id, name))
        typer.echo(str(path))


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
    if _kind(id_) != "job":
        _err(f"error: download takes a job ID; {id_} is a sweep (`wetdem ls --sweep {id_}` "
             f"lists its jobs)")
        raise typer.Exit(EXIT_BAD_INPUT)
    out = out or Path(f"{id_}.h5")
    with _service(url) as c:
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
    _err(f"{size} bytes, sha256 {sha}")
    typer.echo(str(path))


@app.command()
def cancel(
    id_: Annotated[str, typer.Argument(metavar="ID", help="a job (j…) or sweep (s…) ID")],
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """Cancel a queued or running job, or every queued or running job of a sweep."""
    kind = _kind(id_)
    with _service(url) as c:
        if kind == "sweep":
            if _sweep_done(c.sweep(id_)):  # the service would answer 200 all the same
                _err(f"error: sweep {id_} has no queued or running jobs to cancel")
                raise typer.Exit(EXIT_FAILED)
            obj = c.cancel_sweep(id_)
        else:
            obj = c.cancel_job(id_)
    if as_json:
        _print_json(obj)
    else:
        typer.echo(_describe(kind, obj))


@app.command()
def retry(
    id_: Annotated[str, typer.Argument(metavar="ID", help="a job (j…) or sweep (s…) ID")],
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """Queue a failed or cancelled job again (a sweep: each failed or cancelled job)."""
    kind = _kind(id_)
    with _service(url) as c:
        if kind == "job":
            job = c.retry_job(id_)
            if as_json:
                _print_json(job)
            else:
                typer.echo(_describe(kind, job))
            return
        c.sweep(id_)  # 404 for an unknown sweep
        todo = [j for j in c.jobs(sweep=id_, limit=100_000)
                if j["state"] in ("failed", "cancelled")]
        if not todo:
            _err(f"error: sweep {id_} has no failed or cancelled jobs")
            raise typer.Exit(EXIT_FAILED)
        retried = [c.retry_job(j["id"]) for j in todo]
    if as_json:
        _print_json(retried)
    else:
        for j in retried:
            typer.echo(_describe("job", j))


schedule_app = typer.Typer(no_args_is_help=True, help="Cron schedules that submit a sweep.")
app.add_typer(schedule_app, name="schedule")


@schedule_app.command("add")
def schedule_add(
    file: Annotated[Path, typer.Argument(help="a sweep file (TOML or JSON, with `base`)")],
    cron: Annotated[str, typer.Option(help="cron expression, e.g. '0 3 * * *' (five "
                                           "fields, or six with seconds last)")],
    timezone: Annotated[str, typer.Option(help="IANA time zone of the cron times")] = "UTC",
    name: Annotated[str | None, typer.Option(help="default: the file's name")] = None,
    paused: Annotated[bool, typer.Option("--paused", help="create it disabled")] = False,
    url: UrlOption = None,
    as_json: JsonOption = False,
):
    """Submit FILE's sweep on a cron schedule; print the schedule's ID (c…)."""
    data = _load_file(file)
    if "base" not in data:
        _err(f"error: {file} is not a sweep (it has no `base`)")
        raise typer.Exit(EXIT_BAD_INPUT)
    sweep = dict(data)
    sweep.setdefault("name", file.stem)
    body = {"name": name or sweep["name"], "cron": cron, "timezone": timezone,
            "sweep": sweep, "enabled": not paused}
    with _service(url) as c:
        sched = c.add_schedule(body)
    if as_json:
        _print_json(sched)
        return
    _err(f"schedule {sched['id']} ({sched['name']}): '{sched['cron']}' {sched['timezone']}, "
         f"next at {sched['next_fire_at']}{' (paused)' if paused else ''}")
    typer.echo(sched["id"])


@schedule_app.command("ls")
def schedule_ls(url: UrlOption = None, as_json: JsonOption = False):
    """List the schedules."""
    with _service(url) as c:
        rows = c.schedules()
    if as_json:
        _print_json(rows)
        return
    _table(["id", "name", "cron", "timezone", "enabled", "next", "last", "fired"],
           [[r["id"], r["name"], r["cron"], r["timezone"], "yes" if r["enabled"] else "no",
             _when(r["next_fire_at"]), _when(r["last_fire_at"]), len(r["firings"])]
            for r in rows], title="schedules")


def _set_enabled(schedule_id, enabled, url, as_json):
    with _service(url) as c:
        sched = c.edit_schedule(schedule_id, {"enabled": enabled})
    if as_json:
        _print_json(sched)
    else:
        typer.echo(f"{sched['id']} {'resumed' if enabled else 'paused'}")


@schedule_app.command("pause")
def schedule_pause(schedule_id: str, url: UrlOption = None, as_json: JsonOption = False):
    """Stop a schedule from firing (it keeps its definition)."""
    _set_enabled(schedule_id, False, url, as_json)


@schedule_app.command("resume")
def schedule_resume(schedule_id: str, url: UrlOption = None, as_json: JsonOption = False):
    """Let a paused schedule fire again, from its next tick."""
    _set_enabled(schedule_id, True, url, as_json)


@schedule_app.command("rm")
def schedule_rm(schedule_id: str, url: UrlOption = None):
    """Delete a schedule (the sweeps it submitted stay)."""
    with _service(url) as c:
        c.remove_schedule(schedule_id)
    typer.echo(f"{schedule_id} removed")


def main():
    app()


if __name__ == "__main__":
    sys.exit(main())
