"""Render locks (table render_locks): movie renders and exports running now, one row per
output being written, so that every service process of one database shares one limit
(WETDEM_MAX_RENDERS) and one output is rendered once however many ask for it.

A lock has an owner (a service process) and an expiry the owner renews while it works;
an expired lock counts for nothing and is taken over by the next request, so a holder
that died blocks nothing for longer than the lock period. Acquiring is serialized: by
BEGIN IMMEDIATE on SQLite, by a transaction-scoped advisory lock on PostgreSQL.
"""

from sqlalchemy import text

from .common import db_now

ACQUIRE_LOCK = 7_246_002   # pg_advisory_xact_lock key of acquire
STARTED, RENDERING, QUEUED = "started", "rendering", "queued"


def acquire(conn, key, kind, owner, limit, ttl):
    """STARTED (`owner` holds `key` now, for `ttl` seconds unless renewed), RENDERING (a
    live lock holds `key`) or QUEUED (`limit` live locks are held). Takes over an
    expired lock of `key`."""
    if conn.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": ACQUIRE_LOCK})
    now = db_now(conn)
    conn.execute(text("DELETE FROM render_locks WHERE expires_at < :now"), {"now": now})
    if conn.execute(text("SELECT 1 FROM render_locks WHERE key = :k"),
                    {"k": key}).fetchone() is not None:
        return RENDERING
    if conn.execute(text("SELECT COUNT(*) FROM render_locks")).scalar() >= limit:
        return QUEUED
    conn.execute(text(
        "INSERT INTO render_locks (key, kind, owner, pid, acquired_at, expires_at) "
        "VALUES (:k, :kind, :o, NULL, :now, :exp)"),
        {"k": key, "kind": kind, "o": owner, "now": now, "exp": now + ttl})
    return STARTED


def renew(conn, owner, ttl):
    """Extend every lock of `owner` by `ttl` from now. Returns the keys it still holds
    (a lock that expired meanwhile may have been taken over)."""
    now = db_now(conn)
    return set(conn.execute(text(
        "UPDATE render_locks SET expires_at = :exp WHERE owner = :o RETURNING key"),
        {"exp": now + ttl, "o": owner}).scalars())


def set_pid(conn, key, owner, pid):
    """Record the process that renders `key` (for the record, and /metrics)."""
    conn.execute(text("UPDATE render_locks SET pid = :p WHERE key = :k AND owner = :o"),
                 {"p": pid, "k": key, "o": owner})


def release(conn, key, owner):
    conn.execute(text("DELETE FROM render_locks WHERE key = :k AND owner = :o"),
                 {"k": key, "o": owner})


def live(conn):
    """The live locks as (key, kind, owner, pid, acquired_at, expires_at) rows."""
    return conn.execute(text(
        "SELECT key, kind, owner, pid, acquired_at, expires_at FROM render_locks "
        "WHERE expires_at >= :now ORDER BY acquired_at, key"),
        {"now": db_now(conn)}).fetchall()
