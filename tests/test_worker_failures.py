"""Workers under failure, with real components (uvicorn, worker processes, SQLite and
PostgreSQL): uploads slowed by a real throttling proxy lose no lease (the heartbeats
have their own thread); a child killed by SIGKILL is retried with the reason named; a
413 or 422 to the final upload fails the job at once; a job process stopped by SIGTERM
checkpoints first; burst workers wait out a dead worker's lapsing lease."""

import os
import signal
import time

import pytest

from service_harness import Service, medium_spec, tiny_spec
from test_service import job_children
from throttle_proxy import ThrottleProxy

pytestmark = pytest.mark.integration
LEASE_S = 2.0


def wait_for(cond, timeout, what):
    deadline = time.time() + timeout
    while not (got := cond()):
        assert time.time() < deadline, what
        time.sleep(0.05)
    return got


def log_of(svc, k):
    return (svc.data_dir / f"worker-{k}.log").read_text(errors="replace")


def kinds(job):
    return [e["event"] for e in job["events"]]


@pytest.fixture
def make_service(tmp_path, database_url):
    made = []

    def make(**env):
        svc = Service(tmp_path, env={"WETDEM_LEASE_SECONDS": str(LEASE_S),
                                     "WETDEM_HEARTBEAT_SECONDS": "0.25",
                                     "WETDEM_SWEEPER_SECONDS": "0.25", **env},
                      database_url=database_url).start()
        made.append(svc)
        return svc

    yield make
    for svc in made:
        svc.stop()


def test_uploads_slower_than_the_lease_lose_no_lease_of_two_jobs_on_one_worker(
        make_service):
    # one upload at a time: the other job's upload is answered 429 and sent again
    service = make_service(WETDEM_MAX_CONCURRENT_UPLOADS="1")
    proxy = ThrottleProxy(service.port, rate=16_000)     # bytes/s towards the service
    try:
        ids = [service.post("/v1/jobs", {"spec": tiny_spec(60 + k, count=20),
                                         "force": True}).json()["id"] for k in range(2)]
        service.start_worker(concurrency=2, env={"WETDEM_URL": proxy.url})
        jobs = [service.wait_job(jid, timeout=240) for jid in ids]
        size, seconds = proxy.longest_upload()
    finally:
        proxy.close()
    # the uploads did take longer than the lease: a blocked heartbeat would have lost it
    assert seconds > 2 * LEASE_S and size > 30_000, (size, seconds)
    for job in jobs:
        assert job["state"] == "succeeded", job
        assert job["attempts"] == 1
        assert kinds(job).count("claimed") == 1 and "requeued" not in kinds(job), kinds(job)
    log = log_of(service, 0)
    assert "lease lost" not in log and "not ours any more" not in log
    assert "the service is busy (HTTP 429" in log


def test_a_child_killed_by_sigkill_is_retried_with_the_reason_then_finishes(make_service):
    service = make_service()
    jid = service.post("/v1/jobs", {"spec": medium_spec(seed=71)}).json()["id"]
    w = service.start_worker(concurrency=1)
    wait_for(lambda: service.get(f"/v1/jobs/{jid}").json()["progress"] > 0.05, 180,
             "the job never got going")
    (child,) = wait_for(lambda: job_children(w.pid), 30, "no job process")
    os.kill(child, signal.SIGKILL)             # as the OOM killer does
    job = service.wait_job(jid, timeout=300)
    assert job["state"] == "succeeded" and job["attempts"] == 2, job
    requeued = [e for e in job["events"] if e["event"] == "requeued"]
    assert len(requeued) == 1, kinds(job)
    assert requeued[0]["detail"]["reason"] == "killed by signal 9 — out of memory?"
    assert requeued[0]["detail"]["attempt"] == 1
    assert kinds(job).count("claimed") == 2
    assert "requeued: killed by signal 9 — out of memory?" in log_of(service, 0)
    assert w.poll() is None


@pytest.mark.parametrize("env, status", [
    ({"WETDEM_MAX_UPLOAD_BYTES": "20000"}, 413),     # the results file is larger
    ({"WETDEM_MAX_DATASET_BYTES": "64"}, 422),       # the HDF5 gate refuses it
])
def test_a_413_or_422_to_the_final_upload_fails_the_job_at_once(make_service, env, status):
    service = make_service(**env)
    jid = service.post("/v1/jobs", {"spec": tiny_spec(72, count=20),
                                    "force": True}).json()["id"]
    w = service.start_worker(concurrency=1)
    job = service.wait_job(jid, timeout=120)
    assert job["state"] == "failed" and job["attempts"] == 1, job
    assert job["error"].startswith(f"the service refused the results: HTTP {status}: "), \
        job["error"]
    assert kinds(job).count("claimed") == 1 and "requeued" not in kinds(job)
    assert w.poll() is None


def test_a_burst_worker_waits_out_a_dead_workers_lease_and_runs_its_job(make_service):
    # a lease long enough that the burst worker asks while it still runs out
    service = make_service(WETDEM_LEASE_SECONDS="12")
    jid = service.post("/v1/jobs", {"spec": medium_spec(seed=73)}).json()["id"]
    a = service.start_worker(concurrency=1)
    wait_for(lambda: service.get(f"/v1/jobs/{jid}").json()["progress"] > 0.02, 180,
             "the job never got going")
    os.killpg(a.pid, signal.SIGKILL)           # the worker and its child, no goodbye
    a.wait()
    assert service.get(f"/v1/jobs/{jid}").json()["state"] == "running"
    # the service sees the lease lapsing once the heartbeats have stopped a while
    # (3 heartbeat periods); a burst worker started before then rightly finds nothing
    from engine import ENGINE_IDENTITY
    wait_for(lambda: service.post("/v1/worker/claim", {"worker": "probe", "engine":
                                                       ENGINE_IDENTITY}).json()["lapsing"] == 1,
             30, "the dead worker's lease never showed as lapsing")
    b = service.start_worker(concurrency=1, burst=True)
    assert b.wait(300) == 0
    job = service.get(f"/v1/jobs/{jid}").json()
    assert job["state"] == "succeeded" and job["attempts"] == 2, job
    assert "lease is lapsing" in log_of(service, 1)


def test_a_burst_worker_with_nothing_to_wait_for_exits_at_once(make_service):
    service = make_service()
    started = time.monotonic()
    assert service.start_worker(concurrency=1, burst=True).wait(60) == 0
    assert time.monotonic() - started < 30
    answer = service.post("/v1/worker/claim", {"worker": "t", "engine": "e"}).json()
    assert answer["job"] is None and answer["lapsing"] == 0


@pytest.mark.parametrize("branches", [1, 3])
def test_a_job_process_checkpoints_on_sigterm_then_exits_and_resumes_to_the_same_result(
        tmp_path, branches):
    import json
    import multiprocessing

    import engine
    from engine.io.state_io import load as load_tree
    from worker.child import STOPPED, run_job

    spec = medium_spec(seed=74, checkpoint_every_s=3600.0)   # no checkpoint by the clock
    out, ckpt = tmp_path / "r.h5", tmp_path / "r.ckpt"
    ctx = multiprocessing.get_context("spawn")
    pipe, child_end = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=run_job, args=(json.dumps(spec), str(out), str(ckpt),
                                             child_end, os.getpid(), 0),
                       kwargs={"branch_workers": branches})
    proc.start()
    child_end.close()
    first, msg = None, None
    while True:                        # to the middle of the compression ramp
        assert pipe.poll(180), "no progress from the job process"
        msg = pipe.recv()
        assert msg[0] == "progress", msg
        first = first or time.monotonic()
        if msg[1] > 0.15 and "MPa" in msg[2]:
            break
    stopped = time.monotonic()
    proc.terminate()                   # SIGTERM, as a batch system's wall-time stop
    proc.join(60)
    assert proc.exitcode == 0
    msgs = []
    try:
        while pipe.poll(0):
            msgs.append(pipe.recv())
    except EOFError:          # the child's end is closed: everything is read
        pass
    assert msgs[-1] == ("interrupted", STOPPED)
    assert not out.exists()
    tree = load_tree(str(ckpt))
    # written after the signal: the run lost at most the check interval it was in
    assert tree["run_wall_seconds"] >= stopped - first - 0.5, \
        (tree["run_wall_seconds"], stopped - first)
    resumed = engine.run(spec, tmp_path / "resumed.h5", checkpoint=str(ckpt))
    whole = engine.run(spec, tmp_path / "whole.h5")
    assert {k: v for k, v in resumed.items() if k != "timing"} == \
        {k: v for k, v in whole.items() if k != "timing"}
    assert resumed["timing"]["steps"] == whole["timing"]["steps"]
