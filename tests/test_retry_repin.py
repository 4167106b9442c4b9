"""A job pinned to an engine identity that no worker has: the idle worker says why, and
`wetdem retry` re-pins it to the service's identity, saying so in its events; real
service, real worker, real CLI, on SQLite and PostgreSQL."""

import subprocess
import sys

import engine
from service_harness import ROOT, Service, tiny_spec, wait_for

OLD = "0.0.1+0123456789abcdef"


def test_retry_repins_a_queued_job_no_worker_can_run(tmp_path, database_url):
    # Given a job accepted by a service of another engine identity (an older install)
    old = Service(tmp_path, env={"WETDEM_ENGINE_IDENTITY": OLD},
                  database_url=database_url).start()
    jid = old.post("/v1/jobs", {"spec": tiny_spec(61, count=20)}).json()["id"]
    assert old.get(f"/v1/jobs/{jid}").json()["engine_version"] == OLD
    old.stop()
    # When today's service and a worker of today's engine run
    svc = Service(tmp_path, database_url=database_url).start()
    try:
        svc.start_worker(concurrency=1)
        log = tmp_path / "worker-0.log"
        wait_for(lambda: log.exists() and "need another engine" in log.read_text(), 60,
                 "the idle worker did not say why")
        said = log.read_text()
        assert OLD in said and engine.ENGINE_IDENTITY in said
        assert "different numpy/numba versions" in said
        assert svc.get(f"/v1/jobs/{jid}").json()["state"] == "queued"
        # Then `wetdem retry` re-pins the queued job to the service's identity
        p = subprocess.run([sys.executable, "-m", "service.cli", "retry", jid, "--url",
                            svc.url], cwd=ROOT, env=svc.env, capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        assert f"re-pinned from engine {OLD}" in p.stdout and engine.ENGINE_IDENTITY in p.stdout
        job = svc.wait_job(jid, timeout=180)
        assert job["state"] == "succeeded" and job["engine_version"] == engine.ENGINE_IDENTITY
        events = svc.get(f"/v1/jobs/{jid}").json()["events"]
        retried = [e for e in events if e["event"] == "retried"]
        assert len(retried) == 1
        assert retried[0]["detail"]["repinned"] == {"from": OLD, "to": engine.ENGINE_IDENTITY}
        # a retry of a finished job is still refused, naming what can be retried
        r = svc.post(f"/v1/jobs/{jid}/retry")
        assert r.status_code == 409
        assert "failed, cancelled, suspect or queued" in r.json()["detail"]
    finally:
        svc.stop()
