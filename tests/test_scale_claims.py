"""Claims at scale: the claim's plan uses ix_jobs_claimable (no sort, no scan of finished
jobs), long-poll claims (wait_s: answered when a job comes, {"job": null} after the wait,
capped by WETDEM_MAX_CLAIM_WAIT_S, holding no thread, woken across service processes) and
the claim's idempotency key (a claim whose answer was lost returns the same job). On
SQLite and PostgreSQL, the long-poll through real uvicorn."""

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from sqlalchemy import text

import engine
from service import queue
from service.client.worker import ServiceDown
from service_harness import Service, tiny_spec
from untrusted_helpers import AUTH, WORKER_TOKEN, client

ENGINE = engine.ENGINE_IDENTITY


def fill(db, finished, queued):
    with db.write() as conn:
        rows = queue.enqueue(conn, [{"spec_hash": f"h{k}", "spec_json": "{}",
                                     "priority": k % 3, "params": {}}
                                    for k in range(finished + queued)], actor="t")
        conn.execute(text("UPDATE jobs SET state = 'succeeded' WHERE seq < :n"),
                     {"n": finished})
    return rows


def plan(db, sql, args):
    with db.read() as conn:
        if conn.dialect.name == "postgresql":
            conn.exec_driver_sql("ANALYZE jobs")
            conn.exec_driver_sql("SET LOCAL enable_seqscan = off")
            lines = conn.execute(text("EXPLAIN " + sql), args).scalars().all()
        else:
            lines = [r[-1] for r in conn.execute(text("EXPLAIN QUERY PLAN " + sql), args)]
    return "\n".join(lines)


def test_the_claim_reads_the_claim_index_in_its_order(db):
    from service.queue.claims import _ORDER, _QUEUED

    fill(db, 3000, 200)
    p = plan(db, _QUEUED + _ORDER, {"v": ENGINE, "now": 0.0})
    assert "ix_jobs_claimable" in p, p
    assert "Sort" not in p and "TEMP B-TREE" not in p, p     # the index gives the order
    # the claim takes the most urgent of the 200 queued, never a finished one
    with db.write() as conn:
        job = queue.claim(conn, "w", 30.0, engine=ENGINE)
        row = queue.get_job(conn, job["id"])
    assert row["priority"] == 2 and row["seq"] >= 3000
    assert row["seq"] == min(s for s in range(3000, 3200) if s % 3 == 2)


def test_a_repeated_claim_key_returns_the_same_claim(db):
    fill(db, 0, 2)
    with db.write() as conn:
        a = queue.claim(conn, "w", 30.0, engine=ENGINE, key="k-1")
    with db.write() as conn:
        again = queue.claim(conn, "w", 30.0, engine=ENGINE, key="k-1")
        other_worker = queue.claim(conn, "v", 30.0, engine=ENGINE, key="k-1")
    assert (again["id"], again["lease_token"], again["attempts"]) == \
        (a["id"], a["lease_token"], 1)
    assert other_worker["id"] != a["id"]     # a key is the worker's own
    with db.read() as conn:
        claimed = [e for e in queue.job_events(conn, a["id"]) if e["event"] == "claimed"]
    assert len(claimed) == 1


# ---------------------------------------------------------------- through the service


@pytest.fixture
def services(tmp_path, database_url):
    """Two service processes on one database (one SQLite file, or one PostgreSQL)."""
    env = {"WETDEM_WORKER_TOKEN": WORKER_TOKEN, "WETDEM_LEASE_SECONDS": "60",
           "WETDEM_MAX_CLAIM_WAIT_S": "8"}
    a = Service(tmp_path, env=env, database_url=database_url).start()
    b = Service(tmp_path, env=env, database_url=database_url).start()
    yield a, b
    b.stop()
    a.stop()


def claim(svc, wait_s=None, key=None, timeout=60):
    body = {"worker": "w", "engine": ENGINE}
    if wait_s is not None:
        body["wait_s"] = wait_s
    headers = {**AUTH, **({"Idempotency-Key": key} if key else {})}
    return httpx.post(svc.url + "/v1/worker/claim", json=body, headers=headers,
                      timeout=timeout)


def test_a_long_poll_waits_then_answers_null_capped_by_the_setting(services):
    a, _ = services
    t = time.monotonic()
    assert claim(a).json()["job"] is None            # no wait_s: at once
    assert time.monotonic() - t < 1.0
    t = time.monotonic()
    r = claim(a, wait_s=2)
    assert r.status_code == 200 and r.json()["job"] is None
    assert r.json()["idle"] == "no queued job"
    assert 2.0 <= time.monotonic() - t < 3.5
    t = time.monotonic()
    assert claim(a, wait_s=600).json()["job"] is None   # capped at 8 s
    assert 8.0 <= time.monotonic() - t < 10.0
    for bad in (-1, 3601, "soon"):
        r = claim(a, wait_s=bad)
        assert r.status_code == 422 and "wait_s" in r.text, r.text


def test_a_job_submitted_to_another_process_wakes_a_long_poll(services):
    a, b = services
    out = {}

    def poll():
        t = time.monotonic()
        out["answer"] = claim(b, wait_s=8).json()
        out["at"] = time.monotonic()

    th = threading.Thread(target=poll)
    th.start()
    time.sleep(1.5)
    submitted = time.monotonic()
    jid = a.post("/v1/jobs", {"spec": tiny_spec(4242), "force": True}).json()["id"]
    th.join()
    assert out["answer"]["job"]["id"] == jid
    # PostgreSQL: NOTIFY; SQLite: the one-second re-check of the other process
    assert out["at"] - submitted < 1.6


def test_waiting_claims_hold_no_thread(services):
    a, _ = services
    n = 60      # more than the service's thread pool (40)
    with ThreadPoolExecutor(n) as pool:
        futures = [pool.submit(claim, a, 8) for _ in range(n)]
        time.sleep(4.0)     # every claim has tried once and waits now
        t = time.monotonic()
        assert a.get("/healthz").status_code == 200
        assert time.monotonic() - t < 0.5
        answers = [f.result().json() for f in futures]
    assert all(x["job"] is None for x in answers)


class LoseFirstClaimAnswer(httpx.HTTPTransport):
    """Sends the request, then loses the answer of the first claim (a dropped link)."""

    lost = 0

    def handle_request(self, request):
        resp = super().handle_request(request)
        if request.url.path.endswith("/claim") and not self.lost:
            self.lost += 1
            resp.read()
            raise httpx.ReadError("connection reset", request=request)
        return resp


def test_a_claim_whose_answer_was_lost_returns_the_same_job_when_sent_again(services):
    a, _ = services
    jid = a.post("/v1/jobs", {"spec": tiny_spec(4343), "force": True}).json()["id"]
    c = client(a, transport=LoseFirstClaimAnswer())
    with pytest.raises(ServiceDown):
        c.claim()
    first = a.get(f"/v1/jobs/{jid}").json()
    assert first["state"] == "running"       # the service claimed it for this worker
    job = c.claim()["job"]
    assert job["id"] == jid and job["attempts"] == 1
    assert c.claim()["job"] is None          # a fresh key: a new claim, none left
    # the lease is live: a heartbeat with it is accepted
    assert c.heartbeat(jid, job["lease_token"], progress=0.1)["lease_seconds"] == 60
    c.close()
