"""Server commands: `serve`, `worker`, `up` (the processes are in service/server.py)."""

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from .common import load_settings

app = typer.Typer()


@app.command()
def serve(
    host: Annotated[str | None, typer.Option(help="address to bind (default: WETDEM_HOST "
                                                  "or 127.0.0.1)")] = None,
    port: Annotated[int | None, typer.Option(help="port (default: WETDEM_PORT or 8000)")]
    = None,
):
    """Run the API service (no workers; start them with `wetdem worker`)."""
    from ..server import serve as serve_

    settings = load_settings()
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
    from ..server import up as up_

    settings = load_settings(**({"data_dir": data_dir} if data_dir is not None else {}))
    up_(settings, host or settings.host, port or settings.port, workers)
