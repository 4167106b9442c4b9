"""Faults survived: unreadable checkpoints, database outages, disk errors, cancel then
retry, the wall-time limit and niced children — on the engine and with real components
(uvicorn, worker processes, a SQLite file)."""

import json
import os

import pytest

import engine
from engine.protocol.stages import Interrupted
from service_harness import medium_spec, tiny_spec, wait_for


def interrupted_checkpoint(spec, path, tmp_path):
    """A real checkpoint of `spec`: the run stopped once its first checkpoint is saved."""

    def stop(fraction, phase, message):
        if os.path.exists(path):
            raise Interrupted("stop")

    with pytest.raises(Interrupted):
        engine.run(spec, tmp_path / "stopped.h5", progress=stop, checkpoint=path)
    assert os.path.getsize(path) > 1000


def corrupt(path, how, spec, tmp_path):
    if how == "garbage":
        path.write_bytes(os.urandom(5000))
    elif how == "empty":
        path.write_bytes(b"")
    else:  # truncated: a real checkpoint cut in half
        interrupted_checkpoint(spec, str(path), tmp_path)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    return path.read_bytes()


def without_timing(summary):
    return {k: v for k, v in json.loads(json.dumps(summary)).items() if k != "timing"}


@pytest.mark.parametrize("how", ["garbage", "empty", "truncated"])
def test_an_unreadable_checkpoint_is_set_aside_and_the_run_starts_over(tmp_path, how):
    spec = medium_spec(seed=4, checkpoint_every_s=0.2)
    ckpt = tmp_path / "run.ckpt"
    damaged = corrupt(ckpt, how, spec, tmp_path)
    events, phases = [], []
    summary = engine.run(spec, tmp_path / "out.h5", checkpoint=str(ckpt),
                         on_event=lambda *e: events.append(e),
                         progress=lambda f, p, m: phases.append((p, m)))
    # Then the file is kept aside, the event names it, and the run equals a fresh one
    aside = tmp_path / "run.ckpt.corrupt"
    assert aside.read_bytes() == damaged and not ckpt.exists()
    assert [e[0] for e in events] == ["checkpoint_corrupt"]
    assert events[0][1]["moved_to"] == str(aside) and events[0][1]["path"] == str(ckpt)
    assert phases[0][0] == "checkpoint" and "starting from the beginning" in phases[0][1]
    direct = engine.run(spec, tmp_path / "direct.h5")
    assert without_timing(summary) == without_timing(direct)


@pytest.mark.parametrize("whose", ["another spec", "another job"])
def test_a_checkpoint_of_another_spec_or_job_is_set_aside_and_the_run_starts_over(
        tmp_path, whose):
    ckpt = tmp_path / "run.ckpt"
    interrupted_checkpoint(medium_spec(seed=4), str(ckpt), tmp_path)
    theirs = ckpt.read_bytes()
    spec, job = (medium_spec(seed=5), None) if whose == "another spec" else \
        (medium_spec(seed=4), "jmine")
    events, phases = [], []
    summary = engine.run(spec, tmp_path / "out.h5", checkpoint=str(ckpt), job_id=job,
                         on_event=lambda *e: events.append(e),
                         progress=lambda f, p, m: phases.append((p, m)))
    aside = tmp_path / "run.ckpt.other-spec"
    assert aside.read_bytes() == theirs and not ckpt.exists()
    assert not (tmp_path / "run.ckpt.corrupt").exists()
    assert [e[0] for e in events] == ["checkpoint_other_spec"]
    assert events[0][1]["moved_to"] == str(aside)
    assert ("another spec" if job is None else "carries no job, not jmine") in \
        events[0][1]["error"]
    assert phases[0][0] == "checkpoint" and "another spec or job" in phases[0][1]
    assert summary["timing"]["steps_computed"] == summary["timing"]["steps"]
    assert without_timing(summary) == without_timing(engine.run(spec, tmp_path / "d.h5"))


def test_a_checkpoint_carries_its_job_and_spec_hash_and_resumes_only_its_own(tmp_path):
    from engine.io.spec import load_spec, spec_hash
    from engine.io.state_io import checkpoint_identity

    spec, ckpt = medium_spec(seed=4), tmp_path / "run.ckpt"

    def stop(fraction, phase, message):
        if ckpt.exists():
            raise Interrupted("stop")

    with pytest.raises(Interrupted):
        engine.run(spec, tmp_path / "x.h5", progress=stop, checkpoint=str(ckpt),
                   job_id="jabc")
    tree = checkpoint_identity(ckpt)
    assert tree["job"] == "jabc" and tree["spec_hash"] == spec_hash(load_spec(spec))
    mine = ckpt.read_bytes()
    direct = without_timing(engine.run(spec, tmp_path / "d.h5"))
    events = []
    other = engine.run(spec, tmp_path / "o.h5", checkpoint=str(ckpt), job_id="jzzz",
                       on_event=lambda *e: events.append(e))
    assert [e[0] for e in events] == ["checkpoint_other_spec"]
    assert "belongs to job jabc, not jzzz" in events[0][1]["error"]
    assert without_timing(other) == direct
    ckpt.write_bytes(mine)
    events, phases = [], []
    resumed = engine.run(spec, tmp_path / "r.h5", checkpoint=str(ckpt), job_id="jabc",
                         on_event=lambda *e: events.append(e),
                         progress=lambda f, p, m: phases.append(p))
    assert events == [] and "checkpoint" not in phases and not ckpt.exists()
    assert without_timing(resumed) == direct


# ---------------------------------------------------------------- with real components

import signal  # noqa: E402
import sqlite3  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from datetime import datetime  # noqa: E402
from pathlib import Path  # noqa: E402

from service_harness import Service  # noqa: E402
from test_service import alive, job_children  # noqa: E402


def long_spec(seed):
    """About 10 s alone here: long enough to hit a running job with a fault."""
    spec = medium_spec(seed)
    spec["specimen"].update(count=300, width_mm=80.0)
    spec["protocol"]["wet_at_mpa"] = [0.2, 0.4, 0.6, 0.8]
    return spec


def new_service(data, env=None):
    data.mkdir(parents=True, exist_ok=True)
    return Service(data, env=env)


@pytest.fixture
def service(tmp_path):
    svc = new_service(tmp_path / "data").start()
    yield svc
    svc.stop()


def events_of(service, jid):
    return service.get(f"/v1/jobs/{jid}").json()["events"]


def worker_log(service, k=0):
    return (service.data_dir / f"worker-{k}.log").read_text()


@pytest.mark.integration
def test_jobs_with_unreadable_checkpoints_restart_and_equal_uninterrupted_runs(service,
                                                                             tmp_path):
    # Given three queued jobs whose checkpoints are garbage, empty and truncated
    specs = {how: medium_spec(seed) for how, seed in
             (("garbage", 21), ("empty", 22), ("truncated", 23))}
    jobs, damaged = {}, {}
    for how, spec in specs.items():
        jobs[how] = service.post("/v1/jobs", {"spec": spec}).json()["id"]
        ckpt = service.data_dir / "checkpoints" / f"{jobs[how]}.ckpt"
        damaged[how] = corrupt(ckpt, how, spec, tmp_path)
    # When a worker runs them
    service.start_worker(concurrency=1)
    for how, jid in jobs.items():
        job = service.wait_job(jid, timeout=180)
        # Then each succeeds, its checkpoint set aside and the event logged
        assert job["state"] == "succeeded", job["error"]
        # the worker downloaded the service's checkpoint and set it aside in its own dir
        (aside,) = (service.worker_dir(0) / "checkpoints").glob(f"{jid}-*.ckpt.corrupt")
        assert aside.read_bytes() == damaged[how]
        ev = [e for e in events_of(service, jid) if e["event"] == "checkpoint_corrupt"]
        assert len(ev) == 1 and ev[0]["detail"]["moved_to"] == str(aside.resolve())
        assert "cannot read" in ev[0]["detail"]["error"]
        got = service.get(f"/v1/jobs/{jid}/results").json()
        direct = engine.run(specs[how], tmp_path / f"direct-{how}.h5")
        assert without_timing(got) == without_timing(direct)
        assert job["attempts"] == 1


def hold_write_lock(db_path, seconds):
    """Another connection holds SQLite's write lock (BEGIN EXCLUSIVE) for `seconds`."""
    conn = sqlite3.connect(db_path, timeout=30, isolation_level=None)
    try:
        conn.execute("BEGIN EXCLUSIVE")
        time.sleep(seconds)
        conn.execute("ROLLBACK")
    finally:
        conn.close()


@pytest.mark.integration
def test_the_worker_outlives_a_locked_database_and_finishes_the_job(service, tmp_path):
    # Given a running job (lease 4 s)
    spec = long_spec(31)
    jid = service.post("/v1/jobs", {"spec": spec}).json()["id"]
    worker = service.start_worker(concurrency=1)
    wait_for(lambda: service.get(f"/v1/jobs/{jid}").json()["progress"] > 0.05, 120,
             "the job never got going")
    (child,) = job_children(worker.pid)
    db_path = service.data_dir / "wetdem.db"
    # When the service's database is locked for 2.5 s (the service's calls wait)
    hold_write_lock(db_path, 2.5)
    assert worker.poll() is None and alive(child)
    # and then for 7 s, longer than the lease
    hold_write_lock(db_path, 7.0)
    assert worker.poll() is None
    # Then the worker goes on and the job succeeds, equal to an uninterrupted run
    job = service.wait_job(jid, timeout=240)
    assert worker.poll() is None
    assert job["state"] == "succeeded", job["error"]
    got = service.get(f"/v1/jobs/{jid}/results").json()
    direct = engine.run(spec, tmp_path / "direct.h5")
    assert without_timing(got) == without_timing(direct)


def can_mount_tmpfs(where):
    where.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(where)],
                       capture_output=True, text=True)
    return r.returncode == 0, r.stderr.strip()


@pytest.mark.integration
def test_a_full_results_disk_fails_the_job_cleanly_and_the_worker_goes_on(tmp_path):
    data = tmp_path / "data"
    results = data / "worker-0" / "results"    # the worker's own disk
    ok, why = can_mount_tmpfs(results)
    if not ok:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {why}")
    svc = new_service(data)
    try:
        svc.start()
        filler = results / "filler"
        with open(filler, "wb", buffering=0) as f:  # fill the disk
            try:
                while True:
                    f.write(b"\0" * 4096)
            except OSError:
                pass
        worker = svc.start_worker(concurrency=1)
        jid = svc.post("/v1/jobs", {"spec": medium_spec(41)}).json()["id"]
        job = svc.wait_job(jid, timeout=120)
        # Then the job failed with the disk error, and nothing is left running
        assert job["state"] == "failed" and "No space left on device" in job["error"]
        assert worker.poll() is None and not job_children(worker.pid)
        filler.unlink()
        assert svc.post(f"/v1/jobs/{jid}/retry").json()["state"] == "queued"
        assert svc.wait_job(jid, timeout=120)["state"] == "succeeded"
    finally:
        svc.stop()
        subprocess.run(["umount", "-l", str(results)], check=False)


@pytest.mark.integration
def test_cancel_then_immediate_retry_never_gives_two_live_children(service):
    # Given a worker with two slots running the only job
    jid = service.post("/v1/jobs", {"spec": long_spec(51)}).json()["id"]
    worker = service.start_worker(concurrency=2)
    wait_for(lambda: job_children(worker.pid) and
             service.get(f"/v1/jobs/{jid}").json()["state"] == "running", 60, "no child")
    (old,) = job_children(worker.pid)
    # When the job is cancelled and at once retried
    assert service.post(f"/v1/jobs/{jid}/cancel").json()["state"] == "cancelled"
    assert service.post(f"/v1/jobs/{jid}/retry").json()["state"] == "queued"
    # Then no two job processes ever live at once, and a new one takes over once the
    # old one is gone
    most, new = 0, None
    deadline = time.time() + 15
    while time.time() < deadline and new is None:
        live = [p for p in job_children(worker.pid) if alive(p)]
        most = max(most, len(live))
        new = next((p for p in live if p != old), None)
        time.sleep(0.005)
    assert most == 1 and new is not None and not alive(old)
    kinds = [e["event"] for e in events_of(service, jid)]
    assert kinds[:5] == ["queued", "claimed", "cancelled", "retried", "ended"]
    assert service.get(f"/v1/jobs/{jid}").json()["state"] == "running"
    service.post(f"/v1/jobs/{jid}/cancel")


@pytest.mark.integration
def test_the_wall_time_limit_fails_a_job_counting_every_worker_it_ran_on(tmp_path):
    svc = new_service(tmp_path / "data", env={"WETDEM_JOB_WALL_SECONDS": "5"}).start()
    try:
        jid = svc.post("/v1/jobs", {"spec": long_spec(61)}).json()["id"]
        first = svc.start_worker(concurrency=1)
        wait_for(lambda: svc.get(f"/v1/jobs/{jid}").json()["state"] == "running", 60,
                 "never claimed")
        time.sleep(3.0)  # ran about 3 s there, then the worker dies
        first.send_signal(signal.SIGKILL)
        first.wait()
        wait_for(lambda: svc.get(f"/v1/jobs/{jid}").json()["state"] == "queued", 30,
                 "the sweeper never requeued the job")
        second = svc.start_worker(concurrency=1)
        job = svc.wait_job(jid, timeout=60)
        assert job["state"] == "failed"
        assert "job_wall_seconds = 5 s" in job["error"]
        assert "WETDEM_JOB_WALL_SECONDS" in job["error"]
        ev = events_of(svc, jid)
        at = lambda e: datetime.fromisoformat(e["at"]).timestamp()  # noqa: E731
        claims = [at(e) for e in ev if e["event"] == "claimed"]
        failed_at = [at(e) for e in ev if e["event"] == "failed"][-1]
        assert len(claims) == 2
        # the second worker ran it for the rest of the budget, not a whole new one
        assert failed_at - claims[1] < 4.0
        wait_for(lambda: not job_children(second.pid), 10, "the child outlived the limit")
        assert second.poll() is None
    finally:
        svc.stop()


@pytest.mark.integration
def test_job_processes_run_niced(service):
    jid = service.post("/v1/jobs", {"spec": long_spec(71)}).json()["id"]
    worker = service.start_worker(concurrency=1)
    wait_for(lambda: job_children(worker.pid), 60, "no child")
    (child,) = job_children(worker.pid)

    def nice(pid):
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16])

    # ten steps nicer than its worker, capped at 19 (a suite run under `nice` has the
    # worker at its own niceness already)
    wait_for(lambda: nice(child) == min(nice(worker.pid) + 10, 19), 10,
             "the child is not niced")
    service.post(f"/v1/jobs/{jid}/cancel")
