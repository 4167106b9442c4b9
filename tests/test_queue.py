"""The queue's statements, each on its own, on a real SQLite file; and racing claims."""

import json
import threading

import pytest
from sqlalchemy import text

from service import queue
from service.db import Database


def add(db, n=1, priority=0, spec="s"):
    with db.write() as conn:
        return [r["id"] for r in queue.enqueue(
            conn, [{"spec_hash": f"{spec}{k}", "spec_json": "{}", "priority": priority,
                    "params": {"k": k}} for k in range(n)], actor="test", max_attempts=2)]


def state(db, jid):
    with db.read() as conn:
        return queue.get_job(conn, jid)


def events(db, jid):
    with db.read() as conn:
        return [e["event"] for e in queue.job_events(conn, jid)]


def test_claim_takes_the_most_urgent_job_and_fences_later_writes(db):
    low = add(db, 1, priority=0, spec="low")[0]
    high = add(db, 1, priority=5, spec="high")[0]
    with db.write() as conn:
        job = queue.claim(conn, "w1", lease_seconds=10)
    assert job["id"] == high and job["attempts"] == 1 and job["spec_json"] == "{}"
    with db.write() as conn:
        assert not queue.heartbeat(conn, high, "wrong-token", 10, progress=0.5)
        assert queue.heartbeat(conn, high, job["lease_token"], 10, progress=0.5, phase="p")
        assert not queue.finish(conn, high, "wrong-token", "w1", "x.h5", "sum", "{}")
        assert queue.finish(conn, high, job["lease_token"], "w1", "x.h5", "sum", "{}")
        # once finished, the old token changes nothing
        assert not queue.heartbeat(conn, high, job["lease_token"], 10)
        assert not queue.fail(conn, high, job["lease_token"], "w1", "boom")
    j = state(db, high)
    assert j["state"] == "succeeded" and j["progress"] == 1.0 and j["result_checksum"] == "sum"
    assert events(db, high) == ["queued", "claimed", "succeeded"]
    assert state(db, low)["state"] == "queued"


def test_expired_lease_is_requeued_then_failed_past_the_attempt_limit(db):
    (jid,) = add(db)
    with db.write() as conn:
        first = queue.claim(conn, "w1", lease_seconds=10, now=1000.0)
    with db.write() as conn:  # not yet expired
        assert queue.requeue_expired(conn, now=1005.0) == ([], [])
        assert queue.requeue_expired(conn, now=1011.0) == ([jid], [])
    assert state(db, jid)["state"] == "queued"
    with db.write() as conn:
        second = queue.claim(conn, "w2", lease_seconds=10, now=1012.0)
        assert second["attempts"] == 2
        # the first worker's token is dead
        assert not queue.finish(conn, jid, first["lease_token"], "w1", "a", "b", "{}")
        assert queue.requeue_expired(conn, now=1030.0) == ([], [jid])  # max_attempts = 2
    j = state(db, jid)
    assert j["state"] == "failed" and "lease expired" in j["error"]
    assert events(db, jid) == ["queued", "claimed", "requeued", "claimed", "failed"]
    with db.write() as conn:
        assert queue.claim(conn, "w3", 10, now=1031.0) is None


def test_claim_takes_an_expired_running_job_directly(db):
    (jid,) = add(db)
    with db.write() as conn:
        queue.claim(conn, "w1", lease_seconds=5, now=100.0)
        assert queue.claim(conn, "w2", lease_seconds=5, now=104.0) is None
        job = queue.claim(conn, "w2", lease_seconds=5, now=106.0)
    assert job["id"] == jid and job["attempts"] == 2
    assert state(db, jid)["lease_owner"] == "w2"


def test_release_gives_the_job_back_without_using_an_attempt(db):
    (jid,) = add(db)
    with db.write() as conn:
        job = queue.claim(conn, "w1", 10)
        assert queue.release(conn, jid, job["lease_token"], "w1")
        assert not queue.release(conn, jid, job["lease_token"], "w1")
    j = state(db, jid)
    assert j["state"] == "queued" and j["attempts"] == 0 and j["lease_owner"] is None


def test_cancel_revokes_the_lease_and_retry_requeues(db):
    (jid,) = add(db)
    with db.write() as conn:
        job = queue.claim(conn, "w1", 10)
        assert queue.cancel(conn, jid, "user") == (True, "cancelled")
        assert not queue.heartbeat(conn, jid, job["lease_token"], 10)  # the worker stops
        assert queue.cancel(conn, jid, "user") == (False, "cancelled")
        assert queue.retry(conn, jid, "user") == (True, "queued")
        assert queue.retry(conn, jid, "user") == (True, "queued")   # a queued one too
        assert queue.cancel(conn, "jnope", "user") == (False, None)
        assert queue.retry(conn, "jnope", "user") == (False, None)
    j = state(db, jid)
    assert j["state"] == "queued" and j["attempts"] == 0
    assert events(db, jid) == ["queued", "claimed", "cancelled", "retried", "retried"]


def test_a_failed_job_keeps_its_error(db):
    (jid,) = add(db)
    with db.write() as conn:
        job = queue.claim(conn, "w1", 10)
        assert queue.fail(conn, jid, job["lease_token"], "w1", "ValueError: bad")
    assert state(db, jid)["error"] == "ValueError: bad" and state(db, jid)["state"] == "failed"


def test_succeeded_results_are_reused_unless_forced(db):
    with db.write() as conn:
        (row,) = queue.enqueue(conn, [{"spec_hash": "h", "spec_json": "{}"}], actor="t")
        job = queue.claim(conn, "w", 10)
        queue.finish(conn, row["id"], job["lease_token"], "w", "r.h5", "c", '{"x": 1}')
        (again,) = queue.enqueue(conn, [{"spec_hash": "h", "spec_json": "{}"}], actor="t")
        (forced,) = queue.enqueue(conn, [{"spec_hash": "h", "spec_json": "{}"}], actor="t",
                                  force=True)
    a = state(db, again["id"])
    assert a["state"] == "succeeded" and a["reused_from"] == row["id"]
    assert a["result_path"] == "r.h5" and json.loads(a["summary_json"]) == {"x": 1}
    assert state(db, forced["id"])["state"] == "queued"


def test_racing_claims_take_each_job_exactly_once(tmp_path, database_url):
    # Given 60 jobs and 6 threads, each with its own connection, claiming as fast as
    # they can
    url = database_url or f"sqlite:///{tmp_path / 'race.db'}"
    setup = Database(url)
    setup.upgrade()
    ids = add(setup, 60)
    setup.dispose()
    taken, errors = [], []
    lock = threading.Lock()

    def claimer(name):
        d = Database(url)
        try:
            while True:
                with d.write() as conn:
                    job = queue.claim(conn, name, 30)
                if job is None:
                    return
                with lock:
                    taken.append(job["id"])
        except Exception as exc:  # a "database is locked" would land here
            errors.append(repr(exc))
        finally:
            d.dispose()

    threads = [threading.Thread(target=claimer, args=(f"w{k}",)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # Then every job was claimed once, by exactly one thread, with no errors
    assert errors == []
    assert sorted(taken) == sorted(ids)


def test_retry_repins_a_job_whose_engine_no_worker_runs(db):
    old = "0.0.9+0000000000000000"
    queued, failed = add(db, 2)
    with db.write() as conn:
        conn.execute(text("UPDATE jobs SET engine_version = :e"), {"e": old})
        conn.execute(text("UPDATE jobs SET state = 'failed', error = 'x', attempts = 2 "
                          "WHERE id = :id"), {"id": failed})
        assert queue.claim(conn, "w", 10, engine=queue.ENGINE_VERSION) is None
        # a worker of the old engine is still around: the pin stays
        assert queue.retry(conn, queued, "user", served={old}) == (True, "queued")
    assert state(db, queued)["engine_version"] == old
    with db.write() as conn:
        assert queue.retry(conn, queued, "user", served={"0.0.8+other"}) == (True, "queued")
        assert queue.retry(conn, failed, "user") == (True, "queued")
        for jid in (queued, failed):
            detail = queue.job_events(conn, jid)[-1]["detail"]
            assert detail["repinned"] == {"from": old, "to": queue.ENGINE_VERSION}
            assert old in detail["why"]
    for jid in (queued, failed):
        j = state(db, jid)
        assert (j["state"], j["engine_version"], j["attempts"], j["error"]) == \
            ("queued", queue.ENGINE_VERSION, 0, None)
    with db.write() as conn:   # a worker of the service's engine now takes them
        got = {queue.claim(conn, "w", 10, engine=queue.ENGINE_VERSION)["id"] for _ in range(2)}
    assert got == {queued, failed}


def test_cancel_then_retry_is_not_claimable_until_the_old_child_is_gone(db):
    (jid,) = add(db)
    with db.write() as conn:
        old = queue.claim(conn, "w1", lease_seconds=10, now=100.0)
    with db.write() as conn:
        assert queue.cancel(conn, jid, "user") == (True, "cancelled")
        assert queue.retry(conn, jid, "user") == (True, "queued")
    # queued, but w1 has not confirmed its child gone and its lease runs to 110
    assert state(db, jid)["state"] == "queued"
    with db.write() as conn:
        assert queue.claim(conn, "w2", 10, now=101.0) is None
        assert not queue.heartbeat(conn, jid, old["lease_token"], 10)  # w1 ends its child
        assert not queue.child_ended(conn, jid, "wrong-token", "w1", "cancelled")
        assert queue.child_ended(conn, jid, old["lease_token"], "w1", "cancelled")
        assert not queue.child_ended(conn, jid, old["lease_token"], "w1", "cancelled")
        new = queue.claim(conn, "w2", 10, now=102.0)
    assert new["id"] == jid and new["attempts"] == 1
    assert events(db, jid) == ["queued", "claimed", "cancelled", "retried", "ended", "claimed"]


def test_cancel_then_retry_is_claimable_once_the_old_lease_expired(db):
    (jid,) = add(db)
    with db.write() as conn:
        queue.claim(conn, "w1", lease_seconds=10, now=100.0)
        queue.cancel(conn, jid, "user")
        queue.retry(conn, jid, "user")
        assert queue.claim(conn, "w2", 10, now=109.0) is None
        # w1 never confirms (it died): its lease runs out at 110
        job = queue.claim(conn, "w2", 10, now=111.0)
    assert job["id"] == jid and state(db, jid)["lease_owner"] == "w2"


def test_child_ended_never_touches_a_running_claim(db):
    (jid,) = add(db)
    with db.write() as conn:
        job = queue.claim(conn, "w1", 10)
        assert not queue.child_ended(conn, jid, job["lease_token"], "w1", "why")
        assert queue.heartbeat(conn, jid, job["lease_token"], 10)


def test_record_event_needs_the_lease_token(db):
    (jid,) = add(db)
    with db.write() as conn:
        job = queue.claim(conn, "w1", 10)
        assert queue.record_event(conn, jid, job["lease_token"], "w1", "checkpoint_corrupt",
                                  {"moved_to": "x.corrupt"})
        assert not queue.record_event(conn, jid, "stale", "w1", "checkpoint_corrupt")
    with db.read() as conn:
        ev = queue.job_events(conn, jid)
    assert [e["event"] for e in ev] == ["queued", "claimed", "checkpoint_corrupt"]
    assert ev[-1]["detail"] == {"moved_to": "x.corrupt"} and ev[-1]["actor"] == "w1"


def test_running_time_accumulates_over_claims_and_restarts_at_retry(db):
    (jid,) = add(db)
    with db.write() as conn:
        a = queue.claim(conn, "w1", lease_seconds=10, now=100.0)
        conn.execute(text("UPDATE job_events SET at = 130.0 WHERE job_id = :j AND "
                          "event = 'claimed'"), {"j": jid})  # claimed at 130
        queue.release(conn, jid, a["lease_token"], "w1")
        conn.execute(text("UPDATE job_events SET at = 170.0 WHERE job_id = :j AND "
                          "event = 'released'"), {"j": jid})  # 40 s of running
        queue.claim(conn, "w2", lease_seconds=100, now=500.0)  # queued 330 s: not counted
        assert queue.running_seconds(conn, jid, now=520.0) == pytest.approx(60.0)
        # Then under the limit nothing happens; past it the job fails naming the setting
        assert queue.fail_overtime(conn, 60.0, now=519.0) == []
        assert queue.overtime_jobs(conn, 60.0, now=521.0) == [(jid, pytest.approx(61.0))]
        assert queue.requeue_expired(conn, now=530.0, wall_seconds=80.0) == ([], [])
        assert queue.requeue_expired(conn, now=541.0, wall_seconds=80.0) == ([], [jid])
    j = state(db, jid)
    assert j["state"] == "failed" and "job_wall_seconds = 80 s" in j["error"]
    assert "WETDEM_JOB_WALL_SECONDS" in j["error"] and "ran 81.0 s" in j["error"]
    assert j["lease_owner"] == "w2"  # the lease stays until w2 confirms its child gone
    with db.write() as conn:
        assert queue.claim(conn, "w3", 10, now=542.0) is None
        assert queue.retry(conn, jid, "user") == (True, "queued")
        assert queue.running_seconds(conn, jid, now=542.0) == 0.0


def test_a_lapsed_claim_counts_up_to_its_last_heartbeat(db):
    (jid,) = add(db)
    with db.write() as conn:
        queue.claim(conn, "w1", lease_seconds=10, now=1000.0)
        conn.execute(text("UPDATE jobs SET heartbeat_at = 1003.0 WHERE id = :j"), {"j": jid})
        assert queue.requeue_expired(conn, now=1014.0) == ([jid], [])
        assert queue.running_seconds(conn, jid, now=2000.0) == pytest.approx(3.0)
        queue.claim(conn, "w2", lease_seconds=10, now=2000.0)
        assert queue.running_seconds(conn, jid, now=2002.0) == pytest.approx(5.0)


def test_a_silent_claim_stops_counting_a_slack_after_its_last_heartbeat(db):
    # the sweeper's view: a worker killed 3 s into its claim (last heartbeat at 3 s, its
    # lease still valid) is not failed by a 5 s wall-time limit before the lease expires
    (jid,) = add(db)
    with db.write() as conn:
        queue.claim(conn, "w1", lease_seconds=10, now=1000.0)
        conn.execute(text("UPDATE jobs SET heartbeat_at = 1003.0 WHERE id = :j"), {"j": jid})
        assert queue.overtime_jobs(conn, 5.0, now=1006.0) == [(jid, pytest.approx(6.0))]
        assert queue.overtime_jobs(conn, 5.0, now=1006.0, beat_slack=1.0) == []
        assert queue.requeue_expired(conn, now=1009.0, wall_seconds=5.0,
                                     beat_slack=1.0) == ([], [])
        assert queue.requeue_expired(conn, now=1011.0, wall_seconds=5.0,
                                     beat_slack=1.0) == ([jid], [])
