"""Stage leases and in-flight reuse in the queue (service/queue/), on a real database."""

from service import queue


def add(db, spec="s", force=False, n=1):
    with db.write() as conn:
        return [r["id"] for r in queue.enqueue(
            conn, [{"spec_hash": spec, "spec_json": "{}", "params": {}}] * n,
            actor="test", force=force, max_attempts=3)]


def claim(db, now=None):
    with db.write() as conn:
        return queue.claim(conn, "w", lease_seconds=10, now=now)


def job(db, jid):
    with db.read() as conn:
        return queue.get_job(conn, jid)


def events(db, jid):
    with db.read() as conn:
        return [e["event"] for e in queue.job_events(conn, jid)]


K1, K2, K3 = ("1" * 64), ("2" * 64), ("3" * 64)


def test_a_stage_is_leased_to_one_running_job_at_a_time(db):
    add(db, "a"), add(db, "b")
    a, b = claim(db), claim(db)
    with db.write() as conn:
        assert queue.lease_stages(conn, a["id"], a["lease_token"], [K1, K2]) == {}
        assert queue.lease_stages(conn, b["id"], b["lease_token"], [K1, K3]) == \
            {K1: a["id"]}
        # asking again changes nothing; the holder keeps what it has
        assert queue.lease_stages(conn, a["id"], a["lease_token"], [K1, K2, K3]) == \
            {K3: b["id"]}
        assert queue.stage_leases(conn, a["id"]) == {K1: a["id"], K2: a["id"]}
        # a token that is not the job's leases nothing
        assert queue.lease_stages(conn, a["id"], "stale", [K2]) == {K2: a["id"]}


def test_a_dead_or_cancelled_holder_loses_its_stages(db):
    from sqlalchemy import text

    add(db, "a"), add(db, "b"), add(db, "c")
    a, b, c = claim(db), claim(db), claim(db)
    with db.write() as conn:
        assert queue.lease_stages(conn, a["id"], a["lease_token"], [K1]) == {}
        assert queue.lease_stages(conn, b["id"], b["lease_token"], [K1]) == {K1: a["id"]}
        # a's worker died: its lease (and so its stage lease) runs out
        conn.execute(text("UPDATE jobs SET lease_expires_at = 0 WHERE id = :id"),
                     {"id": a["id"]})
        assert queue.lease_stages(conn, b["id"], b["lease_token"], [K1]) == {}
        queue.cancel(conn, b["id"], "test")
        # b was cancelled: c takes its stage over at once
        assert queue.lease_stages(conn, c["id"], c["lease_token"], [K1]) == {}
        assert queue.stage_leases(conn) == {K1: c["id"]}


def test_a_twin_in_flight_is_attached_and_finishes_with_it(db):
    (first,) = add(db, "x")
    (twin,) = add(db, "x")
    j = job(db, twin)
    assert j["state"] == "queued" and j["reused_from"] == first
    assert "waiting for job " + first in j["phase"]
    assert events(db, twin) == ["attached"]
    a = claim(db)
    assert a["id"] == first and claim(db) is None      # the twin is not claimable
    with db.write() as conn:
        queue.heartbeat(conn, first, a["lease_token"], 10, progress=0.4)
        queue.settle_attached(conn)
    assert job(db, twin)["progress"] == 0.4
    with db.write() as conn:
        queue.finish(conn, first, a["lease_token"], "w", "r.h5", "sum", '{"k": 1}')
        assert queue.settle_attached(conn) == ([twin], [])
    j = job(db, twin)
    assert j["state"] == "succeeded" and j["result_checksum"] == "sum"
    assert j["summary_json"] == '{"k": 1}' and j["reused_from"] == first
    # the same batch: the second copy attaches to the first
    one, two = add(db, "y", n=2)
    assert job(db, two)["reused_from"] == one
    # force runs anew
    (forced,) = add(db, "y", force=True)
    assert job(db, forced)["reused_from"] is None
    with db.read() as conn:
        assert queue.job_force(conn, forced) and not queue.job_force(conn, one)


def test_a_failed_or_cancelled_twin_sets_the_attached_job_free(db):
    (first,) = add(db, "x")
    (twin,) = add(db, "x")
    a = claim(db)
    with db.write() as conn:
        queue.fail(conn, first, a["lease_token"], "w", "boom")
        assert queue.settle_attached(conn) == ([], [twin])
    j = job(db, twin)
    assert j["state"] == "queued" and j["reused_from"] is None
    assert claim(db)["id"] == twin                       # it runs on its own now
    # cancelling an attached job leaves its twin running, and the other way round
    (src,) = add(db, "z")
    (att,) = add(db, "z")
    s = claim(db)
    with db.write() as conn:
        queue.cancel(conn, att, "test")
        queue.settle_attached(conn)
    assert job(db, src)["state"] == "running" and job(db, att)["state"] == "cancelled"
    (att2,) = add(db, "z")
    assert job(db, att2)["reused_from"] == src
    with db.write() as conn:
        queue.cancel(conn, src, "test")
        queue.settle_attached(conn)
    assert job(db, att2)["state"] == "queued" and job(db, att2)["reused_from"] is None
    assert events(db, att2)[-1] == "detached"
    assert s["id"] == src
