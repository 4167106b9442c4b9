"""A database outage of three leases: the sweeper expires no lease for one lease period
after it regains the database, so no job whose worker is alive is requeued, and a job
whose worker died is requeued only after that period. SQLite: the file is kept
unwritable by an exclusive lock of another process for the outage; PostgreSQL: a
throwaway cluster of the test's own (tests/pg_throwaway.py), stopped and started."""

import sqlite3
import threading
import time

import httpx
import pytest

from pg_throwaway import BIN, Cluster
from service_harness import Service, tiny_spec
from untrusted_helpers import AUTH, WORKER_TOKEN, client

LEASE = 4.0
OUTAGE = 3 * LEASE


class FakeWorker(threading.Thread):
    """Heartbeats a claimed job every 0.5 s, retrying every 0.5 s while the service
    cannot reach its database (as a worker does); stops at a 409."""

    def __init__(self, svc, jid, lease):
        super().__init__(daemon=True)
        self.url = f"{svc.url}/v1/worker/jobs/{jid}/heartbeat"
        self.headers = {**AUTH, "x-wetdem-lease": lease}
        self.halt, self.lost, self.last_ok = threading.Event(), False, time.time()

    def run(self):
        while not self.halt.is_set():
            try:
                r = httpx.post(self.url, json={"worker": "fake"}, headers=self.headers,
                               timeout=60)
                if r.status_code == 409:
                    self.lost = True
                    return
                if r.status_code == 200:
                    self.last_ok = time.time()
            except httpx.TransportError:
                pass
            self.halt.wait(0.5)


def run_outage(svc, outage):
    """Claim three jobs, two with live workers, one whose worker died; `outage()` keeps
    the database away for OUTAGE s and returns when it is back."""
    jobs = []
    for seed in (7101, 7102, 7103):
        jid = svc.post("/v1/jobs", {"spec": tiny_spec(seed), "force": True}).json()["id"]
        job = client(svc).claim()["job"]
        assert job["id"] == jid
        jobs.append((jid, job["lease_token"]))
    live = [FakeWorker(svc, jid, lease) for jid, lease in jobs[:2]]
    for w in live:
        w.start()
    time.sleep(1.0)
    outage()
    back = time.time()
    dead = jobs[2][0]
    deadline = back + 4 * LEASE
    while svc.get(f"/v1/jobs/{dead}").json()["state"] == "running":
        assert time.time() < deadline, "the dead worker's job was never requeued"
        time.sleep(0.2)
    requeued_after = time.time() - back
    time.sleep(LEASE)
    for w in live:
        w.halt.set()
        w.join()
    for w, (jid, _) in zip(live, jobs):
        job = svc.get(f"/v1/jobs/{jid}").json()
        events = [e["event"] for e in svc.get(f"/v1/jobs/{jid}").json()["events"]]
        assert not w.lost and w.last_ok > back
        assert (job["state"], job["attempts"]) == ("running", 1), job
        assert "requeued" not in events
    requeued = [e for e in svc.get(f"/v1/jobs/{dead}").json()["events"]
                if e["event"] == "requeued"]
    assert len(requeued) == 1
    # one lease period after the database came back, not at once
    assert requeued_after >= 0.9 * LEASE, requeued_after


def service_env():
    return {"WETDEM_WORKER_TOKEN": WORKER_TOKEN, "WETDEM_LEASE_SECONDS": str(LEASE),
            "WETDEM_HEARTBEAT_SECONDS": "0.5", "WETDEM_SWEEPER_SECONDS": "0.5"}


def test_an_sqlite_file_unwritable_for_three_leases_requeues_no_live_job(tmp_path):
    svc = Service(tmp_path, env=service_env()).start()

    def outage():
        lock = sqlite3.connect(tmp_path / "wetdem.db", timeout=30, isolation_level=None)
        lock.execute("BEGIN EXCLUSIVE")       # every writer waits (busy_timeout 60 s)
        time.sleep(OUTAGE)
        lock.execute("ROLLBACK")
        lock.close()

    try:
        time.sleep(LEASE)        # past the start-up grace
        run_outage(svc, outage)
    finally:
        svc.stop()


@pytest.fixture
def cluster():
    if not (BIN / "initdb").exists():
        pytest.skip(f"no PostgreSQL 15 binaries at {BIN}")
    c = Cluster().start()
    yield c
    c.remove()


def test_a_postgresql_stopped_for_three_leases_requeues_no_live_job(tmp_path, cluster):
    svc = Service(tmp_path, env=service_env(), database_url=cluster.url).start()

    def outage():
        cluster.stop()
        time.sleep(OUTAGE)
        cluster.start()

    try:
        time.sleep(LEASE)
        run_outage(svc, outage)
    finally:
        svc.stop()
