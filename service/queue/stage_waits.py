"""Stage waits: a job that needs a stage another running job computes gives its slot
back and waits, queued, for it (jobs.waits_for_stage, migration 0017; the five job states
stay, the wait is an event). Such a job is not claimable (the claim index leaves it out)
until the stage is stored — the PUT releases the key's stage lease and clears the waits
on it (`stage_stored`) — or the holder's stage lease lapses with its job lease (a dead
worker, a cancelled or failed job: `end_lapsed_waits`, on each sweeper tick). Clearing a
wait makes the job claimable: on PostgreSQL the jobs_claimable trigger NOTIFYs the long-
poll claims; on SQLite their one-second re-check sees it."""

from sqlalchemy import text

from .common import _event, db_now
from .stages import _LEASE_VALID


def stage_holder(conn, key, job_id, now=None):
    """The id of the running job (not `job_id`) whose valid stage lease holds `key` while
    the stage is not stored yet, or None."""
    now = db_now(conn) if now is None else now
    if conn.execute(text("SELECT 1 FROM stage_entries WHERE key = :k AND status <> "
                         "'mismatch'"), {"k": key}).fetchone() is not None:
        return None
    r = conn.execute(text(f"SELECT job_id FROM stage_leases WHERE key = :k "
                          f"AND job_id <> :id AND {_LEASE_VALID}"),
                     {"k": key, "id": job_id, "now": now}).fetchone()
    return None if r is None else r.job_id


def wait_reason(key, holder):
    return f"waiting for stage {key} computed by job {holder}"


def stage_stored(conn, key, actor="service"):
    """Stage `key` is stored: its stage lease is released (the next job that asks gets
    it at once) and the jobs waiting for it become claimable. Returns the engine
    identities of the jobs woken."""
    conn.execute(text("DELETE FROM stage_leases WHERE key = :k"), {"k": key})
    rows = conn.execute(text(
        "UPDATE jobs SET waits_for_stage = NULL WHERE waits_for_stage = :k "
        "RETURNING id, engine_version, state"), {"k": key}).fetchall()
    now = db_now(conn)
    for r in rows:
        if r.state == "queued":
            _event(conn, r.id, actor, "stage_ready", {"key": key, "reason": "stored"}, at=now)
    return {r.engine_version for r in rows if r.state == "queued"}


def end_lapsed_waits(conn, actor="service", now=None):
    """Waits whose stage nobody holds any more (the holder's stage lease lapsed with its
    job lease, or it ended without storing the stage) end: the job is claimable and
    computes the stage itself, or takes it from the store. Returns the ids."""
    now = db_now(conn) if now is None else now
    rows = conn.execute(text(
        f"SELECT id, waits_for_stage, state FROM jobs WHERE waits_for_stage IS NOT NULL "
        f"AND (state <> 'queued' OR NOT EXISTS (SELECT 1 FROM stage_leases WHERE "
        f"stage_leases.key = jobs.waits_for_stage AND {_LEASE_VALID}))"),
        {"now": now}).fetchall()
    ended = []
    for r in rows:
        done = conn.execute(text(
            "UPDATE jobs SET waits_for_stage = NULL WHERE id = :id "
            "AND waits_for_stage = :k RETURNING id"),
            {"id": r.id, "k": r.waits_for_stage}).fetchone()
        if done is not None and r.state == "queued":
            _event(conn, r.id, actor, "stage_ready",
                   {"key": r.waits_for_stage, "reason": "the holder's stage lease lapsed"},
                   at=now)
            ended.append(r.id)
    return ended
