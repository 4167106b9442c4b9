"""`wetdem slurm autoscale`: its decision (a pure function), the service's count of the
work waiting per engine identity (GET /v1/worker/queue), and on the real single-node
Slurm (WETDEM_REQUIRE_SLURM=1 in CI): the dry run, a restart that submits nothing twice
(held tasks: they stay pending), and a live fleet that is empty while the queue is,
grows to its maximum under a sweep, survives its own restart and shrinks back to
nothing when the sweep is done. `submit`'s --mem, --account and --throttle too."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from engine.identity import ENGINE_IDENTITY
from service.cli.autoscale_plan import decide
from service.cli.slurm_script import autoscale_comment, autoscale_tag
from service_harness import ROOT, Service, tiny_spec
from test_slurm import API_TOKEN, SHELL_SECRETS, TOKEN, require_slurm

NAME = f"wetdem-as-{os.getpid()}"    # this session's tasks only
ACTIVE = ("PENDING", "RUNNING", "CONFIGURING", "COMPLETING")
BASE = ["--job-name", NAME, "--cpus-per-task", "1", "--time", "00:10:00"]


def task(n, state="RUNNING", role="burst"):
    return {"job_id": f"7_{n}", "raw_job_id": str(100 + n), "state": state, "role": role}


def work(queued=0, running=0, verifications=0):
    return {"engine": "e1", "queued": queued, "running": running,
            "verifications": verifications}


# ------------------------------------------------------------------ the decision

def test_the_decision_follows_the_queue_within_its_bounds():
    limits = dict(cpus_per_task=2, max_workers=4, min_workers=0)
    # idle: nothing
    d = decide(work(), [], **limits)
    assert (d.needed, d.wanted, d.submit_burst, d.submit_floor, d.cancel) == (0, 0, 0, 0, [])
    assert d.action() == "nothing"
    # 5 queued jobs, 2 per task: 3 tasks
    d = decide(work(queued=5), [], **limits)
    assert (d.needed, d.wanted, d.submit_burst) == (3, 3, 3)
    assert d.why == ("5 queued + 0 running job(s) of engine e1, 2 at once per task: 3 "
                     "task(s) needed, 3 wanted (min 0, max 4); 0 active (0 pending)")
    # 100 queued: never past the maximum, counting the tasks it has (pending ones too)
    d = decide(work(queued=100), [task(0), task(1, "PENDING")], **limits)
    assert (d.needed, d.wanted, d.submit_burst, d.cancel) == (50, 4, 2, [])
    d = decide(work(queued=100), [task(k) for k in range(4)], **limits)
    assert d.action() == "nothing"
    # drained while two of its tasks still run jobs and one is pending: the pending one
    # goes, the running ones end by themselves
    tasks = [task(0), task(1), task(2, "PENDING")]
    d = decide(work(running=3), tasks, **limits)
    assert (d.held, d.needed, d.submit_burst, d.cancel) == (3, 2, 0, ["7_2"])
    # running jobs on workers it did not start need none of its tasks
    d = decide(work(queued=0, running=6), [], **limits)
    assert (d.held, d.needed, d.submit_burst) == (0, 0, 0)
    assert "6 running job(s) (0 on its tasks)" in d.why
    # waiting stage verifications are work too
    assert decide(work(verifications=1), [], **limits).submit_burst == 1


def test_the_floor_stays_and_a_lower_maximum_after_a_restart_is_honoured():
    limits = dict(cpus_per_task=1, max_workers=3, min_workers=1)
    d = decide(work(), [], **limits)
    assert (d.submit_floor, d.submit_burst) == (1, 0)
    d = decide(work(queued=5), [task(0, role="floor")], **limits)
    assert (d.wanted, d.submit_floor, d.submit_burst) == (3, 0, 2)
    # drained: back to the floor (the pending burst task is cancelled)
    tasks = [task(0, role="floor"), task(1), task(2, "PENDING")]
    d = decide(work(running=1), tasks, **limits)
    assert d.cancel == ["7_2"] and d.submit_floor == d.submit_burst == 0
    # restarted with --max-workers 2 --min-workers 0 over 4 running tasks: the newest go
    tasks = [task(0, role="floor"), task(1), task(2), task(3)]
    d = decide(work(queued=10, running=4), tasks, cpus_per_task=1, max_workers=2,
               min_workers=0)
    assert d.cancel == ["7_0", "7_3"]      # the floor task, then the newest burst task


def test_the_tag_in_the_comment_round_trips_and_names_nothing_else():
    c = autoscale_comment("0.1.0+ab", "floor", "3 queued | 0 running")
    assert c == "wetdem-autoscale engine=0.1.0+ab role=floor: 3 queued / 0 running"
    assert autoscale_tag(c) == {"engine": "0.1.0+ab", "role": "floor",
                                "why": "3 queued / 0 running"}
    assert autoscale_tag("my own comment") is None and autoscale_tag("") is None
    assert autoscale_tag("wetdem-autoscale engine=x role=big: y") is None


# ------------------------------------------------------------------ against a service

@pytest.fixture(scope="module")
def slurm():
    require_slurm()
    yield
    subprocess.run(["scancel", f"--name={NAME}"], capture_output=True)


def start_service(tmp_path, **env):
    svc = Service(tmp_path / "service", env={"WETDEM_WORKER_TOKEN": TOKEN, **env})
    svc.data_dir.mkdir()
    return svc.start()


@pytest.fixture
def service(tmp_path, slurm):
    svc = start_service(tmp_path)
    yield svc
    subprocess.run(["scancel", f"--name={NAME}"], capture_output=True)
    svc.stop()


def shell(service):
    """The submitting shell: URL and worker token, and secrets the tasks must not get."""
    env = {k: v for k, v in service.env.items()
           if k not in ("WETDEM_DATABASE_URL", "WETDEM_API_TOKEN", "WETDEM_DATA_DIR",
                        "WETDEM_ENGINE_IDENTITY")}
    env.update(WETDEM_URL=service.url, WETDEM_WORKER_TOKEN=TOKEN, **SHELL_SECRETS)
    return env


def wetdem(*args, env, timeout=120):
    return subprocess.run([sys.executable, "-m", "service.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def autoscale(service, tmp_path, *args):
    return wetdem("slurm", "autoscale", *BASE, "--dir", str(tmp_path / "slurm"), *args,
                  env=shell(service))


def rows():
    p = subprocess.run([sys.executable, "-m", "service.cli", "slurm", "ls", "--job-name",
                        NAME, "--json"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout) if p.stdout.strip() else []


def active():
    return [r for r in rows() if r["state"] in ACTIVE]


def sweep(service, n):
    body = {"name": "as", "base": tiny_spec(1, count=20),
            "grid": {"specimen.seed": list(range(1, n + 1))}}
    return service.post("/v1/sweeps", body).json()


def test_the_service_counts_the_work_waiting_by_engine_identity(tmp_path):
    svc = start_service(tmp_path, WETDEM_ENGINE_IDENTITY="other+1")
    try:
        sweep(svc, 3)
        auth = {"Authorization": f"Bearer {TOKEN}"}
        r = svc.get("/v1/worker/queue", params={"engine": "other+1"}, headers=auth)
        assert r.status_code == 200
        assert r.json() == {"engine": "other+1", "queued": 3, "running": 0,
                            "verifications": 0, "other_engines": {}}
        r = svc.get("/v1/worker/queue", params={"engine": ENGINE_IDENTITY}, headers=auth)
        assert r.json()["queued"] == 0 and r.json()["other_engines"] == {"other+1": 3}
        assert svc.get("/v1/worker/queue", params={"engine": "x"}).status_code == 401
        assert svc.get("/v1/worker/queue", headers=auth).status_code == 422
    finally:
        svc.stop()


def test_the_dry_run_prints_the_decision_and_calls_no_sbatch(service, tmp_path):
    earlier = {r["job_id"] for r in rows()}     # ended tasks of the tests before
    sweep(service, 4)
    p = autoscale(service, tmp_path, "--max-workers", "3", "--dry-run", "--once")
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == [
        f"4 queued + 0 running job(s) of engine {ENGINE_IDENTITY}, 1 at once per task: "
        f"4 task(s) needed, 3 wanted (min 0, max 3); 0 active (0 pending)",
        "would submit 3 burst task(s)"]
    p = autoscale(service, tmp_path, "--max-workers", "3", "--min-workers", "1",
                  "--dry-run", "--once", "--json")
    d = json.loads(p.stdout)
    assert (d["submit_floor"], d["submit_burst"], d["cancel"], d["dry_run"]) == (
        1, 2, [], True)
    assert active() == [] and not (tmp_path / "slurm").exists()
    assert {r["job_id"] for r in rows()} <= earlier
    # a service that does not answer: exit 3, nothing decided
    p = autoscale(service, tmp_path, "--max-workers", "3", "--dry-run", "--once",
                  "--url", "http://127.0.0.1:9")
    assert p.returncode == 3 and "does not answer" in p.stderr and p.stdout == ""
    # bad bounds and --sbatch-args that would hide its tasks are refused
    p = autoscale(service, tmp_path, "--max-workers", "2", "--min-workers", "3", "--once")
    assert p.returncode == 2 and "--min-workers 3 is more than --max-workers 2" in p.stderr
    p = autoscale(service, tmp_path, "--max-workers", "2", "--sbatch-arg=--comment=x")
    assert p.returncode == 2 and "the autoscaler sets them" in p.stderr
    p = autoscale(service, tmp_path, "--max-workers", "2", f"--sbatch-arg=--qos={TOKEN}")
    assert p.returncode == 2 and "an --sbatch-arg holds the worker token" in p.stderr
    assert active() == [] and {r["job_id"] for r in rows()} <= earlier


def test_a_restart_submits_nothing_twice_and_a_drained_queue_cancels_pending_tasks(
        service, tmp_path):
    s = sweep(service, 4)
    hold = ("--max-workers", "3", "--once", "--sbatch-arg=--hold")   # they stay pending
    p = autoscale(service, tmp_path, *hold)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines()[1].startswith("submit 3 burst task(s) (arrays ")
    listed = active()
    assert len(listed) == 3 and {r["state"] for r in listed} == {"PENDING"}
    assert {r["autoscale"]["role"] for r in listed} == {"burst"}
    assert {r["autoscale"]["engine"] for r in listed} == {ENGINE_IDENTITY}
    assert "submitted 3 for 4 queued + 0 running job(s)" in listed[0]["autoscale"]["why"]
    # the task's comment holds no secret; `slurm ls` shows why
    assert not any(v in json.dumps(listed) for v in (TOKEN, API_TOKEN,
                                                     *SHELL_SECRETS.values()))
    table = subprocess.run([sys.executable, "-m", "service.cli", "slurm", "ls",
                            "--job-name", NAME], cwd=ROOT, capture_output=True, text=True)
    head, *lines = table.stdout.splitlines()
    assert head.split("\t")[-1] == "why" and len(lines) == 3
    assert all(line.split("\t")[-1].startswith("autoscale burst: ") for line in lines)
    # a second autoscaler (a restart) finds them in squeue: nothing more
    p = autoscale(service, tmp_path, *hold)
    assert p.stdout.splitlines() == [
        f"4 queued + 0 running job(s) of engine {ENGINE_IDENTITY}, 1 at once per task: "
        f"4 task(s) needed, 3 wanted (min 0, max 3); 3 active (3 pending)", "nothing"]
    assert len(active()) == 3
    # a floor task is one more, once
    floor = ("--max-workers", "4", "--min-workers", "1", "--once", "--sbatch-arg=--hold")
    assert autoscale(service, tmp_path, *floor).stdout.splitlines()[1].startswith(
        "submit 1 floor task(s)")
    assert autoscale(service, tmp_path, *floor).stdout.splitlines()[1] == "nothing"
    # the queue drains (the sweep is cancelled): its pending tasks go, down to the floor
    service.post(f"/v1/sweeps/{s['id']}/cancel")
    p = autoscale(service, tmp_path, *floor)
    assert re.match(r"^cancel 3 task\(s\) \(", p.stdout.splitlines()[1]), p.stdout
    left = active()
    assert [r["autoscale"]["role"] for r in left] == ["floor"], left


def test_a_live_fleet_grows_to_its_maximum_survives_a_restart_and_shrinks_to_nothing(
        service, tmp_path):
    def start():
        log = open(tmp_path / f"autoscale-{time.time():.3f}.log", "w+")
        proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "slurm", "autoscale", *BASE, "--dir",
             str(tmp_path / "slurm"), "--max-workers", "3", "--interval", "1"],
            cwd=ROOT, env=shell(service), stdout=log, stderr=subprocess.STDOUT)
        return proc, log

    earlier = {r["array_job_id"] for r in rows()}   # ended tasks of the tests before
    proc, log = start()
    try:
        time.sleep(4)                  # idle: no task
        assert active() == [] and proc.poll() is None
        assert {r["array_job_id"] for r in rows()} == earlier
        s = sweep(service, 4)
        seen, deadline = 0, time.time() + 60
        while seen < 3:
            n = len(active())
            assert n <= 3, rows()
            seen = max(seen, n)
            assert time.time() < deadline, f"the fleet never grew: {rows()}"
            time.sleep(0.3)
        # its restart: the new one finds its tasks and submits nothing while they work
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0
        proc, log2 = start()
        done = None
        while done is None:
            assert len(active()) <= 3
            state = service.get(f"/v1/sweeps/{s['id']}").json()
            if state["state"] in ("succeeded", "failed", "cancelled"):
                done = state
            assert time.time() < deadline + 240, state
            time.sleep(0.5)
        assert done["state"] == "succeeded" and done["counts"]["succeeded"] == 4
        # drained: every task ends (burst workers leave, a pending one is cancelled)
        deadline = time.time() + 90
        while active():
            assert time.time() < deadline, rows()
            time.sleep(0.5)
        arrays = {r["array_job_id"] for r in rows()} - earlier
        assert len(arrays) == 1, rows()           # one submission, never a duplicate
        time.sleep(2.5)                             # and it stays empty
        assert active() == []
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
    log.seek(0)
    first = log.read()
    log2.seek(0)
    second = log2.read()
    assert "submit 3 burst task(s)" in first and "stopped; its tasks keep running" in first
    assert "submit" not in second.split("autoscaling", 1)[1], second
    assert "3 active" in second


# ------------------------------------------------------------------ submit's new flags

def test_submit_takes_memory_an_account_and_a_throttle(service, tmp_path):
    p = wetdem("slurm", "submit", "--workers", "3", "--cpus-per-task", "1", "--time",
               "00:05:00", "--job-name", NAME, "--dir", str(tmp_path / "s"), "--mem", "1M",
               "--account", "lab", "--throttle", "1", "--json", "--sbatch-arg=--hold",
               env=shell(service))
    assert p.returncode == 0, p.stderr
    sub = json.loads(p.stdout)
    text = open(sub["script"]).read()
    assert re.findall(r"^#SBATCH (--array=\S+|--mem=\S+|--account=\S+)$", text, re.M) == [
        "--array=0-2%1", "--mem=1M", "--account=lab"]
    shown = subprocess.run(["scontrol", "show", "job", sub["job_id"]], capture_output=True,
                           text=True).stdout
    for field in ("ArrayTaskThrottle=1", "Account=lab", "MinMemoryNode=1M"):
        assert field in shown, shown
    for flag, value, message in (("--mem", "lots", "--mem 'lots': a size"),
                                 ("--account", "a b", "--account 'a b'")):
        p = wetdem("slurm", "submit", "--workers", "1", "--cpus-per-task", "1", "--time",
                   "00:05:00", flag, value, "--dry-run", env=shell(service))
        assert p.returncode == 2 and message in p.stderr, p.stderr
