"""Server commands: `serve`, `worker`, `up` (the processes are in service/server.py)."""

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from .common import EXIT_BAD_INPUT, err, load_settings
from .extras import require

app = typer.Typer()


def check_port(host, port):
    """Exit 2 with a hint if (host, port) cannot be bound, before anything is started:
    bound as uvicorn binds it (SO_REUSEADDR), then released."""
    import errno
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        err(f"error: cannot bind {host!r}: {exc.strerror} (give --host an address of "
            f"this machine, e.g. 127.0.0.1)")
        raise typer.Exit(EXIT_BAD_INPUT)
    family, kind, proto, _, address = infos[0]
    try:
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(address)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            err(f"error: port {port} on {host} is already in use (another `wetdem up` or "
                f"`wetdem serve`?); try --port {port + 1 if port < 65535 else 8000}, or "
                f"stop what listens there")
        elif exc.errno == errno.EACCES:
            err(f"error: no permission to listen on port {port} (ports below 1024 need "
                f"privileges); try --port 8000")
        else:
            err(f"error: cannot listen on {host}:{port}: {exc.strerror or exc}")
        raise typer.Exit(EXIT_BAD_INPUT)


DataDirOption = Annotated[Path | None, typer.Option(
    help="database, results and checkpoints (default: WETDEM_DATA_DIR or ./wetdem-data)")]


@app.command()
def serve(
    host: Annotated[str | None, typer.Option(help="address to bind (default: WETDEM_HOST "
                                                  "or 127.0.0.1)")] = None,
    port: Annotated[int | None, typer.Option(help="port (default: WETDEM_PORT or 8000)")]
    = None,
    data_dir: DataDirOption = None,
):
    """Run the API service (no workers; start them with `wetdem worker`)."""
    require("service")
    from ..server import serve as serve_

    settings = load_settings(**({"data_dir": data_dir} if data_dir is not None else {}))
    check_port(host or settings.host, port or settings.port)
    serve_(settings, host or settings.host, port or settings.port)


@app.command()
def worker(
    concurrency: Annotated[int, typer.Option(min=1, help="jobs run at once, each in its own "
                                                         "process")] = os.cpu_count() or 1,
    burst: Annotated[bool, typer.Option("--burst", help="drain the queue, then exit")]
    = False,
):
    """Run a worker that claims jobs from the service at WETDEM_URL over HTTP.

    It needs only WETDEM_URL and WETDEM_WORKER_TOKEN (no database URL); its own files go
    to WETDEM_DATA_DIR. SIGTERM uploads checkpoints and releases its jobs.
    """
    require("worker")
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
    workers: Annotated[int | None, typer.Option(
        min=1, help="worker slots, jobs at once (default: WETDEM_WORKERS or the number of "
                    "CPUs)", show_default=False)] = None,
    data_dir: DataDirOption = None,
):
    """Run the service and its workers in one command.

    On the embedded defaults (SQLite in the data directory). Ctrl-C stops both; running
    jobs are released.
    """
    require("service")
    from ..server import up as up_

    settings = load_settings(**({"data_dir": data_dir} if data_dir is not None else {}))
    check_port(host or settings.host, port or settings.port)  # before workers start
    up_(settings, host or settings.host, port or settings.port, workers or settings.workers)
