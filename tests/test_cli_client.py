"""The `wetdem` client commands against a real service: a uvicorn server and a worker
started with `wetdem serve` and `wetdem worker`, and the CLI run as real processes."""

import hashlib
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from service_harness import scaled

ROOT = Path(__file__).resolve().parent.parent

TINY = {"specimen": {"radii_mm": [3, 2], "fractions": [1, 1], "count": 30, "width_mm": 30,
                     "seed": 1},
        "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1,
                     "equilibrium": {"tolerance": 0.01}}}

SWEEP = """
name = "seeds"
[base.specimen]
radii_mm = [3, 2]
fractions = [1, 1]
count = 30
width_mm = 30
seed = 1
[base.protocol]
wet_at_mpa = [0.1]
ramp_increment_mpa = 0.1
[base.protocol.equilibrium]
tolerance = 0.01
[grid]
"specimen.seed" = [11, 12]
"""


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(data_dir, database_url=None):
    env = dict(os.environ)
    env["WETDEM_DATA_DIR"] = str(data_dir)
    if database_url:
        env["WETDEM_DATABASE_URL"] = database_url
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "tests"),
                                         env.get("PYTHONPATH", "")])
    env.pop("WETDEM_URL", None)
    return env


def _end(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def service(tmp_path_factory, module_database_url):
    """A real uvicorn server and one worker on a fresh data directory (and database)."""
    data = tmp_path_factory.mktemp("wetdem-data")
    port = _free_port()
    env = _env(data, module_database_url)
    logs = tmp_path_factory.mktemp("logs")
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--host", "127.0.0.1",
             "--port", str(port)], cwd=ROOT, env=env,
            stdout=open(logs / "serve.log", "wb"), stderr=subprocess.STDOUT))
        url = f"http://127.0.0.1:{port}"
        # the worker reaches the service over HTTP only, with its own data directory
        worker_env = {k: v for k, v in env.items() if k != "WETDEM_DATABASE_URL"}
        worker_env.update(WETDEM_URL=url, WETDEM_DATA_DIR=str(data / "worker"))
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "service.cli", "worker", "--concurrency", "1"],
            cwd=ROOT, env=worker_env, stdout=open(logs / "worker.log", "wb"),
            stderr=subprocess.STDOUT))
        deadline = time.monotonic() + scaled(30)
        while True:
            try:
                if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert procs[0].poll() is None, (logs / "serve.log").read_text()
            assert time.monotonic() < deadline, "the service did not come up"
            time.sleep(0.2)
        assert procs[1].poll() is None, (logs / "worker.log").read_text()
        yield {"url": url, "env": env, "data": data}
    finally:
        for p in reversed(procs):
            _end(p)


def wetdem(service, *args, url=True, timeout=60):
    """The CLI as a process; `timeout` and a `wait --timeout S` scaled to this machine."""
    args = list(args)
    waits = 0.0
    if args[0] == "wait" and "--timeout" in args:
        k = args.index("--timeout") + 1
        if float(args[k]) >= 1:        # sub-second ones test the timeout itself
            args[k] = f"{scaled(float(args[k])):.0f}"
        waits = float(args[k])
    cmd = [sys.executable, "-m", "service.cli", *args]
    if url:
        cmd += ["--url", service["url"]]
    return subprocess.run(cmd, cwd=ROOT, env=service["env"], capture_output=True,
                          text=True, timeout=scaled(timeout) + waits)


@pytest.fixture(scope="module")
def job(service, tmp_path_factory):
    """A tiny experiment, submitted from a JSON file and waited for."""
    spec = tmp_path_factory.mktemp("spec") / "tiny.json"
    spec.write_text(json.dumps(TINY))
    p = wetdem(service, "submit", str(spec))
    assert p.returncode == 0, p.stderr
    job_id = p.stdout.strip()
    assert job_id.startswith("j") and "\n" not in job_id
    w = wetdem(service, "wait", job_id, "--timeout", "45")
    assert w.returncode == 0, w.stderr
    assert f"{job_id} succeeded" in w.stdout
    assert "%]" in w.stderr  # progress on stderr, not stdout
    return job_id


def test_a_submitted_job_runs_and_its_results_can_be_read(service, job):
    p = wetdem(service, "results", job, "--json")
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["wetting"][0]["sigma_v_mpa"] == 0.1
    table = wetdem(service, "results", job)
    assert table.returncode == 0 and "delta_e" in table.stdout
    p = wetdem(service, "results", job, "--what", "void-ratio", "--json")
    assert p.returncode == 0, p.stderr
    vr = json.loads(p.stdout)
    assert set(vr) >= {"compression", "wetting"}
    assert vr["wetting"][0]["e_after"] == summary["wetting"][0]["e_after"]
    p = wetdem(service, "results", job, "--what", "nonsense")
    assert p.returncode == 2


def test_ls_and_show_list_the_job_with_its_events(service, job):
    p = wetdem(service, "ls", "--json")
    assert p.returncode == 0, p.stderr
    assert job in [j["id"] for j in json.loads(p.stdout)]
    p = wetdem(service, "ls", "--state", "succeeded")
    assert p.returncode == 0 and job in p.stdout and "state" in p.stdout.splitlines()[0]
    p = wetdem(service, "ls", "--state", "done")
    assert p.returncode == 2 and "queued, running" in p.stderr
    p = wetdem(service, "show", job)
    assert p.returncode == 0, p.stderr
    assert "succeeded" in p.stdout and "claimed" in p.stdout  # the recent events
    detail = json.loads(wetdem(service, "show", job, "--json").stdout)
    assert detail["id"] == job and detail["spec"]["specimen"]["count"] == 30


def test_plot_downloads_the_service_plots_of_a_job(service, job, tmp_path):
    p = wetdem(service, "plot", job, "--out", str(tmp_path / "figs"))
    assert p.returncode == 0, p.stderr
    paths = [Path(line) for line in p.stdout.split()]
    assert "compression.png" in [q.name for q in paths]
    for q in paths:
        assert q.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list((tmp_path / "figs").glob("*.tmp"))


def test_download_writes_the_hdf5_file_with_the_jobs_checksum(service, job, tmp_path):
    out = tmp_path / "dl" / "result.h5"
    p = wetdem(service, "download", job, "-o", str(out))
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == str(out)
    data = out.read_bytes()
    assert data[:8] == b"\x89HDF\r\n\x1a\n"
    checksum = httpx.get(f"{service['url']}/v1/jobs/{job}").json()["result_checksum"]
    assert hashlib.sha256(data).hexdigest() == checksum
    assert not (tmp_path / "dl" / "result.h5.tmp").exists()


def test_a_sweep_from_toml_runs_and_summarises_as_csv(service, tmp_path):
    f = tmp_path / "seeds.toml"
    f.write_text(SWEEP)
    p = wetdem(service, "submit", str(f))
    assert p.returncode == 0, p.stderr
    sweep_id = p.stdout.strip()
    assert sweep_id.startswith("s")
    w = wetdem(service, "wait", sweep_id, "--timeout", "50")
    assert w.returncode == 0, w.stderr
    p = wetdem(service, "results", sweep_id, "--csv")
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert lines[0].startswith("job_id,state,error,specimen.seed")
    assert len(lines) == 3  # a header and one row per job
    assert sorted(line.split(",")[3] for line in lines[1:]) == ["11", "12"]
    p = wetdem(service, "results", sweep_id, "--aggregate", "specimen.seed", "--json")
    assert p.returncode == 0, p.stderr
    (row,) = json.loads(p.stdout)["rows"]
    assert row["n_jobs"] == 2
    p = wetdem(service, "results", sweep_id, "--aggregate", "material.friction")
    assert p.returncode == 2 and "query.aggregate" in p.stderr
    p = wetdem(service, "show", sweep_id)
    assert p.returncode == 0 and "specimen.seed" in p.stdout
    p = wetdem(service, "plot", sweep_id, "--out", str(tmp_path / "figs"))
    assert p.returncode == 0, p.stderr
    assert len([d for d in (tmp_path / "figs").iterdir() if d.is_dir()]) == 2


def test_a_bad_spec_is_rejected_naming_the_field(service, tmp_path):
    bad = json.loads(json.dumps(TINY))
    bad["specimen"]["radii_mm"] = [-3, 2]
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(bad))
    p = wetdem(service, "submit", str(f))
    assert p.returncode == 2
    assert "specimen.radii_mm" in p.stderr and "greater than 0" in p.stderr
    assert p.stdout == ""
    f.write_text("{not json")
    p = wetdem(service, "submit", str(f))
    assert p.returncode == 2 and "not valid JSON" in p.stderr


def test_cancel_wait_and_retry_follow_the_job_state(service, tmp_path, job):
    slow = json.loads(json.dumps(TINY))
    slow["specimen"].update(count=1500, width_mm=250, seed=3)
    slow["protocol"]["equilibrium"]["tolerance"] = 0.001
    f = tmp_path / "slow.json"
    f.write_text(json.dumps(slow))
    job_id = wetdem(service, "submit", str(f)).stdout.strip()
    p = wetdem(service, "wait", job_id, "--timeout", "0.5")
    assert p.returncode == 124 and "timed out" in p.stderr
    p = wetdem(service, "cancel", job_id)
    assert p.returncode == 0, p.stderr
    assert "cancelled" in p.stdout
    p = wetdem(service, "wait", job_id)
    assert p.returncode == 1 and "cancelled" in p.stdout
    p = wetdem(service, "retry", job_id, "--json")
    assert p.returncode == 0 and json.loads(p.stdout)["state"] == "queued"
    assert wetdem(service, "cancel", job_id).returncode == 0
    # a finished job cannot be cancelled: the service's 409 detail, exit 1
    p = wetdem(service, "cancel", job)
    assert p.returncode == 1 and "only queued or running" in p.stderr


def test_unknown_ids_are_not_found(service):
    p = wetdem(service, "show", "j0000000000000000")
    assert p.returncode == 4 and "no job j0000000000000000" in p.stderr
    assert wetdem(service, "show", "s0000000000000000").returncode == 4
    assert wetdem(service, "results", "j0000000000000000").returncode == 4
    assert wetdem(service, "show", "x123").returncode == 4


def test_a_wrong_url_is_a_readable_error(service):
    port = _free_port()  # closed: nothing listens there
    p = wetdem(service, "ls", "--url", f"http://127.0.0.1:{port}", url=False)
    assert p.returncode == 3
    assert f"cannot reach the wetdem service at http://127.0.0.1:{port}" in p.stderr
    assert "Traceback" not in p.stderr
    env = dict(service["env"], WETDEM_URL=f"http://127.0.0.1:{port}")
    p = subprocess.run([sys.executable, "-m", "service.cli", "show", "j1"], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=scaled(30))
    assert p.returncode == 3 and str(port) in p.stderr


def _rows(stdout):
    """The rows of a piped table, as dicts by the header line."""
    lines = stdout.strip().splitlines()
    head = lines[0].split("\t")
    return [dict(zip(head, line.split("\t"))) for line in lines[1:]]


def test_a_cancelled_sweep_shows_its_state_not_100_percent(service, tmp_path):
    f = tmp_path / "slow.toml"
    f.write_text(SWEEP.replace("count = 30", "count = 1500").replace("width_mm = 30",
                                                                      "width_mm = 250")
                 .replace("tolerance = 0.01", "tolerance = 0.001"))
    sweep_id = wetdem(service, "submit", str(f)).stdout.strip()
    assert sweep_id.startswith("s")
    assert wetdem(service, "cancel", sweep_id).returncode == 0
    w = wetdem(service, "wait", sweep_id, "--timeout", "30")
    assert w.returncode == 1 and "cancelled" in w.stdout
    assert "100.0 %" not in w.stderr
    assert "0/2 done (2 cancelled)" in w.stderr
    (row,) = [r for r in _rows(wetdem(service, "ls", "--sweeps").stdout)
              if r["id"] == sweep_id]
    assert row["state"] == "cancelled" and row["cancelled"] == "2"
    assert row["progress"] == "0%"
    show = dict(line.split("\t", 1) for line in
                wetdem(service, "show", sweep_id).stdout.splitlines()[:8] if "\t" in line)
    assert show["state"] == "cancelled"
    assert show["progress"] == "0% (0 of 2 jobs finished, 2 cancelled)"


def test_schedules_show_next_times_in_their_zone_and_none_when_paused(service, tmp_path):
    import datetime as dt
    import zoneinfo

    f = tmp_path / "nightly.toml"
    f.write_text(SWEEP)
    paris = wetdem(service, "schedule", "add", str(f), "--cron", "0 3 * * *", "--timezone",
                   "Europe/Paris", "--json")
    assert paris.returncode == 0, paris.stderr
    sched = json.loads(paris.stdout)
    assert sched["name"] == "seeds"  # the sweep file's name, not the file's
    expected = dt.datetime.fromisoformat(sched["next_fire_at"]).astimezone(
        zoneinfo.ZoneInfo("Europe/Paris")).isoformat()
    assert expected[10:19] == "T03:00:00"  # 03:00 in Paris, not in UTC
    paused = wetdem(service, "schedule", "add", str(f), "--cron", "0 3 * * *", "--paused",
                    "--name", "held")
    assert paused.returncode == 0, paused.stderr
    assert "paused" in paused.stderr and "next at" not in paused.stderr
    held = paused.stdout.strip()
    rows = {r["id"]: r for r in _rows(wetdem(service, "schedule", "ls").stdout)}
    assert rows[sched["id"]]["next"] == expected
    assert rows[sched["id"]]["timezone"] == "Europe/Paris"
    assert rows[held]["next"] == "paused" and rows[held]["enabled"] == "no"
    p = wetdem(service, "schedule", "pause", sched["id"])
    assert p.returncode == 0 and p.stdout.strip() == f"{sched['id']} paused"
    rows = {r["id"]: r for r in _rows(wetdem(service, "schedule", "ls").stdout)}
    assert rows[sched["id"]]["next"] == "paused"
    p = wetdem(service, "schedule", "resume", sched["id"])
    assert p.returncode == 0 and p.stdout.strip() == f"{sched['id']} resumed, next at " \
                                                     f"{expected}"
    for sid in (sched["id"], held):
        assert wetdem(service, "schedule", "rm", sid).returncode == 0
