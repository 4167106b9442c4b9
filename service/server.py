"""Server side of the command line: `serve`, `worker` and `up` (service + workers).

The service never imports `worker` (design.md): workers are started as processes,
`python -m worker …`. They reach the service as remote workers do: WETDEM_URL and
WETDEM_WORKER_TOKEN only (no database URL), each with its own data directory.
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


def worker_env(settings: Settings, url: str, data_dir) -> dict:
    """The environment of a worker of this service: its URL and worker token, its own
    data directory, and no database URL."""
    env = {k: v for k, v in os.environ.items() if k != "WETDEM_DATABASE_URL"}
    env.update(WETDEM_URL=url, WETDEM_DATA_DIR=str(data_dir))
    if settings.worker_token:
        env["WETDEM_WORKER_TOKEN"] = settings.worker_token
    return env


def serve(settings: Settings, host: str, port: int, log_level: str = "info"):
    """Run the API in this process until interrupted."""
    import uvicorn

    from .app import create_app
    from .security import check_tokens

    check_tokens(host, settings.api_token, settings.worker_token)
    settings.ensure_dirs()
    # proxy headers are the app's (service.middleware.Forwarded, by
    # WETDEM_FORWARDED_ALLOW_IPS): uvicorn's own would believe any loopback client
    uvicorn.run(create_app(settings), host=host, port=port, log_level=log_level,
                proxy_headers=False)


def start_workers(settings: Settings, concurrency: int, burst: bool = False, env=None):
    """Start one worker supervisor process with `concurrency` job slots."""
    cmd = [sys.executable, "-m", "worker", "--concurrency", str(concurrency)]
    if burst:
        cmd.append("--burst")
    return subprocess.Popen(cmd, env=env if env is not None else settings_env(settings))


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
    data directory). The workers get a worker token generated here (unless
    WETDEM_WORKER_TOKEN is set) and the service's URL, as remote workers do; their files
    live in <data_dir>/worker. Ctrl-C or SIGTERM stops both; running jobs are released."""
    import secrets

    from .security import check_tokens

    if not settings.worker_token:
        settings.worker_token = secrets.token_urlsafe(32)
    check_tokens(host, settings.api_token, settings.worker_token)
    settings.ensure_dirs()
    local = "127.0.0.1" if host in ("0.0.0.0", "") else ("[::1]" if host == "::" else host)
    if ":" in local and not local.startswith("["):
        local = f"[{local}]"
    env = worker_env(settings, f"http://{local}:{port}",
                     (settings.data_dir / "worker").resolve())
    proc = start_workers(settings, workers, env=env)
    # uvicorn handles SIGTERM, then re-raises it with this handler back in place: make
    # that an exit through `finally`, so the workers are stopped (their jobs released)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        serve(settings, host, port)
    finally:
        stop(proc)
