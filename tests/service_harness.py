"""Real components for the integration tests: a uvicorn server on 127.0.0.1 with a
temporary data directory, and real worker processes, each a subprocess.

Deadlines scale with the machine: every start-up and wait deadline of the suite is
`scaled(seconds)`, seconds as on a quiet core times TIMEOUT_SCALE — the environment's
WETDEM_TEST_TIMEOUT_SCALE if set, else 2 × the load per core (the 1-minute load average
over the cores; at least 1), so a suite run under `nice` on a busy machine waits longer
instead of failing."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent


def _timeout_scale():
    given = os.environ.get("WETDEM_TEST_TIMEOUT_SCALE")
    if given:
        return max(float(given), 0.1)
    try:
        load = os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:
        load = 1.0
    return 2.0 * max(load, 1.0)


TIMEOUT_SCALE = _timeout_scale()


def scaled(seconds):
    """A deadline in seconds (as on a quiet core) for this machine."""
    return seconds * TIMEOUT_SCALE


def wait_for(cond, timeout, what, poll=0.05):
    """Wait until cond() is truthy (returned), at most scaled(timeout) s, else fail with
    `what`."""
    deadline = time.monotonic() + scaled(timeout)
    while True:
        got = cond()
        if got:
            return got
        assert time.monotonic() < deadline, what
        time.sleep(poll)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tiny_spec(seed, count=30, tolerance=0.01, **protocol):
    return {"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": count,
                         "width_mm": 30.0, "seed": seed},
            "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1,
                         "equilibrium": {"tolerance": tolerance}, **protocol}}


def medium_spec(seed, checkpoint_every_s=0.5):
    """A lubrication run of several seconds, checkpointing often."""
    return {"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 120,
                         "width_mm": 50.0, "seed": seed},
            "protocol": {"wet_at_mpa": [0.2, 0.4], "ramp_increment_mpa": 0.05,
                         "wetting": {"kind": "lubrication", "friction": 0.286}},
            "numerics": {"checkpoint_every_s": checkpoint_every_s}}


def _signal_group(proc, sig):
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


class Service:
    server_module = "uvicorn"   # tests/slow_disk_uvicorn.py: the same on a slow disk

    def __init__(self, data_dir, env=None, database_url=None):
        self.data_dir = Path(data_dir)
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, "WETDEM_DATA_DIR": str(self.data_dir),
                    "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
                    "WETDEM_LEASE_SECONDS": "4", "WETDEM_HEARTBEAT_SECONDS": "0.5",
                    # every checkpoint uploaded as written: the tests kill workers mid-job
                    "WETDEM_CHECKPOINT_UPLOAD_S": "0",
                    "WETDEM_SWEEPER_SECONDS": "0.5", "WETDEM_SCHEDULER_SECONDS": "0.2",
                    **(env or {})}        # env may override the defaults
        if database_url:
            self.env["WETDEM_DATABASE_URL"] = database_url
        self.server = None
        self.workers = []
        self.client = httpx.Client(base_url=self.url, timeout=scaled(30.0))

    def start(self):
        self.log = open(self.data_dir / f"server-{time.time():.0f}.log", "ab")
        self.server = subprocess.Popen(
            # as `wetdem serve` runs it: proxy headers are the app's (by
            # WETDEM_FORWARDED_ALLOW_IPS), uvicorn's own would believe any loopback client
            [sys.executable, "-m", self.server_module, "--factory", "service.app:create_app",
             "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning",
             "--no-proxy-headers"],
            cwd=ROOT, env=self.env, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + scaled(30)
        while time.monotonic() < deadline:
            try:
                if self.client.get("/healthz").status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            if self.server.poll() is not None:
                raise RuntimeError("the service exited at start")
            time.sleep(0.1)
        raise RuntimeError("the service did not answer /healthz")

    def stop_server(self, sig=signal.SIGTERM):
        if self.server and self.server.poll() is None:
            self.server.send_signal(sig)
            try:
                self.server.wait(15)
            except subprocess.TimeoutExpired:
                self.server.kill()
                self.server.wait()
        self.server = None

    def worker_dir(self, k):
        return self.data_dir / f"worker-{k}"

    def worker_env(self, k, env=None):
        """What a remote worker has: the service's URL and worker token (if the service
        has one), its own data directory; no database URL, no storage URL or AWS_*
        credential."""
        out = {key: v for key, v in self.env.items()
               if key not in ("WETDEM_DATABASE_URL", "WETDEM_API_TOKEN",
                              "WETDEM_STORAGE_URL") and not key.startswith("AWS_")}
        out.update(WETDEM_URL=self.url, WETDEM_DATA_DIR=str(self.worker_dir(k)))
        out.update(env or {})
        return out

    def start_worker(self, concurrency=1, burst=False, env=None, prefix=()):
        """A worker process (prefix: e.g. a faketime command line before python)."""
        k = len(self.workers)
        cmd = [*prefix, sys.executable, "-m", "worker", "--concurrency", str(concurrency)]
        if burst:
            cmd.append("--burst")
        log = open(self.data_dir / f"worker-{k}.log", "ab")
        # its own process group: stop() reaches the worker behind a prefix (faketime
        # forks python and waits for it) and nothing outlives the test
        w = subprocess.Popen(cmd, cwd=ROOT, env=self.worker_env(k, env), stdout=log,
                             stderr=subprocess.STDOUT, start_new_session=True)
        self.workers.append(w)
        return w

    def stop(self):
        for w in self.workers:
            _signal_group(w, signal.SIGTERM)
        for w in self.workers:
            try:
                w.wait(15)
            except subprocess.TimeoutExpired:
                _signal_group(w, signal.SIGKILL)
                w.wait()
            _signal_group(w, signal.SIGKILL)   # whatever of its group is left
        self.stop_server()
        self.client.close()

    # -- API helpers
    def post(self, path, json=None, **kw):
        return self.client.post(path, json=json, **kw)

    def get(self, path, **kw):
        return self.client.get(path, **kw)

    def wait_job(self, job_id, timeout=120, states=("succeeded", "failed", "cancelled")):
        timeout = scaled(timeout)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            job = self.get(f"/v1/jobs/{job_id}").json()
            if job["state"] in states:
                return job
            time.sleep(0.2)
        raise TimeoutError(f"job {job_id} still {job['state']} after {timeout:.0f} s")

    def wait_sweep(self, sweep_id, timeout=300):
        timeout = scaled(timeout)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            s = self.get(f"/v1/sweeps/{sweep_id}").json()
            if s["state"] in ("succeeded", "failed", "cancelled"):
                return s
            time.sleep(0.3)
        raise TimeoutError(f"sweep {sweep_id} still {s['state']} after {timeout:.0f} s")


def children_of(pid):
    """PIDs whose parent is pid (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out
