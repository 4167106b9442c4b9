"""Stage waits in the queue (service/queue/stage_waits.py), on SQLite and PostgreSQL: a
job given back to wait for a stage another job computes is queued but not claimable, its
attempt not counted, until the stage is stored (its stage lease released then) or the
holder's stage lease lapses."""

from sqlalchemy import text

from service import queue

K1, K2 = "1" * 64, "2" * 64


def add(db, spec):
    with db.write() as conn:
        return queue.enqueue(conn, [{"spec_hash": spec, "spec_json": "{}", "params": {}}],
                             actor="test", max_attempts=3)[0]["id"]


def claim(db):
    with db.write() as conn:
        return queue.claim(conn, "w", lease_seconds=30)


def job(db, jid):
    with db.read() as conn:
        return queue.get_job(conn, jid)


def events(db, jid):
    with db.read() as conn:
        return queue.job_events(conn, jid)


def waiting_pair(db):
    """a computes K1; b, given back, waits for it."""
    ids = add(db, "a"), add(db, "b")
    a, b = claim(db), claim(db)
    assert [a["id"], b["id"]] == list(ids)
    with db.write() as conn:
        assert queue.lease_stages(conn, a["id"], a["lease_token"], [K1]) == {}
        assert queue.lease_stages(conn, b["id"], b["lease_token"], [K1, K2]) == {K1: a["id"]}
        assert queue.release(conn, b["id"], b["lease_token"], "w", "waiting",
                             wait_for_stage=K1)
    return a, b


def test_a_waiter_is_claimed_again_once_the_stage_is_stored(db):
    a, b = waiting_pair(db)
    jb = job(db, b["id"])
    assert (jb["state"], jb["attempts"]) == ("queued", 0)    # the wait costs no attempt
    wait = [e for e in events(db, b["id"]) if e["event"] == "waiting_for_stage"]
    assert wait and wait[0]["detail"] == {
        "key": K1, "job": a["id"],
        "reason": f"waiting for stage {K1} computed by job {a['id']}"}
    # its slot runs other work meanwhile; the waiter is not claimed
    other = add(db, "c")
    assert claim(db)["id"] == other
    assert claim(db) is None
    with db.read() as conn:
        assert not queue.claimable(conn)
        assert queue.stage_leases(conn) == {K1: a["id"]}   # b's leases went with it
    with db.write() as conn:     # the holder alive: the sweeper's tick keeps the wait
        assert queue.end_lapsed_waits(conn) == []
        queue.store_stage_entry(conn, K1, "f" * 64, 10, a["id"], "a", "w", "127.0.0.1",
                                queue.ENGINE_VERSION)
        assert queue.stage_stored(conn, K1, "w") == {queue.ENGINE_VERSION}
    d = add(db, "d")
    with db.read() as conn:      # the stage lease is released: a third job gets it
        assert queue.stage_leases(conn) == {}
    dj = claim(db)
    assert dj["id"] == b["id"]            # the waiter, older than d, comes first
    with db.write() as conn:
        assert queue.lease_stages(conn, dj["id"], dj["lease_token"], [K1]) == {}
    assert claim(db)["id"] == d
    assert job(db, b["id"])["attempts"] == 1
    assert [e["detail"]["reason"] for e in events(db, b["id"])
            if e["event"] == "stage_ready"] == ["stored"]


def test_a_waiter_is_claimable_when_the_holder_dies(db):
    a, b = waiting_pair(db)
    with db.write() as conn:
        assert queue.end_lapsed_waits(conn) == []
    assert claim(db) is None
    with db.write() as conn:   # a's worker died: its lease, so its stage lease, runs out
        conn.execute(text("UPDATE jobs SET lease_expires_at = 1 WHERE id = :id"),
                     {"id": a["id"]})
        queue.requeue_expired(conn)
        assert queue.end_lapsed_waits(conn) == [b["id"]]
    got = [claim(db)["id"], claim(db)["id"]]
    assert sorted(got) == sorted([a["id"], b["id"]])
    assert [e["detail"]["reason"] for e in events(db, b["id"])
            if e["event"] == "stage_ready"] == ["the holder's stage lease lapsed"]


def test_a_stage_nobody_holds_or_already_stored_is_no_wait(db):
    add(db, "a"), add(db, "b")
    a, b = claim(db), claim(db)
    with db.write() as conn:
        assert queue.lease_stages(conn, a["id"], a["lease_token"], [K1]) == {}
        queue.store_stage_entry(conn, K1, "f" * 64, 10, a["id"], "a", "w", "127.0.0.1",
                                queue.ENGINE_VERSION)
        assert queue.release(conn, b["id"], b["lease_token"], "w", "waiting",
                             wait_for_stage=K1)
        assert queue.release(conn, a["id"], a["lease_token"], "w", "waiting",
                             wait_for_stage=K2)
    assert "waiting_for_stage" not in [e["event"] for e in events(db, b["id"])]
    assert sorted([claim(db)["id"], claim(db)["id"]]) == sorted([a["id"], b["id"]])


def test_the_claim_reads_the_claim_index(db):
    waiting_pair(db)
    with db.read() as conn:
        if conn.dialect.name == "sqlite":
            from service.queue.claims import _ORDER, _QUEUED

            plan = conn.execute(text("EXPLAIN QUERY PLAN " + _QUEUED + _ORDER),
                                {"v": queue.ENGINE_VERSION, "now": 0.0}).fetchall()
            assert "ix_jobs_claimable" in " ".join(str(r[-1]) for r in plan)
        else:
            conn.execute(text("SET enable_seqscan = off"))
            from service.queue.claims import _ORDER, _QUEUED

            plan = conn.execute(text("EXPLAIN " + _QUEUED + _ORDER),
                                {"v": queue.ENGINE_VERSION, "now": 0.0}).fetchall()
            assert "ix_jobs_claimable" in " ".join(r[0] for r in plan)
