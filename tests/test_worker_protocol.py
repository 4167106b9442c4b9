"""The worker protocol (/v1/worker/): tokens, lease fencing, streamed files with their
SHA-256, engine identity, the start-up grace — and real workers, each with its own data
directory and only WETDEM_URL (+ the worker token): a sweep on two of them, a worker
killed after its first checkpoint upload, one stopped past its lease, a service restart,
a worker clock 60 s off, a worker of another engine. On SQLite and PostgreSQL."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import engine
from engine.io.state_io import save_atomic
from service.http.security import InsecureBind, check_tokens
from service.settings import Settings
from service.client.worker import LeaseLost, WorkerClient
from service_harness import ROOT, Service, medium_spec, tiny_spec, wait_for
from test_service import job_children

WORKER_TOKEN = "worker-secret-" + "x" * 20
API_TOKEN = "api-secret-" + "y" * 20


def without_timing(summary):
    return {k: v for k, v in json.loads(json.dumps(summary)).items() if k != "timing"}


def log_of(svc, k):
    return (svc.data_dir / f"worker-{k}.log").read_text(errors="replace")


@pytest.fixture
def service(tmp_path, database_url):
    svc = Service(tmp_path, env={"WETDEM_WORKER_TOKEN": WORKER_TOKEN},
                  database_url=database_url).start()
    yield svc
    svc.stop()


def client_of(svc, engine_id=engine.ENGINE_IDENTITY, token=WORKER_TOKEN, name="t"):
    return WorkerClient(svc.url, token, name, engine_id)


# ---------------------------------------------------------------- the import rule


def test_the_worker_package_imports_only_engine_the_client_and_the_settings():
    # the layout's rule: the worker imports engine, service.client and service.settings only
    code = ("import sys, worker, worker.supervisor, worker.child, worker.__main__, "
            "worker.stages\n"
            "print(','.join(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('service', 'sqlalchemy', 'alembic', 'fastapi', 'uvicorn', 'psycopg'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    loaded = set(filter(None, out.stdout.strip().split(",")))
    allowed = {"service", "service.settings", "service.client"}
    bad = sorted(m for m in loaded
                 if m not in allowed and not m.startswith("service.client."))
    assert bad == [], f"the worker imports {bad}"
    assert "service.client.worker" in loaded   # the check sees the worker's own client


# ---------------------------------------------------------------- tokens


def test_bind_rules_for_the_worker_token():
    with pytest.raises(InsecureBind, match="WETDEM_WORKER_TOKEN"):
        check_tokens("0.0.0.0", API_TOKEN, None)
    with pytest.raises(InsecureBind, match="must differ"):
        check_tokens("0.0.0.0", API_TOKEN, API_TOKEN)
    check_tokens("0.0.0.0", API_TOKEN, WORKER_TOKEN)
    check_tokens("127.0.0.1", None, None)     # loopback: the worker routes are open
    for blank in ("", "  "):
        with pytest.raises(ValueError, match="WETDEM_WORKER_TOKEN is blank"):
            Settings(worker_token=blank)


def test_serve_on_a_public_address_refuses_to_start_without_a_worker_token(tmp_path):
    env = dict(os.environ, WETDEM_DATA_DIR=str(tmp_path), WETDEM_API_TOKEN=API_TOKEN)
    env.pop("WETDEM_WORKER_TOKEN", None)
    r = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--host", "0.0.0.0",
                        "--port", "0"], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode != 0 and "WETDEM_WORKER_TOKEN" in (r.stderr + r.stdout)


def test_the_worker_token_opens_only_the_worker_routes(tmp_path):
    svc = Service(tmp_path, env={"WETDEM_WORKER_TOKEN": WORKER_TOKEN,
                                 "WETDEM_API_TOKEN": API_TOKEN}).start()
    try:
        bearer = lambda t: {"authorization": f"Bearer {t}"}  # noqa: E731
        claim = {"worker": "w", "engine": "e"}
        assert svc.post("/v1/worker/claim", claim).status_code == 401
        r = svc.post("/v1/worker/claim", claim, headers=bearer(API_TOKEN))
        assert r.status_code == 401 and "worker token" in r.json()["detail"]
        r = svc.post("/v1/worker/claim", claim, headers=bearer(WORKER_TOKEN))
        assert r.status_code == 200 and r.json()["job"] is None
        # the worker token opens nothing else
        for path in ("/v1/jobs", "/v1/sweeps", "/metrics", "/"):
            r = svc.get(path, headers=bearer(WORKER_TOKEN))
            assert r.status_code == 403, path
        assert svc.get("/v1/jobs", headers=bearer(API_TOKEN)).status_code == 200
        assert svc.get("/healthz").status_code == 200
    finally:
        svc.stop()


# ---------------------------------------------------------------- the routes


def test_routes_are_fenced_by_the_lease_and_check_every_upload(service, tmp_path):
    # the results file first: the lease (4 s, no heartbeats here) must outlast the test
    out = tmp_path / "r.h5"
    summary = engine.run(tiny_spec(3), out)
    jid = service.post("/v1/jobs", {"spec": tiny_spec(3)}).json()["id"]
    c = client_of(service)
    answer = c.claim()
    job = answer["job"]
    assert job["id"] == jid and job["checkpoint"] is None
    assert answer["lease_seconds"] == 4.0 and answer["heartbeat_seconds"] == 0.5
    assert answer["checkpoint_upload_s"] == 0.0      # the harness's service setting
    tok = job["lease_token"]
    # a wrong lease changes nothing
    for call in (lambda: c.heartbeat(jid, "bad", 0.5),
                 lambda: c.fail(jid, "bad", "boom"),
                 lambda: c.release(jid, "bad", "why")):
        with pytest.raises(LeaseLost):
            call()
    ckpt = tmp_path / "c.ckpt"     # the service keeps only the job's own checkpoint
    save_atomic(ckpt, {"spec": "{}", "spec_hash": job["spec_hash"], "job": jid,
                       "pad": np.frombuffer(os.urandom(300_000), dtype=np.uint8)})
    with pytest.raises(LeaseLost):
        c.put_checkpoint(jid, "bad", ckpt)
    assert not (service.data_dir / "checkpoints" / f"{jid}.ckpt").exists()
    # a body that is not what its SHA-256 says is refused and not stored
    headers = {"x-wetdem-lease": tok, "x-wetdem-sha256": "0" * 64,
               "authorization": f"Bearer {WORKER_TOKEN}"}
    r = service.client.put(f"/v1/worker/jobs/{jid}/checkpoint", content=b"abc",
                           headers=headers)
    assert r.status_code == 422 and "x-wetdem-sha256" in r.text
    r = service.client.put(f"/v1/worker/jobs/{jid}/checkpoint", content=b"abc",
                           headers={**headers, "x-wetdem-sha256": "nothex"})
    assert r.status_code == 422
    assert not list((service.data_dir / "checkpoints").iterdir())
    # the right lease stores it, and it comes back whole
    digest = c.put_checkpoint(jid, tok, ckpt)
    assert digest == hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert c.get_checkpoint(jid, tok, tmp_path / "back.ckpt") == digest
    assert (tmp_path / "back.ckpt").read_bytes() == ckpt.read_bytes()
    with pytest.raises(LeaseLost):
        c.get_checkpoint(jid, "bad", tmp_path / "x.ckpt")
    # finish: a summary that is not a JSON object, or a results file whose SHA-256 is not
    # the one sent, is refused and nothing is recorded
    body = out.read_bytes()
    base = {"x-wetdem-lease": tok, "authorization": f"Bearer {WORKER_TOKEN}"}
    r = service.client.post(f"/v1/worker/jobs/{jid}/finish", content=b"[1]" + body,
                            headers={**base, "x-wetdem-summary-bytes": "3",
                                     "x-wetdem-sha256": hashlib.sha256(body).hexdigest()})
    assert r.status_code == 422 and "summary" in r.text
    head = json.dumps(summary).encode()
    r = service.client.post(f"/v1/worker/jobs/{jid}/finish", content=head + body + b"x",
                            headers={**base, "x-wetdem-summary-bytes": str(len(head)),
                                     "x-wetdem-sha256": hashlib.sha256(body).hexdigest()})
    assert r.status_code == 422
    assert service.get(f"/v1/jobs/{jid}").json()["state"] == "running"
    assert not (service.data_dir / "results" / f"{jid}.h5").exists()
    # the real finish: stored under the service's data dir, recorded relative to it
    c.finish(jid, tok, json.dumps(summary), out)
    got = service.get(f"/v1/jobs/{jid}").json()
    assert got["state"] == "succeeded"
    assert got["result_checksum"] == hashlib.sha256(body).hexdigest()
    assert (service.data_dir / "results" / f"{jid}.h5").read_bytes() == body
    assert not (service.data_dir / "checkpoints" / f"{jid}.ckpt").exists()
    assert service.get(f"/v1/jobs/{jid}/hdf5").content == body
    # the old lease is dead now
    with pytest.raises(LeaseLost):
        c.finish(jid, tok, json.dumps(summary), out)
    c.close()


def test_a_worker_of_another_engine_claims_nothing_and_is_told_why(service):
    jid = service.post("/v1/jobs", {"spec": tiny_spec(4)}).json()["id"]
    other = client_of(service, "0.0.0+other", name="old-worker")
    answer = other.claim()
    assert answer["job"] is None
    assert "need another engine" in answer["idle"] and "0.0.0+other" in answer["idle"]
    assert engine.ENGINE_IDENTITY in answer["idle"]
    assert "different numpy/numba versions" in answer["idle"]   # the likely causes
    assert service.get(f"/v1/jobs/{jid}").json()["state"] == "queued"
    text = service.get("/metrics").text
    assert 'wetdem_workers_seen{engine="0.0.0+other"} 1.0' in text
    assert 'wetdem_workers_idle{engine="0.0.0+other"} 1.0' in text
    mine = client_of(service, name="new-worker")
    assert mine.claim()["job"]["id"] == jid
    text = service.get("/metrics").text
    assert f'wetdem_running_jobs_by_engine{{engine="{engine.ENGINE_IDENTITY}"}} 1.0' in text
    other.close()
    mine.close()


def test_after_a_restart_no_lease_is_taken_over_for_one_lease_period(service):
    jid = service.post("/v1/jobs", {"spec": tiny_spec(6)}).json()["id"]
    a, b = client_of(service, name="a"), client_of(service, name="b")
    tok = a.claim()["job"]["lease_token"]
    service.stop_server()
    time.sleep(5.0)                     # longer than the 4 s lease
    service.start()
    assert b.claim()["job"] is None     # within the grace period: not taken over
    a.heartbeat(jid, tok, 0.2)          # and the worker that outlived the restart keeps it
    assert service.get(f"/v1/jobs/{jid}").json()["state"] == "running"
    for _ in range(5):                  # past the grace period, renewed by heartbeats
        time.sleep(1.0)
        a.heartbeat(jid, tok, 0.3)
    assert b.claim()["job"] is None
    time.sleep(5.0)                     # and once they stop, it is taken over
    assert b.claim()["job"]["id"] == jid
    a.close()
    b.close()


# ---------------------------------------------------------------- real workers


def test_a_sweep_on_two_workers_with_their_own_data_dirs(service):
    service.start_worker(concurrency=1)
    service.start_worker(concurrency=1)
    body = {"name": "remote", "base": tiny_spec(1, count=20),
            "grid": {"specimen.seed": [11, 12, 13, 14]}}
    sweep = service.post("/v1/sweeps", body).json()
    done = service.wait_sweep(sweep["id"], timeout=300)
    assert done["state"] == "succeeded"
    owners = set()
    for jid in sweep["job_ids"]:
        job = service.get(f"/v1/jobs/{jid}").json()
        owners.add(next(e["actor"] for e in job["events"] if e["event"] == "claimed"))
        h5 = service.get(f"/v1/jobs/{jid}/hdf5")
        assert h5.status_code == 200
        assert hashlib.sha256(h5.content).hexdigest() == job["result_checksum"]
        for kind in ("", "/void-ratio", "/stress-path", "/k0", "/gsd", "/fractal",
                     "/fabric"):
            assert service.get(f"/v1/jobs/{jid}/results{kind}").status_code == 200, kind
        names = service.get(f"/v1/jobs/{jid}/plots").json()["plots"]
        png = service.get(f"/v1/jobs/{jid}/plots/{names[0]}.png")
        assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
    assert len(owners) == 2
    # nothing stays in the workers' own directories
    for k in (0, 1):
        assert not list((service.worker_dir(k) / "results").iterdir())
    files = [service.data_dir / "results" / f"{j}.h5" for j in sweep["job_ids"]]
    assert all(f.exists() for f in files)
    trend = service.get(f"/v1/sweeps/{sweep['id']}/plots/trend_delta_e.png")
    assert trend.status_code == 200
    checksums = {service.get(f"/v1/jobs/{j}").json()["result_checksum"]
                 for j in sweep["job_ids"]}
    caches = [service.data_dir / "plots" / c for c in checksums]
    caches.append(service.data_dir / "plots" / "sweeps" / sweep["id"])
    assert all(c.is_dir() and any(c.iterdir()) for c in caches)
    assert service.client.delete(f"/v1/sweeps/{sweep['id']}").status_code == 204
    assert not any(f.exists() for f in files)
    assert not any(c.exists() for c in caches)   # its figures go with it
    assert service.get(f"/v1/jobs/{sweep['job_ids'][0]}").status_code == 404


def test_a_killed_worker_is_resumed_elsewhere_from_its_uploaded_checkpoint(service,
                                                                          tmp_path):
    spec = medium_spec(seed=17, checkpoint_every_s=0.5)
    jid = service.post("/v1/jobs", {"spec": spec}).json()["id"]
    # the worker's own setting would send no checkpoint for an hour: the service's (0)
    # is the one it follows, told with the claim
    a = service.start_worker(concurrency=1, env={"WETDEM_CHECKPOINT_UPLOAD_S": "3600"})
    ckpt = service.data_dir / "checkpoints" / f"{jid}.ckpt"
    wait_for(ckpt.exists, 180, "worker A never uploaded a checkpoint")
    a.send_signal(signal.SIGKILL)
    a.wait()
    stored = hashlib.sha256(ckpt.read_bytes()).hexdigest()
    service.start_worker(concurrency=1)
    job = service.wait_job(jid, timeout=240)
    assert job["state"] == "succeeded" and job["attempts"] == 2
    events = service.get(f"/v1/jobs/{jid}").json()["events"]
    resumed = [e for e in events if e["event"] == "resuming"]
    assert len(resumed) == 1 and resumed[0]["detail"]["sha256"] == stored
    assert "resuming from the service's checkpoint" in log_of(service, 1)
    got = service.get(f"/v1/jobs/{jid}/results").json()
    assert without_timing(got) == without_timing(engine.run(spec, tmp_path / "d.h5"))


def test_a_worker_stopped_past_its_lease_cannot_overwrite_the_result(service):
    spec = medium_spec(seed=19, checkpoint_every_s=0.5)
    jid = service.post("/v1/jobs", {"spec": spec}).json()["id"]
    a = service.start_worker(concurrency=1)
    wait_for(lambda: service.get(f"/v1/jobs/{jid}").json()["progress"] > 0.1, 180,
             "the job never got going")
    a.send_signal(signal.SIGSTOP)      # the supervisor; its child computes on
    try:
        b = service.start_worker(concurrency=1)
        job = service.wait_job(jid, timeout=300)
        assert job["state"] == "succeeded"
        before = service.get(f"/v1/jobs/{jid}").json()
        h5 = service.get(f"/v1/jobs/{jid}/hdf5").content
    finally:
        a.send_signal(signal.SIGCONT)
    wait_for(lambda: "refused: the job is not ours any more" in log_of(service, 0)
             or "lease lost" in log_of(service, 0), 120, "A never heard it lost the lease")
    wait_for(lambda: not job_children(a.pid), 30, "A's child outlived the lost lease")
    time.sleep(1.0)
    after = service.get(f"/v1/jobs/{jid}").json()
    assert after["result_checksum"] == before["result_checksum"]
    assert after["finished_at"] == before["finished_at"]
    assert [e for e in after["events"] if e["event"] == "succeeded"] == \
        [e for e in before["events"] if e["event"] == "succeeded"]
    assert service.get(f"/v1/jobs/{jid}/hdf5").content == h5
    assert a.poll() is None and b.poll() is None


def test_a_service_restart_mid_job_ends_no_worker_and_runs_no_job_twice(service):
    ids = [service.post("/v1/jobs", {"spec": medium_spec(seed=30 + k)}).json()["id"]
           for k in range(2)]
    workers = [service.start_worker(concurrency=1) for _ in range(2)]
    wait_for(lambda: all(service.get(f"/v1/jobs/{j}").json()["progress"] > 0.1
                         for j in ids), 180, "the jobs never got going")
    service.stop_server()
    time.sleep(6.0)                    # longer than the lease: the workers keep computing
    assert all(w.poll() is None for w in workers)
    service.start()
    for jid in ids:
        job = service.wait_job(jid, timeout=300)
        assert job["state"] == "succeeded" and job["attempts"] == 1, job
        kinds = [e["event"] for e in job["events"]]
        assert kinds.count("claimed") == 1 and kinds.count("succeeded") == 1, kinds
    assert all(w.poll() is None for w in workers)
    assert any("service unavailable" in log_of(service, k) for k in (0, 1))


def faketime_or_skip():
    path = shutil.which("faketime")
    if path is None:
        if os.environ.get("WETDEM_REQUIRE_FAKETIME") == "1":
            raise AssertionError("faketime is not installed")
        pytest.skip("faketime is not installed")
    return path


@pytest.mark.parametrize("offset", ["-60s", "+60s"])
def test_a_worker_clock_60_s_off_changes_nothing(service, offset):
    prefix = (faketime_or_skip(), "-f", offset)
    ids = [service.post("/v1/jobs", {"spec": tiny_spec(40 + k, count=20)}).json()["id"]
           for k in range(2)]
    w = service.start_worker(concurrency=1, prefix=prefix)
    for jid in ids:
        job = service.wait_job(jid, timeout=240)
        assert job["state"] == "succeeded" and job["attempts"] == 1
    assert w.poll() is None


def test_a_worker_of_another_engine_identity_runs_nothing(service):
    jid = service.post("/v1/jobs", {"spec": tiny_spec(50, count=20)}).json()["id"]
    service.start_worker(concurrency=1, env={"WETDEM_ENGINE_IDENTITY": "0.0.1+elsewhere"})
    wait_for(lambda: "need another engine" in log_of(service, 0), 60, "no idle reason")
    time.sleep(2.0)
    assert service.get(f"/v1/jobs/{jid}").json()["state"] == "queued"
    assert "0.0.1+elsewhere" in service.get("/metrics").text
    service.start_worker(concurrency=1)
    assert service.wait_job(jid, timeout=120)["state"] == "succeeded"
