"""Claims: a worker takes the most urgent claimable job of its engine identity.

Claimable: queued, not attached to a twin, not waiting for a stage another job computes
(service/queue/stage_waits.py), attempts left, its last lease void (cleared
or expired) — or running with an expired lease (take_expired; its claim event names the lapsed
owner as took_over). The queued candidate
comes from the partial index ix_jobs_claimable (engine identity, priority DESC,
created_at, seq, id, over queued unattached jobs that wait for no stage only), the expired one from
ix_jobs_running_lease; the better of the two is taken (FOR UPDATE SKIP LOCKED on
PostgreSQL, under BEGIN IMMEDIATE on SQLite). A claim may carry an idempotency key: a
claim with the key of the worker's running claim returns that claim again (the answer
to the first was lost), so no job is orphaned until its lease runs out."""

import secrets

from sqlalchemy import text

from .common import ENGINE_VERSION, _event, db_now
from .spec_store import expand

_ORDER = "ORDER BY priority DESC, created_at, seq, id LIMIT 1"
_COLUMNS = "SELECT id, priority, created_at, seq, state, lease_owner FROM jobs "
_QUEUED = (_COLUMNS + "WHERE state = 'queued' "
           "AND reused_from IS NULL AND waits_for_stage IS NULL AND engine_version = :v "
           "AND attempts < max_attempts "
           "AND (lease_token IS NULL OR lease_expires_at IS NULL OR lease_expires_at < :now) ")
_EXPIRED = (_COLUMNS + "WHERE state = 'running' "
            "AND lease_expires_at < :now AND reused_from IS NULL AND engine_version = :v "
            "AND attempts < max_attempts ")


def _candidates(conn, engine, now, take_expired, lock):
    """The queued and the expired candidate (each by its index), most urgent first; in
    one statement."""
    lock = " FOR UPDATE SKIP LOCKED" if lock and conn.dialect.name == "postgresql" else ""
    parts = [_QUEUED + _ORDER + lock] + ([_EXPIRED + _ORDER + lock] if take_expired else [])
    if conn.dialect.name == "postgresql":
        sql = ("WITH " + ", ".join(f"c{i} AS ({p})" for i, p in enumerate(parts)) + " "
               + " UNION ALL ".join(f"SELECT * FROM c{i}" for i in range(len(parts))))
    else:
        sql = " UNION ALL ".join(f"SELECT * FROM ({p})" for p in parts)
    rows = conn.execute(text(sql), {"v": engine, "now": now}).fetchall()
    return sorted(rows, key=lambda r: (-r.priority, r.created_at, r.seq, r.id))


def claim(conn, worker, lease_seconds, now=None, engine=ENGINE_VERSION,
          take_expired=True, detail=None, key=None):
    """Take the most urgent claimable job of engine identity `engine`; with `key`, the
    worker's running claim made with that key if there is one. Returns the job (with its
    new lease_token and spec_json; "again": True for a repeated claim) or None."""
    if key is not None:
        again = conn.execute(text(
            "SELECT id, attempts, spec_hash, lease_token FROM jobs WHERE claim_key = :k "
            "AND lease_owner = :w AND state = 'running'"), {"k": key, "w": worker}).fetchone()
        if again is not None:
            return _answer(conn, again, again.lease_token, again=True)
    now = db_now(conn) if now is None else now
    picked = _candidates(conn, engine, now, take_expired, lock=True)
    if not picked:
        return None
    token = secrets.token_hex(16)
    if picked[0].state == "running":     # a lapsed lease taken over: say whose
        detail = {**(detail or {}), "took_over": picked[0].lease_owner}
    r = conn.execute(text(
        "UPDATE jobs SET state = 'running', lease_owner = :w, lease_token = :tok, "
        "lease_expires_at = :exp, heartbeat_at = :now, attempts = attempts + 1, "
        "started_at = COALESCE(started_at, :now), error = NULL, claim_key = :k "
        "WHERE id = :id RETURNING id, attempts, spec_hash"),
        {"w": worker, "tok": token, "now": now, "exp": now + lease_seconds,
         "k": key, "id": picked[0].id}).fetchone()
    _event(conn, r.id, worker, "claimed", {"attempt": r.attempts, **(detail or {})}, at=now)
    return _answer(conn, r, token)


def _answer(conn, r, token, again=False):
    spec = expand(conn, conn.execute(text(
        "SELECT spec_json FROM experiments WHERE spec_hash = :h"),
        {"h": r.spec_hash}).scalar_one())
    out = {"id": r.id, "attempts": r.attempts, "spec_hash": r.spec_hash,
           "spec_json": spec, "lease_token": token}
    if again:
        out["again"] = True
    return out


def claimable_engines(conn, engines, take_expired=True, now=None):
    """The engine identities among `engines` for which a claim would find a job now
    (reads only; what wakes long-poll claims on SQLite and after a lease expired)."""
    now = db_now(conn) if now is None else now
    return {e for e in engines if _candidates(conn, e, now, take_expired, lock=False)}


def waiting_by_engine(conn):
    """engine identity → number of queued jobs (why a worker of another one is idle)."""
    return dict(conn.execute(text(
        "SELECT engine_version, COUNT(*) FROM jobs WHERE state = 'queued' "
        "GROUP BY engine_version")).fetchall())


def claimable(conn, now=None):
    """True if a claim of any engine identity would find a job now (reads only)."""
    now = db_now(conn) if now is None else now
    # in the claim index's order, so that it is read (not the whole table)
    for sql in ("SELECT 1 FROM jobs WHERE state = 'queued' AND reused_from IS NULL "
                "AND waits_for_stage IS NULL AND attempts < max_attempts AND (lease_token IS NULL OR "
                "lease_expires_at IS NULL OR lease_expires_at < :now) "
                "ORDER BY engine_version, priority DESC, created_at, seq, id LIMIT 1",
                "SELECT 1 FROM jobs WHERE state = 'running' AND lease_expires_at < :now "
                "AND reused_from IS NULL AND attempts < max_attempts LIMIT 1"):
        if conn.execute(text(sql), {"now": now}).fetchone() is not None:
            return True
    return False
