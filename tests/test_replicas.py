"""Service replicas: two real uvicorn processes on one PostgreSQL database and one data
directory behave as one service — a login on one is valid on the other and a logout on
one revokes it on both, a sweep submitted through one is watched through the other, and
when one is killed mid-sweep (SIGKILL, a job of its worker in flight) the sweep finishes
through the other with nothing lost. /metrics and every answer name the replica. (A
schedule firing once per tick across two processes: tests/test_schedules.py, on SQLite
and PostgreSQL.)"""

import hashlib
import os
import signal
import time

import httpx
import pytest

from conftest import postgres_database
from service.settings import Settings
from service_harness import Service, tiny_spec

pytestmark = pytest.mark.integration

API = "api-" + "6c1f" * 8
WORKER = "wt-" + "9a4e" * 8
ENV = {"WETDEM_API_TOKEN": API, "WETDEM_WORKER_TOKEN": WORKER}
BEARER = {"Authorization": f"Bearer {API}"}
FORM = {"Content-Type": "application/x-www-form-urlencoded"}


@pytest.fixture
def replicas(tmp_path):
    """Replicas a and b on one fresh PostgreSQL database and one data directory."""
    with postgres_database() as url:
        shared = tmp_path / "shared"
        shared.mkdir()
        started = []
        try:
            for name in ("a", "b"):
                svc = Service(shared, env={**ENV, "WETDEM_REPLICA_ID": name},
                              database_url=url)
                started.append(svc.start())
            yield started
        finally:
            for svc in started:
                svc.stop()


def api(svc):
    return httpx.Client(base_url=svc.url, headers=BEARER, timeout=30)


def test_each_replica_names_itself_in_metrics_and_in_every_answer(replicas):
    for svc, name in zip(replicas, "ab"):
        with api(svc) as c:
            r = c.get("/metrics")
            assert r.status_code == 200 and r.headers["x-wetdem-replica"] == name
            assert f'wetdem_replica_info{{replica="{name}"}} 1.0' in r.text
            # the database's series are the same on both
            assert "wetdem_queue_depth 0.0" in r.text
        # refused requests too (the header is added outside the token check)
        r = httpx.get(svc.url + "/v1/jobs")
        assert r.status_code == 401 and r.headers["x-wetdem-replica"] == name
        assert httpx.get(svc.url + "/healthz").headers["x-wetdem-replica"] == name
    assert Settings(replica_id=None).replica.split(":")[-1].isdigit()   # host:pid
    with pytest.raises(ValueError, match="WETDEM_REPLICA_ID"):
        Settings(replica_id="a b")


def test_a_login_on_one_replica_is_valid_on_the_other_and_a_logout_revokes_both(
        replicas):
    a, b = replicas
    r = httpx.post(a.url + "/login", content=f"token={API}".encode(), headers=FORM)
    assert r.status_code == 303
    jar = {"Cookie": f"wetdem_session={r.cookies['wetdem_session']}"}
    for svc in (a, b):
        assert httpx.get(svc.url + "/v1/jobs", headers=jar).status_code == 200
    r = httpx.post(b.url + "/logout", headers={**jar, "Origin": b.url})
    assert r.status_code == 303
    for svc in (a, b):
        assert httpx.get(svc.url + "/v1/jobs", headers=jar).status_code == 401


def test_a_sweep_survives_the_replica_its_worker_talked_to(replicas, tmp_path):
    a, b = replicas
    body = {"name": "replicas", "base": tiny_spec(1, count=20),
            "grid": {"specimen.seed": [1, 2, 3]}}
    with api(a) as ca, api(b) as cb:
        sweep = ca.post("/v1/sweeps", json=body).json()
        seen = cb.get(f"/v1/sweeps/{sweep['id']}").json()   # submitted on a, read on b
        assert seen["n_jobs"] == 3 and seen["counts"]["queued"] == 3
        # a worker behind each replica, each with its own scratch directory
        wa = a.start_worker(env={"WETDEM_DATA_DIR": str(tmp_path / "wa")})
        wb = b.start_worker(env={"WETDEM_DATA_DIR": str(tmp_path / "wb")})
        name_a = f":{wa.pid}"
        deadline = time.time() + 240
        while True:        # until a's worker holds a job: then a dies under it
            jobs = cb.get("/v1/jobs", params={"sweep": sweep["id"]}).json()
            held = [j for j in jobs if j["state"] == "running"
                    and (j["lease_owner"] or "").endswith(name_a)]
            if held:
                break
            assert time.time() < deadline, jobs
            time.sleep(0.1)
        victim = held[0]["id"]
        a.stop_server(signal.SIGKILL)
        # watched through b, the sweep ends, every job succeeded
        deadline = time.time() + 300
        while (done := cb.get(f"/v1/sweeps/{sweep['id']}").json())["state"] not in (
                "succeeded", "failed", "cancelled"):
            assert time.time() < deadline, done
            time.sleep(0.3)
        assert done["state"] == "succeeded" and done["counts"]["succeeded"] == 3, done
        for jid in sweep["job_ids"]:
            job = cb.get(f"/v1/jobs/{jid}").json()
            data = cb.get(f"/v1/jobs/{jid}/hdf5").content
            assert hashlib.sha256(data).hexdigest() == job["result_checksum"]
            assert cb.get(f"/v1/jobs/{jid}/results").status_code == 200
        # the job a's worker held: its lease ran out; b's sweeper requeued it or b's
        # worker took the lapsed lease over (the claim names a's worker); b's worker
        # finished it
        events = cb.get(f"/v1/jobs/{victim}").json()["events"]
        kinds = [e["event"] for e in events]
        took_over = [(e.get("detail") or {}).get("took_over") or "" for e in events
                     if e["event"] == "claimed"]
        assert "requeued" in kinds or took_over[-1].endswith(name_a), events
        claims = [e["actor"] for e in events if e["event"] == "claimed"]
        assert claims[0].endswith(name_a) and claims[-1].endswith(f":{wb.pid}")
        assert events[-1]["event"] == "succeeded"
        rows = cb.get(f"/v1/sweeps/{sweep['id']}/results").json()
        assert len(rows["rows"] if isinstance(rows, dict) else rows) == 3
    os.killpg(wa.pid, signal.SIGKILL)   # its service is gone: nothing to hand back


def test_a_retry_on_one_replica_knows_the_engines_the_other_served(tmp_path, database_url):
    # a job pinned to engine "other+1", which a worker of another replica claimed and
    # heartbeats (this replica's memory of workers is empty): a retry keeps the pin
    from engine.io.spec import canonical_json, load_spec, spec_hash
    from service import queue
    from service.db import Database

    spec = load_spec(tiny_spec(1))
    db = Database(Settings(data_dir=tmp_path, database_url=database_url).sqlalchemy_url)
    db.upgrade()
    try:
        with db.write() as conn:
            [job] = queue.enqueue(conn, [{"spec_hash": spec_hash(spec),
                                          "spec_json": canonical_json(spec)}], "test")
            conn.exec_driver_sql(f"UPDATE jobs SET engine_version = 'other+1' "
                                 f"WHERE id = '{job['id']}'")
            assert queue.engines_heard(conn, 300) == set()
            claimed = queue.claim(conn, "elsewhere:1", 30, engine="other+1")
            assert claimed["id"] == job["id"]
            assert queue.engines_heard(conn, 300) == {"other+1"}
            assert queue.engines_heard(conn, 300, now=queue.db_now(conn) + 301) == set()
            queue.cancel(conn, job["id"], "test")
            changed, _ = queue.retry(conn, job["id"], "test",
                                     served=queue.engines_heard(conn, 300))
            assert changed
            assert queue.get_job(conn, job["id"])["engine_version"] == "other+1"
    finally:
        db.dispose()
