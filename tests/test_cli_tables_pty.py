"""The terminal tables on a real terminal (a pty) at 80 and 120 columns: `results JOB`,
`results SWEEP`, `results SWEEP --tidy` against a real service and worker, and `run`.
No line passes the width, the identifying columns (the varied parameters, σv) and Δe
are always there with short headers, and numbers keep 4 significant digits."""

import fcntl
import json
import os
import pty
import select
import struct
import subprocess
import sys
import termios

import pytest

from service.cli.tables import number
from service_harness import ROOT, Service, scaled, tiny_spec

WIDTHS = (80, 120)


def on_pty(args, cols, env, timeout=120):
    """Run the CLI with stdout on a pty `cols` wide; (its exit status, stdout text)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, cols, 0, 0))
    env = {k: v for k, v in env.items() if k not in ("COLUMNS", "LINES")}
    p = subprocess.Popen([sys.executable, "-m", "service.cli", *args], cwd=ROOT, env=env,
                         stdin=subprocess.DEVNULL, stdout=slave, stderr=subprocess.PIPE)
    os.close(slave)
    out = b""
    deadline = scaled(timeout)
    while True:
        ready, _, _ = select.select([master], [], [], deadline)
        if not ready:
            p.kill()
            raise TimeoutError(args)
        try:
            chunk = os.read(master, 65536)
        except OSError:       # the child closed the pty
            break
        if not chunk:
            break
        out += chunk
    p.wait(scaled(30))
    os.close(master)
    return p.returncode, out.decode().replace("\r\n", "\n")


def fits(text, cols):
    long = [line for line in text.splitlines() if len(line) > cols]
    assert not long, f"lines past {cols}: {long}"


def header_of(text, first):
    return next(line for line in text.splitlines() if line.startswith(first))


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("pty")).start()
    base = tiny_spec(1, wet_at_mpa=[0.1, 0.2], wetting={"kind": "lubrication",
                                                       "friction": 0.3})
    sweep = svc.post("/v1/sweeps", {"name": "pty", "base": base, "grid": {
        "protocol.wetting.friction": [0.2, 0.3], "specimen.seed": [1, 2]}}).json()
    svc.start_worker(concurrency=1)
    try:
        assert svc.wait_sweep(sweep["id"], timeout=300)["state"] == "succeeded"
        env = {**svc.env, "WETDEM_URL": svc.url}
        jobs = svc.get("/v1/jobs", params={"sweep": sweep["id"]}).json()
        yield {"svc": svc, "env": env, "sweep": sweep["id"], "job": jobs[0]["id"]}
    finally:
        svc.stop()


@pytest.mark.integration
@pytest.mark.parametrize("cols", WIDTHS)
def test_results_of_a_job_on_a_terminal(served, cols):
    code, text = on_pty(["results", served["job"]], cols, served["env"])
    assert code == 0, text
    fits(text, cols)
    head = header_of(text, "σv [MPa]")
    assert "Δe" in head and "delta_e" not in head
    summary = served["svc"].get(f"/v1/jobs/{served['job']}/results").json()
    for w in summary["wetting"]:        # 4 significant digits, never fixed decimals
        assert number(w["delta_e"]) in text
        assert number(w["e_after"]) in text or cols == 80
    if cols == 120:
        assert "K0 after" in head and "n after" in head


@pytest.mark.integration
@pytest.mark.parametrize("cols", WIDTHS)
def test_results_of_a_sweep_keep_its_varied_parameters(served, cols):
    code, text = on_pty(["results", served["sweep"]], cols, served["env"])
    assert code == 0, text
    fits(text, cols)
    head = header_of(text, "job")
    # the varied parameters by the shortest tail of their path, and every Δe column
    assert "friction" in head and "seed" in head
    assert "Δe@0.1MPa" in head and "Δe@0.2MPa" in head
    if cols == 80:
        assert "left out to fit 80 characters" in text


@pytest.mark.integration
@pytest.mark.parametrize("cols", WIDTHS)
def test_the_tidy_table_keeps_the_parameters_and_sigma_v(served, cols):
    code, text = on_pty(["results", served["sweep"], "--tidy"], cols, served["env"])
    assert code == 0, text
    fits(text, cols)
    head = header_of(text, "job")
    for h in ("friction", "seed", "σv [MPa]", "Δe"):
        assert h in head, (h, head)
    rows = json.loads(subprocess.run(
        [sys.executable, "-m", "service.cli", "results", served["sweep"], "--tidy",
         "--json"], cwd=ROOT, env=served["env"], capture_output=True, text=True,
        timeout=scaled(60)).stdout)
    assert len([x for x in text.splitlines() if x[:1] == "j" and x[1:2] != "o"]) == len(rows)


@pytest.mark.integration
@pytest.mark.parametrize("cols", WIDTHS)
def test_run_prints_the_same_table(tmp_path, cols):
    spec = tmp_path / "tiny.json"
    spec.write_text(json.dumps(tiny_spec(3, wet_at_mpa=[0.1])))
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep +
           os.environ.get("PYTHONPATH", "")}
    code, text = on_pty(["run", str(spec), "-o", str(tmp_path / "o.h5")], cols, env,
                        timeout=300)
    assert code == 0, text
    fits(text, cols)
    head = header_of(text, "σv [MPa]")
    assert "Δe" in head
    assert "0.0000" not in text
