"""Workers' notes in a job's events, bounded: at most MAX_PER_BEAT events of one
heartbeat and MAX_PER_JOB events of a job are kept, each detail at most
MAX_DETAIL_BYTES of JSON (a longer one is kept as a marker with its head); every event
not kept is counted in jobs.events_dropped, which the job view shows."""

import json

from sqlalchemy import text

from .common import db_now

MAX_PER_BEAT = 50
MAX_PER_JOB = 1000
MAX_DETAIL_BYTES = 4096
HEAD_CHARS = 2000     # of a cut detail's JSON; escaped at most 2× it stays under the cap


def bounded_detail(detail):
    """The detail as stored: itself if its JSON fits MAX_DETAIL_BYTES, else
    {"truncated": true, "bytes": its size, "head": the start of its JSON text}."""
    if detail is None:
        return None
    raw = json.dumps(detail)
    if len(raw) <= MAX_DETAIL_BYTES:
        return detail
    return {"truncated": True, "bytes": len(raw), "head": raw[:HEAD_CHARS]}


def record_worker_events(conn, job_id, token, worker, events, at=None):
    """Store a heartbeat's (event, detail) pairs while `token` is the job's lease, within
    the bounds; count the rest. Returns (kept, dropped), or None without the lease."""
    held = conn.execute(text(
        "SELECT (SELECT COUNT(*) FROM job_events WHERE job_id = :id) FROM jobs "
        "WHERE id = :id AND lease_token = :tok"), {"id": job_id, "tok": token}).fetchone()
    if held is None:
        return None
    room = max(min(MAX_PER_BEAT, MAX_PER_JOB - int(held[0])), 0)
    kept, dropped = list(events)[:room], max(len(events) - room, 0)
    if kept:
        now = db_now(conn) if at is None else at
        conn.execute(text("INSERT INTO job_events (job_id, at, actor, event, detail) "
                          "VALUES (:j, :at, :actor, :event, :detail)"), [
            {"j": job_id, "at": now, "actor": worker, "event": name,
             "detail": None if d is None else json.dumps(bounded_detail(d))}
            for name, d in kept])
    if dropped:
        conn.execute(text("UPDATE jobs SET events_dropped = events_dropped + :n "
                          "WHERE id = :id"), {"n": dropped, "id": job_id})
    return len(kept), dropped


def events_dropped(conn, job_id):
    return int(conn.execute(text("SELECT events_dropped FROM jobs WHERE id = :id"),
                            {"id": job_id}).scalar() or 0)
