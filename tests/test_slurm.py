"""Workers on Slurm: the sbatch script `wetdem slurm submit` renders, and a real
single-node Slurm cluster (scripts/slurm-single-node.sh, which .ci/run starts; there
WETDEM_REQUIRE_SLURM=1 and these tests cannot skip) running the array's workers against
a real service: a sweep to the end, a task cancelled mid-job whose job resumes on the
other task from its checkpoint, the walltime stop, `slurm ls` and `slurm cancel`."""

import json
import os
import re
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

import engine
from service.cli.slurm import render_script, walltime_seconds
from service.cli.slurm_script import exports
from service_harness import ROOT, Service, medium_spec, tiny_spec

TOKEN = "wt-" + "5f3c9e1a" * 4  # the workers' token in the submitting environment
API_TOKEN = "api-" + "7d0b4c2e" * 4  # the submitter's API token: it must stay there
SHELL_SECRETS = {"WETDEM_API_TOKEN": API_TOKEN,
                 "WETDEM_DATABASE_URL": "postgresql+psycopg://u:dbpass-9c1e@db/wetdem",
                 "AWS_SECRET_ACCESS_KEY": "aws-" + "e1f2" * 6}
NAME = f"wetdem-test-{os.getpid()}"  # this session's arrays only


def slurm_state():
    """None if a Slurm controller with an idle (or busy) node answers, else why not."""
    if shutil.which("sbatch") is None or shutil.which("sinfo") is None:
        return "Slurm's client commands are not installed"
    try:
        p = subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True,
                           timeout=20)
    except subprocess.TimeoutExpired:
        return "sinfo timed out"
    states = p.stdout.split()
    if p.returncode != 0 or not any(s.rstrip("*~#") in ("idle", "mixed", "allocated")
                                    for s in states):
        return f"no usable Slurm node ({(p.stderr or p.stdout).strip() or 'none'})"
    return None


def require_slurm():
    """Skip (fail under WETDEM_REQUIRE_SLURM=1) unless a usable cluster answers."""
    why = slurm_state()
    if why is not None:
        if os.environ.get("WETDEM_REQUIRE_SLURM") == "1":
            pytest.fail(f"WETDEM_REQUIRE_SLURM=1 but {why}")
        pytest.skip(f"{why} (scripts/slurm-single-node.sh starts one, as root)")


@pytest.fixture(scope="module")
def slurm():
    require_slurm()
    yield
    subprocess.run(["scancel", f"--name={NAME}"], capture_output=True)


@pytest.fixture
def service(tmp_path, slurm):
    svc = Service(tmp_path / "service", env={"WETDEM_WORKER_TOKEN": TOKEN})
    svc.data_dir.mkdir()
    svc.start()
    yield svc
    subprocess.run(["scancel", f"--name={NAME}"], capture_output=True)
    svc.stop()


def submit_env(service):
    """The submitting shell: the service's URL and the worker token, and secrets that
    must not reach the tasks (an API token, a database URL, a cloud key)."""
    env = {k: v for k, v in service.env.items()
           if k not in ("WETDEM_DATABASE_URL", "WETDEM_API_TOKEN", "WETDEM_DATA_DIR")}
    env.update(WETDEM_URL=service.url, WETDEM_WORKER_TOKEN=TOKEN, **SHELL_SECRETS)
    return env


def shared_data_dir(service):
    """The worker on main still reads the service's database and directory: share it."""
    if hasattr(Service, "worker_env"):  # the worker speaks HTTP only: a scratch dir each
        return []
    return ["--data-dir", str(service.data_dir)]


def wetdem(*args, env=None, timeout=60):
    return subprocess.run([sys.executable, "-m", "service.cli", *args], cwd=ROOT,
                          env=env or dict(os.environ), capture_output=True, text=True,
                          timeout=timeout)


def submit(service, tmp_path, *args):
    p = wetdem("slurm", "submit", "--job-name", NAME, "--dir", str(tmp_path / "slurm"),
               "--json", *shared_data_dir(service), *args, env=submit_env(service))
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def ls(job_id=None):
    p = wetdem("slurm", "ls", "--job-name", NAME, "--json", *([job_id] if job_id else []))
    assert p.returncode == 0, p.stderr
    return p.stdout and json.loads(p.stdout)


def wait_tasks(array, states, timeout=60, count=None):
    """ls of the array once every task is in one of states."""
    deadline = time.time() + timeout
    while True:
        rows = ls(array)
        if rows and all(r["state"] in states for r in rows) and (
                count is None or len(rows) == count):
            return rows
        assert time.time() < deadline, f"tasks of {array} still {rows}"
        time.sleep(0.3)


def environ_of(pid):
    """A process's environment, from /proc."""
    entries = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(e.decode().split("=", 1) for e in entries if b"=" in e)


def slurm_job_of(pid):
    """The SLURM_JOB_ID in a process's environment (the task that runs it)."""
    return environ_of(pid)["SLURM_JOB_ID"]


# ------------------------------------------------------------------ the script

def render(**kw):
    args = dict(python="/opt/wetdem/bin/python3", workers=3, cpus_per_task=4,
                time_limit="02:00:00", stop_before_s=300, url="http://head:8000",
                directory=Path("/home/u/.wetdem/slurm/x"))
    return render_script(**{**args, **kw})


def test_the_script_holds_the_array_directives_and_the_worker_but_no_token(tmp_path):
    text = render(partition="short", extra_args=["--qos=long"])
    directives = re.findall(r"^#SBATCH (\S+)$", text, re.M)
    assert directives == [
        "--job-name=wetdem-worker", "--array=0-2", "--nodes=1", "--ntasks=1",
        "--cpus-per-task=4", "--time=02:00:00", "--signal=B:TERM@300",
        "--export=WETDEM_URL,WETDEM_WORKER_TOKEN,PATH,HOME",
        "--chdir=/home/u/.wetdem/slurm/x", "--output=/home/u/.wetdem/slurm/x/task-%A_%a.out",
        "--partition=short"]
    assert "ALL" not in text and "PYTHONPATH" not in text
    assert text.startswith("#!/bin/bash\n")
    assert "\n/opt/wetdem/bin/python3 -m service.cli worker --concurrency 4 --burst &\n" \
        in text
    assert "\nexport WETDEM_URL=http://head:8000\n" in text
    assert "# also given to sbatch: --qos=long" in text
    # the token's name only: in the header and the --export list, never a value
    assert text.count("TOKEN") == text.count("WETDEM_WORKER_TOKEN") == 2
    assert "WETDEM_DATA_DIR=\"$scratch\"" in text and "mktemp -d" in text
    (tmp_path / "s.sh").write_text(text)
    assert subprocess.run(["bash", "-n", str(tmp_path / "s.sh")]).returncode == 0
    # no partition line without one, --no-burst, a fixed data directory (quoted)
    text = render(burst=False, data_dir=Path("/scratch/my dir"))
    assert "--partition" not in text and "--burst" not in text
    assert "export WETDEM_DATA_DIR='/scratch/my dir'" in text and "mktemp" not in text
    # VIRTUAL_ENV where the submitter has it; a checkout's code on the tasks' PYTHONPATH
    text = render(export=exports({"VIRTUAL_ENV": "/opt/wetdem", "WETDEM_API_TOKEN": "x"}),
                  pythonpath=Path("/src/wet dem"))
    assert re.findall(r"^#SBATCH --export=(\S+)$", text, re.M) == [
        "WETDEM_URL,WETDEM_WORKER_TOKEN,PATH,HOME,VIRTUAL_ENV"]
    assert "\nexport PYTHONPATH='/src/wet dem'\n" in text
    assert exports({}) == "WETDEM_URL,WETDEM_WORKER_TOKEN,PATH,HOME"


@pytest.mark.parametrize("handler, status", [("sys.exit(7)", 7), (None, 143)])
def test_the_script_hands_sigterm_to_the_worker_and_keeps_its_exit_status(tmp_path,
                                                                          handler, status):
    # the script's tail, with a stand-in worker that exits 7 on SIGTERM, or dies of it
    stand_in = tmp_path / "worker.py"
    stand_in.write_text("import signal, sys, time\n" + (
        f"signal.signal(signal.SIGTERM, lambda *a: {handler})\n" if handler else "") +
        "open(sys.argv[1], 'w').write('up')\ntime.sleep(60)\n")
    text = render(directory=tmp_path, data_dir=tmp_path / "d")
    text = re.sub(r"^/opt/wetdem/bin/python3 .* &$",
                  f"{sys.executable} {stand_in} {tmp_path / 'up'} &", text, flags=re.M)
    (tmp_path / "s.sh").write_text(text)
    p = subprocess.Popen(["bash", str(tmp_path / "s.sh")], env=dict(os.environ,
                                                                   SLURM_JOB_ID="1"),
                         stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 20
    while not (tmp_path / "up").exists():
        assert time.time() < deadline
        time.sleep(0.05)
    p.terminate()  # Slurm's --signal=B:TERM reaches the shell only
    assert p.wait(20) == status
    assert "SIGTERM: stopping the worker" in p.stderr.read()


def test_walltimes_and_bad_options_are_refused_before_anything_is_written(tmp_path):
    assert walltime_seconds("01:30:00") == 5400
    assert walltime_seconds("2-00:00:10") == 172810
    for bad in ("90", "1:30", "00:00:30", "01:60:00", "x"):
        with pytest.raises(ValueError):
            walltime_seconds(bad)
    env = dict(os.environ, WETDEM_URL="http://head:8000", WETDEM_WORKER_TOKEN=TOKEN,
               WETDEM_API_TOKEN=API_TOKEN)
    base = ["slurm", "submit", "--workers", "2", "--cpus-per-task", "1",
            "--dir", str(tmp_path / "d")]
    cases = [(["--time", "1:00"], {}, "--time must be HH:MM:SS"),
             (["--time", "00:05:00", "--stop-before", "300"], {}, "not shorter than"),
             (["--time", "00:05:00"], {"WETDEM_URL": ""}, "set WETDEM_URL"),
             (["--time", "00:05:00", "--partition", "a\n#SBATCH --x"], {}, "--partition"),
             (["--time", "00:05:00"], {"WETDEM_WORKER_TOKEN": "  "}, "is blank"),
             (["--time", "00:05:00", f"--sbatch-arg=--comment={TOKEN}"], {},
              "an --sbatch-arg holds the worker token"),
             (["--time", "00:05:00", f"--sbatch-arg=--comment={API_TOKEN}"], {},
              "an --sbatch-arg holds the API token (WETDEM_API_TOKEN)"),
             (["--time", "00:05:00", "--sbatch-arg", f"--job-name=x{API_TOKEN}"], {},
              "an --sbatch-arg holds the API token"),
             (["--time", "00:05:00", "--url", f"http://u:{API_TOKEN}@head:8000"], {},
              "--url (or WETDEM_URL) holds the API token"),
             (["--time", "00:05:00"], {"WETDEM_URL": f"http://head:8000/?t={TOKEN}"},
              "--url (or WETDEM_URL) holds the worker token"),
             (["--time", "00:05:00", "--sbatch-arg=--export=ALL"], {},
              "--sbatch-arg '--export': the script exports exactly"),
             (["--time", "00:05:00"], {"WETDEM_WORKER_TOKEN": API_TOKEN + "\n"},
              "WETDEM_WORKER_TOKEN is WETDEM_API_TOKEN"),
             (["--time", "00:05:00", "--job-name", API_TOKEN.replace("-", "_")],
              {"WETDEM_API_TOKEN": API_TOKEN.replace("-", "_")},
              "a token would be written into the script")]
    for args, extra, message in cases:
        p = wetdem(*base, *args, env={**env, **extra})
        assert p.returncode == 2 and message in p.stderr, (args, p.stderr)
        assert API_TOKEN not in p.stdout and TOKEN not in p.stdout
    assert not (tmp_path / "d").exists()


# ------------------------------------------------------------------ a real Slurm

def test_a_held_array_is_written_privately_listed_and_cancelled(service, tmp_path):
    sub = submit(service, tmp_path, "--workers", "2", "--cpus-per-task", "1",
                 "--time", "00:10:00", "--sbatch-arg=--hold")
    script = Path(sub["script"])
    assert stat.S_IMODE(script.stat().st_mode) == 0o600
    assert stat.S_IMODE(script.parent.stat().st_mode) == 0o700
    assert TOKEN not in script.read_text()
    # Slurm's own copy of the script holds no token either
    kept = subprocess.run(["scontrol", "write", "batch_script", sub["job_id"], "-"],
                          capture_output=True, text=True)
    assert kept.returncode == 0 and kept.stdout == script.read_text()
    rows = wait_tasks(sub["job_id"], ("PENDING",), count=2)
    assert sorted(r["task_id"] for r in rows) == [0, 1]
    assert {r["reason"] for r in rows} == {"JobHeldUser"}
    assert all(r["array_job_id"] == sub["job_id"] for r in rows)
    # a typo names nothing; a task, then the whole array
    p = wetdem("slurm", "cancel", "--job-name", NAME, "999999")
    assert p.returncode == 4 and "no pending or running" in p.stderr
    assert wetdem("slurm", "cancel", "12x").returncode == 2
    p = wetdem("slurm", "cancel", "--job-name", NAME, f"{sub['job_id']}_1")
    assert p.returncode == 0 and "cancelled 1 task(s)" in p.stdout, p.stderr
    p = wetdem("slurm", "cancel", "--job-name", NAME)
    assert p.returncode == 0 and "cancelled 1 task(s)" in p.stdout, p.stderr
    wait_tasks(sub["job_id"], ("CANCELLED",))  # (a pending task cancelled leaves no row)
    p = wetdem("slurm", "ls", "--job-name", NAME)  # the table, piped: tab-separated
    assert p.returncode == 0 and p.stdout.splitlines()[0].split("\t")[:2] == ["job", "state"]
    lines = [line.split("\t") for line in p.stdout.splitlines()[1:]]
    assert lines and all(f[0].split("_")[0] == sub["job_id"] and f[1] == "CANCELLED"
                         for f in lines), p.stdout


def test_an_array_of_two_workers_runs_a_sweep_to_the_end(service, tmp_path):
    body = {"name": "slurm", "base": tiny_spec(1), "grid": {"specimen.seed": [1, 2, 3]}}
    sweep = service.post("/v1/sweeps", body).json()
    t0 = time.time()
    sub = submit(service, tmp_path, "--workers", "2", "--cpus-per-task", "1",
                 "--time", "00:10:00")
    running = wait_tasks(sub["job_id"], ("RUNNING", "COMPLETED"), timeout=30, count=2)
    assert time.time() - t0 < 30 and len(running) == 2  # both tasks start within seconds
    done = service.wait_sweep(sweep["id"], timeout=300)
    assert done["state"] == "succeeded" and done["counts"]["succeeded"] == 3
    for jid in sweep["job_ids"]:
        assert service.get(f"/v1/jobs/{jid}/results").status_code == 200
        assert service.get(f"/v1/jobs/{jid}/hdf5").status_code == 200
    # --burst: the queue is empty, so both tasks end, and end well
    rows = wait_tasks(sub["job_id"], ("COMPLETED",), timeout=60, count=2)
    assert {r["task_id"] for r in rows} == {0, 1}
    logs = sorted(Path(sub["script"]).parent.glob(f"task-{sub['job_id']}_*.out"))
    assert len(logs) == 2


def test_a_task_cancelled_mid_job_hands_it_to_the_other_task_which_resumes_it(
        service, tmp_path):
    spec = medium_spec(seed=11, checkpoint_every_s=0.3)
    jid = service.post("/v1/jobs", {"spec": spec}).json()["id"]
    sub = submit(service, tmp_path, "--workers", "2", "--cpus-per-task", "1",
                 "--time", "00:10:00", "--no-burst")
    ckpt = service.data_dir / "checkpoints" / f"{jid}.ckpt"
    deadline = time.time() + 180
    while not (ckpt.exists() and service.get(f"/v1/jobs/{jid}").json()["progress"] > 0.3):
        assert time.time() < deadline, "the job never got going"
        time.sleep(0.1)
    job = service.get(f"/v1/jobs/{jid}").json()
    at_cancel = job["progress"]
    first = next(e["actor"] for e in job["events"] if e["event"] == "claimed")
    victim = slurm_job_of(int(first.rsplit(":", 1)[1]))
    # the task's worker got the worker token and none of the shell's other secrets
    env = environ_of(int(first.rsplit(":", 1)[1]))
    assert env["WETDEM_WORKER_TOKEN"] == TOKEN and env["WETDEM_URL"] == service.url
    assert not set(SHELL_SECRETS) & set(env), sorted(env)
    assert not any(v in "\0".join(env.values()) for v in SHELL_SECRETS.values())
    task = next(r for r in ls(sub["job_id"]) if r["raw_job_id"] == victim)
    p = wetdem("slurm", "cancel", "--job-name", NAME, task["job_id"])
    assert p.returncode == 0, p.stderr
    # the job goes back to the queue and the other task takes it
    seen = []
    deadline = time.time() + 240
    while True:
        job = service.get(f"/v1/jobs/{jid}").json()
        claims = [e for e in job["events"] if e["event"] == "claimed"]
        if len(claims) == 2 and job["progress"] > 0 and job["state"] == "running":
            seen.append(job["progress"])
        if job["state"] in ("succeeded", "failed", "cancelled"):
            break
        assert time.time() < deadline, f"job still {job['state']}"
        time.sleep(0.05)
    assert job["state"] == "succeeded", job["error"]
    kinds = [e["event"] for e in job["events"]]
    assert kinds.count("claimed") == 2 and "released" in kinds
    assert claims[1]["actor"] != first
    assert slurm_job_of_actor(claims[1]["actor"], sub["job_id"]) != task["job_id"]
    # resumed, not restarted: after the second claim no progress report fell back
    # towards 0 (a fresh start would climb from there again, over several heartbeats)
    assert seen and min(seen) >= 0.5 * at_cancel, (sorted(set(seen))[:5], at_cancel)
    resumed = service.get(f"/v1/jobs/{jid}/results").json()
    direct = engine.run(spec, tmp_path / "direct.h5")
    resumed.pop("timing"), direct.pop("timing")
    assert resumed == json.loads(json.dumps(direct))
    rows = {r["job_id"]: r["state"] for r in ls(sub["job_id"])}
    assert rows[task["job_id"]] == "CANCELLED"
    p = wetdem("slurm", "cancel", "--job-name", NAME, sub["job_id"])  # the other, idle
    assert p.returncode == 0 and "cancelled 1 task(s)" in p.stdout, p.stderr
    wait_tasks(sub["job_id"], ("CANCELLED",), count=2)


def slurm_job_of_actor(actor, array):
    """The array task (12_1) whose worker is actor (host:pid); the task may be gone."""
    try:
        raw = slurm_job_of(int(actor.rsplit(":", 1)[1]))
    except (OSError, StopIteration):
        return None
    return next((r["job_id"] for r in ls(array) if r["raw_job_id"] == raw), None)


@pytest.mark.slow
def test_the_walltime_stop_sends_sigterm_before_the_limit(service, tmp_path):
    # a two-minute task told to stop 45 s before its limit (Slurm may signal up to a
    # minute early, so after 15 s at the soonest): the worker gets SIGTERM and exits
    # cleanly, so the task ends COMPLETED before Slurm's TIMEOUT
    sub = submit(service, tmp_path, "--workers", "1", "--cpus-per-task", "1",
                 "--time", "00:02:00", "--stop-before", "45", "--no-burst")
    t0 = time.time()
    wait_tasks(sub["job_id"], ("RUNNING",), timeout=30, count=1)
    rows = wait_tasks(sub["job_id"], ("COMPLETED", "TIMEOUT", "FAILED"), timeout=200)
    assert rows[0]["state"] == "COMPLETED" and time.time() - t0 < 110, rows
    log = next(Path(sub["script"]).parent.glob("task-*.out")).read_text()
    assert log.count("SIGTERM: stopping the worker") == 1, log
