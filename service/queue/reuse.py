"""Result reuse and in-flight reuse: a job whose spec (and engine) already succeeded
shares that result; one submitted while a job with the same spec and engine is queued
or running attaches to it (queued, `reused_from` = that job, not claimable) and
finishes with its result; if that job fails or is cancelled, the attached job is
detached and runs on its own (`settle_attached`)."""

from sqlalchemy import text

from .common import ENGINE_VERSION, SUCCEEDED, _event, _in_chunks, db_now
from .results_table import copy_results
from .stages import _LEASE_VALID


def reusable_results(conn, hashes):
    """spec_hash → the oldest succeeded job of this engine version with its result."""
    if not hashes:
        return {}
    out = {}
    for marks, params in _in_chunks(list(set(hashes)), 500):
        rows = conn.execute(text(
            f"SELECT id, spec_hash, result_path, result_checksum, summary_json FROM jobs "
            f"WHERE state = 'succeeded' AND engine_version = :v AND spec_hash IN ({marks}) "
            f"AND reused_from IS NULL AND suspect = :f ORDER BY finished_at, id"),
            {"v": ENGINE_VERSION, "f": False, **params}).fetchall()
        for r in rows:
            out.setdefault(r.spec_hash, r)
    return out


def inflight_jobs(conn, hashes):
    """spec_hash → the oldest queued or running job of this engine (not itself
    attached to another)."""
    out = {}
    for marks, params in _in_chunks(sorted(set(hashes)), 400):
        rows = conn.execute(text(
            f"SELECT id, spec_hash FROM jobs WHERE state IN ('queued', 'running') "
            f"AND engine_version = :v AND reused_from IS NULL AND spec_hash IN ({marks}) "
            f"ORDER BY created_at, seq, id"), {"v": ENGINE_VERSION, **params}).fetchall()
        for r in rows:
            out.setdefault(r.spec_hash, r.id)
    return out


def settle_attached(conn, actor="service", now=None, ended=None):
    """Attached jobs whose job finished: succeeded with its result, or (it failed, was
    cancelled or is gone) detached to run on their own. With `ended` (the id of the job
    that just ended), only the jobs attached to it are read and written; without (the
    sweeper's tick), all of them, and the others follow their job's progress (rows whose
    progress changed only). Also drops stage leases that are void. Returns (succeeded
    ids, detached ids)."""
    now = db_now(conn) if now is None else now
    which = "AND a.reused_from = :e " if ended is not None else ""
    rows = conn.execute(text(
        "SELECT a.id, a.reused_from, s.state, s.result_path, s.result_checksum, "
        "s.summary_json FROM jobs a LEFT JOIN jobs s ON s.id = a.reused_from "
        "WHERE a.state = 'queued' AND a.reused_from IS NOT NULL " + which +
        "AND (s.id IS NULL OR s.state IN ('succeeded', 'failed', 'cancelled'))"),
        {"e": ended}).fetchall()
    done, detached = [], []
    for r in rows:
        if r.state == SUCCEEDED:
            ok = conn.execute(text(
                "UPDATE jobs SET state = 'succeeded', progress = 1.0, phase = 'reused', "
                "message = NULL, finished_at = :now, result_path = :p, "
                "result_checksum = :c, summary_json = :s "
                "WHERE id = :id AND state = 'queued' RETURNING id"),
                {"now": now, "p": r.result_path, "c": r.result_checksum,
                 "s": r.summary_json, "id": r.id}).fetchone()
            if ok is not None:
                _event(conn, r.id, actor, "reused", {"from": r.reused_from}, at=now)
                copy_results(conn, [(r.id, r.reused_from)])
                done.append(r.id)
        else:
            ok = conn.execute(text(
                "UPDATE jobs SET reused_from = NULL, phase = NULL, message = NULL, "
                "progress = 0.0 WHERE id = :id AND state = 'queued' RETURNING id"),
                {"id": r.id}).fetchone()
            if ok is not None:
                _event(conn, r.id, actor, "detached",
                       {"from": r.reused_from, "reason": f"that job {r.state or 'is gone'}"},
                       at=now)
                detached.append(r.id)
    if ended is None:
        follow = "COALESCE((SELECT s.progress FROM jobs s WHERE s.id = jobs.reused_from), " \
                 "progress)"
        conn.execute(text(f"UPDATE jobs SET progress = {follow} WHERE state = 'queued' "
                          f"AND reused_from IS NOT NULL AND progress <> {follow}"))
    conn.execute(text(f"DELETE FROM stage_leases WHERE NOT {_LEASE_VALID}"), {"now": now})
    return done, detached
