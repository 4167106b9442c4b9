"""The service's sweep over running jobs: leases that expired go back to the queue (or
fail past the attempt limit), and jobs past the wall-time limit fail; a job's running
time is summed from its events, so it survives worker restarts."""

import json

from sqlalchemy import text

from .common import _event, db_now


# events that end a claim's running interval (a later claim ends it too)
_RUN_ENDS = ("released", "requeued", "failed", "cancelled", "succeeded")


def running_seconds(conn, job_id, now=None):
    """A job's accumulated running time since it was queued or last retried: the sum
    over its claims of the time to the claim's end — its last heartbeat if its lease
    expired — from job_events, so it survives worker restarts."""
    now = db_now(conn) if now is None else now
    rows = conn.execute(text("SELECT at, event, detail FROM job_events WHERE job_id = :id "
                             "ORDER BY id"), {"id": job_id}).fetchall()
    total, since = 0.0, None
    for at, ev, detail in rows:
        d = json.loads(detail) if detail else None
        beat = d.get("heartbeat_at") if isinstance(d, dict) else None
        at = min(at, beat) if isinstance(beat, (int, float)) else at
        if ev == "retried":
            total, since = 0.0, None
        elif ev == "claimed":
            total += 0.0 if since is None else at - since
            since = at
        elif ev in _RUN_ENDS and since is not None:
            total, since = total + at - since, None
    return total + (0.0 if since is None else max(0.0, now - since))


def lapsing(conn, engine, stale_seconds, now=None):
    """Running jobs of this engine identity whose lease is lapsing — expired, or not
    renewed for `stale_seconds` (their worker stopped heartbeating) — and that will be
    queued again once it is out (attempts left): what a burst worker waits for (reads
    only)."""
    now = db_now(conn) if now is None else now
    return conn.execute(text(
        "SELECT COUNT(*) FROM jobs WHERE state = 'running' AND engine_version = :v "
        "AND attempts < max_attempts AND (lease_expires_at < :now OR heartbeat_at < :cut)"),
        {"v": engine, "now": now, "cut": now - stale_seconds}).scalar()


def overtime_jobs(conn, wall_seconds, now=None, beat_slack=None):
    """(id, running seconds) of the running jobs past wall_seconds (reads only). With
    beat_slack, an open claim counts only until beat_slack after its last heartbeat (a
    killed worker's claim stops counting then, not when its lease expires)."""
    now = db_now(conn) if now is None else now
    # accumulated time <= now - started_at (the first claim), so only these can be over
    candidates = conn.execute(text(
        "SELECT id, heartbeat_at FROM jobs WHERE state = 'running' "
        "AND started_at < :cut"), {"cut": now - wall_seconds}).fetchall()
    ran = [(r.id, running_seconds(conn, r.id, now if beat_slack is None or
                                  r.heartbeat_at is None else
                                  min(now, r.heartbeat_at + beat_slack)))
           for r in candidates]
    return [(jid, t) for jid, t in ran if t > wall_seconds]


def fail_overtime(conn, wall_seconds, actor="service", now=None, beat_slack=None):
    """Running jobs whose accumulated running time passed wall_seconds fail with that
    reason (their worker sees it at its next heartbeat and ends the child; the lease is
    kept until it confirms). Returns the failed ids."""
    now = db_now(conn) if now is None else now
    failed = []
    for jid, ran in overtime_jobs(conn, wall_seconds, now, beat_slack):
        error = (f"wall-time limit: the job ran {ran:.1f} s in total, more than "
                 f"job_wall_seconds = {wall_seconds:g} s (WETDEM_JOB_WALL_SECONDS)")
        r = conn.execute(text(
            "UPDATE jobs SET state = 'failed', error = :err, finished_at = :now "
            "WHERE id = :id AND state = 'running' RETURNING id"),
            {"err": error, "now": now, "id": jid}).fetchone()
        if r is not None:
            _event(conn, jid, actor, "failed", {"error": error, "reason": "wall time"},
                   at=now)
            failed.append(jid)
    return failed


def requeue_expired(conn, actor="service", now=None, wall_seconds=None, beat_slack=None):
    """Running jobs whose lease expired: back to the queue, or failed past the attempt
    limit with their last error; with wall_seconds, also those past the wall-time limit
    (fail_overtime). Returns (requeued ids, failed ids)."""
    now = db_now(conn) if now is None else now
    overtime = [] if wall_seconds is None else fail_overtime(conn, wall_seconds, actor, now,
                                                              beat_slack)
    requeued = conn.execute(text(
        "UPDATE jobs SET state = 'queued', lease_owner = NULL, lease_token = NULL, "
        "lease_expires_at = NULL "
        "WHERE state = 'running' AND lease_expires_at < :now AND attempts < max_attempts "
        "RETURNING id, heartbeat_at"), {"now": now}).fetchall()
    failed = conn.execute(text(
        "UPDATE jobs SET state = 'failed', finished_at = :now, lease_token = NULL, "
        "lease_expires_at = NULL, error = COALESCE(error, "
        "'lease expired: the worker stopped heartbeating') "
        "WHERE state = 'running' AND lease_expires_at < :now AND attempts >= max_attempts "
        "RETURNING id, heartbeat_at"), {"now": now}).fetchall()
    # heartbeat_at: the claim's last sign of life, where its running time ends
    for jid, beat in requeued:
        _event(conn, jid, actor, "requeued", {"reason": "lease expired",
                                              "heartbeat_at": beat}, at=now)
    for jid, beat in failed:
        _event(conn, jid, actor, "failed", {"reason": "lease expired, attempts used up",
                                            "heartbeat_at": beat}, at=now)
    return [r.id for r in requeued], overtime + [r.id for r in failed]
