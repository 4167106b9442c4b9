"""Runs docs/getting-started.md as a test (Sybil): its `sh` blocks in bash and its
`python` blocks in one namespace, in order, in a fresh folder holding the examples,
against a real `wetdem up` (service and two worker slots on SQLite) started for it.
Blocks after `<!-- skip: next -->` (the install and `wetdem up` itself) are not run."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from sybil import Sybil
from sybil.parsers.markdown import CodeBlockParser, PythonCodeBlockParser, SkipParser

ROOT = Path(__file__).resolve().parent.parent
BLOCK_TIMEOUT_S = 1200
START_TIMEOUT_S = 300


def free_port():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def tutorial(tmp_path_factory):
    """A folder with examples/, a running `wetdem up` on a free port, WETDEM_URL set."""
    work = tmp_path_factory.mktemp("tutorial")
    shutil.copytree(ROOT / "examples", work / "examples")
    port = free_port()
    bindir = str(Path(sys.executable).parent)
    env = {**os.environ, "WETDEM_URL": f"http://127.0.0.1:{port}",
           "PATH": bindir + os.pathsep + os.environ.get("PATH", ""),
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    for name in ("WETDEM_API_TOKEN", "WETDEM_DATA_DIR", "WETDEM_DATABASE_URL"):
        env.pop(name, None)
    log = open(work / "service.log", "wb")
    up = subprocess.Popen([sys.executable, "-m", "service.cli", "up", "--port", str(port),
                           "--workers", "2", "--data-dir", str(work / "wetdem-data")],
                          cwd=work, env=env, stdout=log, stderr=subprocess.STDOUT,
                          start_new_session=True)
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            if httpx.get(env["WETDEM_URL"] + "/healthz", timeout=2).status_code == 200:
                break
        except httpx.TransportError:
            pass
        if up.poll() is not None or time.monotonic() > deadline:
            up.kill()
            raise RuntimeError("wetdem up did not start:\n"
                               + (work / "service.log").read_text()[-3000:])
        time.sleep(0.2)
    saved_env, saved_cwd = dict(os.environ), os.getcwd()
    os.environ.update(env)
    os.chdir(work)
    try:
        yield {"env": env, "work": work}
    finally:
        os.chdir(saved_cwd)
        os.environ.clear()
        os.environ.update(saved_env)
        os.killpg(up.pid, signal.SIGINT)
        try:
            up.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait()
        log.close()


def run_sh(example):
    """One `sh` block in bash, strict; the variables it exports carry to the next blocks
    (and to the python blocks, through os.environ) as in one terminal session."""
    env = example.namespace["tutorial"]["env"]
    state = Path(example.namespace["tutorial"]["work"]) / ".tutorial-env"
    script = "set -euo pipefail\n" + example.parsed + "\nenv -0 > " + str(state) + "\n"
    proc = subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True,
                          timeout=BLOCK_TIMEOUT_S)
    sys.stdout.write(proc.stdout)
    if proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}:\n{example.parsed}\n"
                             f"stdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-3000:]}")
    for item in state.read_bytes().split(b"\0"):
        name, sep, value = item.decode().partition("=")
        if sep and name not in ("_", "SHLVL", "PWD", "OLDPWD"):
            env[name] = value
            os.environ[name] = value


pytest_collect_file = Sybil(
    parsers=[SkipParser(), CodeBlockParser("sh", run_sh), PythonCodeBlockParser()],
    patterns=["getting-started.md"],
    fixtures=["tutorial"],
).pytest()
