"""`serve` and `up` read WETDEM_PORT, `up` WETDEM_WORKERS, and both take --data-dir."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from service_harness import ROOT, children_of, free_port

pytestmark = pytest.mark.integration


def start(args, env, cwd):
    return subprocess.Popen([sys.executable, "-m", "service.cli", *args], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)


def wait_healthy(proc, url, timeout=120):
    deadline = time.monotonic() + timeout
    while True:
        try:
            if httpx.get(url + "/healthz", timeout=2).status_code == 200:
                return
        except httpx.TransportError:
            pass
        if proc.poll() is not None:
            raise AssertionError(proc.stderr.read().decode()[-2000:])
        assert time.monotonic() < deadline, "the service did not start"
        time.sleep(0.2)


def stop(proc):
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def env_for(tmp_path, **extra):
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("WETDEM_") or k.startswith("WETDEM_TEST")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")
    return {**env, **extra}


def test_up_takes_its_port_and_workers_from_the_environment(tmp_path):
    port = free_port()
    env = env_for(tmp_path, WETDEM_PORT=str(port), WETDEM_WORKERS="3")
    proc = start(["up", "--data-dir", str(tmp_path / "d")], env, tmp_path)
    try:
        wait_healthy(proc, f"http://127.0.0.1:{port}")
        workers = [Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")
                   for p in children_of(proc.pid)]
        workers = [c for c in workers if b"worker" in c]
        assert len(workers) == 1
        assert workers[0][workers[0].index(b"--concurrency") + 1] == b"3"
        assert (tmp_path / "d" / "wetdem.db").is_file()
        assert not (tmp_path / "wetdem-data").exists()
    finally:
        stop(proc)


def test_serve_takes_a_data_dir_like_up(tmp_path):
    port = free_port()
    env = env_for(tmp_path, WETDEM_PORT=str(port))
    proc = start(["serve", "--data-dir", str(tmp_path / "elsewhere")], env, tmp_path)
    try:
        wait_healthy(proc, f"http://127.0.0.1:{port}")
        assert (tmp_path / "elsewhere" / "wetdem.db").is_file()
        assert (tmp_path / "elsewhere" / "results").is_dir()
        assert not (tmp_path / "wetdem-data").exists()
    finally:
        stop(proc)
