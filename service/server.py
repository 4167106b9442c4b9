"""Server side of the command line: `serve`, `worker` and `up` (service + workers).

The service never imports `worker` (README "Layout"): workers are started as processes,
`python -m worker …`. They reach the service as remote workers do: WETDEM_URL and
WETDEM_WORKER_TOKEN only (no API token, no database URL), each with its own data
directory.
"""

import os
import signal
import subprocess
import sys

from .settings import Settings


# what a worker reads of WETDEM_*: its service, its token, its own files and niceness,
# the engine's budget and identity; the API token, the database URL and every other
# service setting stay with the service
WORKER_VARIABLES = ("WETDEM_URL", "WETDEM_WORKER_TOKEN", "WETDEM_DATA_DIR",
                    "WETDEM_WORKER_NICE", "WETDEM_LEASE_SECONDS", "WETDEM_HEARTBEAT_SECONDS",
                    "WETDEM_ENGINE_IDENTITY", "WETDEM_MAX_PARTICLES", "WETDEM_MAX_RAMP_LEVELS",
                    "WETDEM_MAX_WETTING_STRESSES", "WETDEM_MAX_PARTICLE_STEPS")


def worker_env(settings: Settings, url: str, data_dir) -> dict:
    """The environment of a worker of this service: its URL and worker token, its own
    data directory, and of the other WETDEM_* variables only WORKER_VARIABLES (no API
    token, no database URL)."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("WETDEM_") or k in WORKER_VARIABLES}
    env.update(WETDEM_URL=url, WETDEM_DATA_DIR=str(data_dir))
    env.pop("WETDEM_WORKER_TOKEN", None)
    if settings.worker_token:
        env["WETDEM_WORKER_TOKEN"] = settings.worker_token
    return env


def serve(settings: Settings, host: str, port: int, log_level: str = "info"):
    """Run the API in this process until interrupted."""
    import uvicorn

    from .app import create_app
    from .http.security import check_tokens

    check_tokens(host, settings.api_token, settings.worker_token)
    settings.ensure_dirs()
    # proxy headers are the app's (service.http.middleware.Forwarded, by
    # WETDEM_FORWARDED_ALLOW_IPS): uvicorn's own would believe any loopback client
    uvicorn.run(create_app(settings), host=host, port=port, log_level=log_level,
                proxy_headers=False)


def start_workers(concurrency: int, env: dict, burst: bool = False):
    """Start one worker supervisor process with `concurrency` job slots (env: from
    worker_env)."""
    cmd = [sys.executable, "-m", "worker", "--concurrency", str(concurrency)]
    if burst:
        cmd.append("--burst")
    return subprocess.Popen(cmd, env=env)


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

    from .http.security import check_tokens

    if not settings.worker_token:
        settings.worker_token = secrets.token_urlsafe(32)
    check_tokens(host, settings.api_token, settings.worker_token)
    settings.ensure_dirs()
    local = "127.0.0.1" if host in ("0.0.0.0", "") else ("[::1]" if host == "::" else host)
    if ":" in local and not local.startswith("["):
        local = f"[{local}]"
    env = worker_env(settings, f"http://{local}:{port}",
                     (settings.data_dir / "worker").resolve())
    proc = start_workers(workers, env)
    # uvicorn handles SIGTERM, then re-raises it with this handler back in place: make
    # that an exit through `finally`, so the workers are stopped (their jobs released)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        serve(settings, host, port)
    finally:
        stop(proc)
