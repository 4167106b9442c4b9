"""settle_attached touches only the jobs attached to the one that ended (a finish or a
fail names it); the sweeper's tick writes only attached rows whose progress changed.
Rows written are counted by an AFTER UPDATE trigger of the test's own, on SQLite and
PostgreSQL."""

import pytest
from sqlalchemy import text

import engine
from service import queue
from service.db import Database

PG_TRIGGER = ("""CREATE FUNCTION log_touch() RETURNS trigger AS $$ BEGIN
    INSERT INTO touched VALUES (NEW.id); RETURN NULL; END $$ LANGUAGE plpgsql""",
              "CREATE TRIGGER touch AFTER UPDATE ON jobs FOR EACH ROW "
              "EXECUTE FUNCTION log_touch()")
SQLITE_TRIGGER = ("CREATE TRIGGER touch AFTER UPDATE ON jobs BEGIN "
                  "INSERT INTO touched VALUES (NEW.id); END",)


@pytest.fixture
def db(tmp_path, database_url):
    d = Database(database_url or f"sqlite:///{tmp_path / 'q.db'}")
    d.upgrade()
    with d.write() as conn:
        conn.exec_driver_sql("CREATE TABLE touched (id VARCHAR(32))")
        for sql in PG_TRIGGER if conn.dialect.name == "postgresql" else SQLITE_TRIGGER:
            conn.exec_driver_sql(sql)
    yield d
    d.dispose()


def taken(conn):
    ids = sorted(conn.execute(text("SELECT id FROM touched")).scalars())
    conn.execute(text("DELETE FROM touched"))
    return ids


def touched(db):
    with db.write() as conn:
        return taken(conn)


def test_settle_attached_touches_only_the_jobs_attached_to_the_one_that_ended(db):
    with db.write() as conn:
        rows = queue.enqueue(conn, [{"spec_hash": h, "spec_json": "{}", "params": {}}
                                    for h in "aaabbbb"], actor="t")
        ids = [r["id"] for r in rows]
        a, b = (queue.claim(conn, "w", 60.0, engine=engine.ENGINE_IDENTITY)
                for _ in range(2))
    assert (a["id"], b["id"]) == (ids[0], ids[3])
    touched(db)
    with db.write() as conn:
        queue.heartbeat(conn, b["id"], b["lease_token"], 60.0, progress=0.5)
        queue.settle_attached(conn)       # the tick: B's three follow its progress
    assert touched(db) == sorted([b["id"], *ids[4:]])
    with db.write() as conn:
        queue.settle_attached(conn)       # nothing changed: nothing written
    assert touched(db) == []
    with db.write() as conn:
        assert queue.finish(conn, a["id"], a["lease_token"], "w", "r.h5", "sum", "{}")
        assert taken(conn) == [a["id"]]
    with db.write() as conn:
        done, detached = queue.settle_attached(conn, actor="w", ended=a["id"])
    assert (sorted(done), detached) == (sorted(ids[1:3]), [])
    assert touched(db) == sorted(ids[1:3])       # B's attached jobs untouched
    with db.read() as conn:
        assert [queue.get_job(conn, j)["progress"] for j in ids[4:]] == [0.5] * 3
    with db.write() as conn:
        assert queue.fail(conn, b["id"], b["lease_token"], "w", "boom")
        taken(conn)
        done, detached = queue.settle_attached(conn, ended=b["id"])
        assert (done, sorted(detached)) == ([], sorted(ids[4:]))
    assert touched(db) == sorted(ids[4:])
