"""Server side of the command line: `serve`, `worker` and `up` (service + workers).

The service never imports `worker` (design.md): workers are started as processes,
`python -m worker …`, with the same WETDEM_* environment, so they find the same queue.
"""

import os
import signal
import subprocess
import sys

from .settings import Settings


def settings_env(settings: Settings) -> dict:
    """The environment that gives a child process the same settings."""
    env = dict(os.environ)
    env["WETDEM_DATA_DIR"] = str(settings.data_dir.resolve())
    if settings.database_url:
        env["WETDEM_DATABASE_URL"] = settings.database_url
    if settings.api_token:
        env["WETDEM_API_TOKEN"] = settings.api_token
    for name in ("lease_seconds", "heartbeat_seconds", "max_attempts", "max_particles",
                 "max_ramp_levels", "max_wetting_stresses", "max_particle_steps",
                 "job_wall_seconds"):
        env[f"WETDEM_{name.upper()}"] = str(getattr(settings, name))
    return env


def serve(settings: Settings, host: str, port: int, log_level: str = "info"):
    """Run the API in this process until interrupted."""
    import uvicorn

    from .app import create_app
    from .security import check_bind

    check_bind(host, settings.api_token)
    settings.ensure_dirs()
    uvicorn.run(create_app(settings), host=host, port=port, log_level=log_level)


def start_workers(settings: Settings, concurrency: int, burst: bool = False):
    """Start one worker supervisor process with `concurrency` job slots."""
    cmd = [sys.executable, "-m", "worker", "--concurrency", str(concurrency)]
    if burst:
        cmd.append("--burst")
    return subprocess.Popen(cmd, env=settings_env(settings))


def stop(proc: subprocess.Popen, timeout: float = 10.0):
    """SIGTERM (the worker releases its jobs), then SIGKILL if it lingers."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def up(settings: Settings, host: str, port: int, workers: int):
    """The service and its workers together, on the embedded defaults (SQLite in the
    data directory). Ctrl-C or SIGTERM stops both; running jobs are released."""
    from .security import check_bind

    check_bind(host, settings.api_token)
    settings.ensure_dirs()
    from .db import Database

    db = Database(settings.sqlalchemy_url)
    db.upgrade()  # before the worker and the service race to create the schema
    db.dispose()
    proc = start_workers(settings, workers)
    # uvicorn handles SIGTERM, then re-raises it with this handler back in place: make
    # that an exit through `finally`, so the workers are stopped (their jobs released)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        serve(settings, host, port)
    finally:
        stop(proc)
