"""The job lifecycle: submitting (enqueue), a worker's heartbeat, finish, fail,
release, child_ended and events, all fenced by the lease token; users' cancel, retry,
cancel_sweep and delete_sweep."""

import json

from sqlalchemy import text

from .common import CANCELLED, ENGINE_VERSION, QUEUED, SUCCEEDED, _event, db_now, new_id
from .results_table import copy_results, drop_results, store_results
from .reuse import inflight_jobs, reusable_results
from .spec_store import store_experiments
from .stage_waits import stage_holder, wait_reason


# ------------------------------------------------------------------ submitting


def enqueue(conn, jobs, actor, sweep_id=None, force=False, max_attempts=3, seq_start=0):
    """Insert jobs: dicts with spec_hash, spec_json, priority, params. A job whose
    (spec hash, engine version) already succeeded is created succeeded, sharing that
    result (`reused_from`), unless force; one whose twin is queued or running (or
    earlier in this batch) is created queued and attached to it (`reused_from`,
    settle_attached), unless force. seq_start: the first job's seq (an extension
    continues its sweep's order). Returns the new job rows."""
    store_experiments(conn, [(j["spec_hash"], j["spec_json"]) for j in jobs])
    reuse = {} if force else reusable_results(conn, [j["spec_hash"] for j in jobs])
    inflight = {} if force else inflight_jobs(conn, [j["spec_hash"] for j in jobs])
    now = db_now(conn)
    rows, events = [], []
    for seq, j in enumerate(jobs):
        jid = new_id("j")
        prev = reuse.get(j["spec_hash"])
        row = {"id": jid, "sweep_id": sweep_id, "spec_hash": j["spec_hash"],
               "engine_version": ENGINE_VERSION, "priority": int(j.get("priority", 0)),
               "max_attempts": max_attempts, "params": json.dumps(j.get("params", {})),
               "seq": seq_start + seq, "created_at": now, "state": QUEUED, "progress": 0.0,
               "finished_at": None, "result_path": None, "result_checksum": None,
               "summary_json": None, "reused_from": None, "phase": None}
        twin = None if prev is not None else inflight.get(j["spec_hash"])
        row["force"] = bool(force)
        if prev is not None:
            row.update(state=SUCCEEDED, progress=1.0, finished_at=now,
                       result_path=prev.result_path, result_checksum=prev.result_checksum,
                       summary_json=prev.summary_json, reused_from=prev.id, phase="reused")
        elif twin is not None:
            row.update(reused_from=twin, phase=f"waiting for job {twin} (the same spec)")
        elif not force:
            inflight[j["spec_hash"]] = jid
        rows.append(row)
        events.append({"j": jid, "at": now, "actor": actor,
                       "event": "reused" if prev is not None else
                       "attached" if twin is not None else "queued",
                       "detail": json.dumps({"from": prev.id} if prev is not None else
                                            {"to": twin} if twin is not None else
                                            {"force": bool(force)})})
    conn.execute(text(
        "INSERT INTO jobs (id, sweep_id, spec_hash, engine_version, state, priority, "
        "attempts, max_attempts, progress, phase, params, seq, created_at, finished_at, "
        "result_path, result_checksum, summary_json, reused_from, force) VALUES (:id, "
        ":sweep_id, :spec_hash, :engine_version, :state, :priority, 0, :max_attempts, "
        ":progress, :phase, :params, :seq, :created_at, :finished_at, :result_path, "
        ":result_checksum, :summary_json, :reused_from, :force)"), rows)
    conn.execute(text("INSERT INTO job_events (job_id, at, actor, event, detail) "
                      "VALUES (:j, :at, :actor, :event, :detail)"), events)
    copy_results(conn, [(r["id"], r["reused_from"]) for r in rows
                        if r["state"] == SUCCEEDED and r["reused_from"]])
    return rows


# ------------------------------------------------------------------ workers


def holds_lease(conn, job_id, token):
    """True if `token` is the job's lease and the job runs: takes the row's write lock
    until the transaction ends (a file stored meanwhile cannot race a new claim)."""
    return conn.execute(text(
        "UPDATE jobs SET lease_owner = lease_owner WHERE id = :id AND lease_token = :tok "
        "AND state = 'running' RETURNING id"), {"id": job_id, "tok": token}).fetchone() \
        is not None


def heartbeat(conn, job_id, token, lease_seconds, progress=None, phase=None, message=None,
              now=None):
    """Renew the lease and report progress. False: the lease is lost (expired and taken,
    or cancelled) — stop working on the job."""
    now = db_now(conn) if now is None else now
    r = conn.execute(text(
        "UPDATE jobs SET lease_expires_at = :exp, heartbeat_at = :now, "
        "progress = COALESCE(:p, progress), phase = COALESCE(:ph, phase), "
        "message = COALESCE(:m, message) "
        "WHERE id = :id AND lease_token = :tok AND state = 'running' RETURNING id"),
        {"exp": now + lease_seconds, "now": now, "p": progress, "ph": phase, "m": message,
         "id": job_id, "tok": token}).fetchone()
    return r is not None


def finish(conn, job_id, token, worker, result_path, checksum, summary_json, now=None,
           results=None):
    """results: the job's rows of the results table (service/sweeps/result_rows.py)."""
    now = db_now(conn) if now is None else now
    r = conn.execute(text(
        "UPDATE jobs SET state = 'succeeded', progress = 1.0, phase = 'done', "
        "finished_at = :now, result_path = :path, result_checksum = :sum, "
        "summary_json = :summary, message = NULL, lease_token = NULL, lease_expires_at = NULL "
        "WHERE id = :id AND lease_token = :tok AND state = 'running' RETURNING id"),
        {"now": now, "path": result_path, "sum": checksum, "summary": summary_json,
         "id": job_id, "tok": token}).fetchone()
    if r is not None:
        _event(conn, job_id, worker, "succeeded", {"checksum": checksum}, at=now)
        if results is not None:
            store_results(conn, job_id, results)
    return r is not None


def fail(conn, job_id, token, worker, error, now=None, retry=False):
    """The engine raised: the job fails with that error (a deterministic failure is not
    retried; use retry after fixing the cause). retry: the failure is not the job's (its
    process was killed by a signal): it is queued again, the attempt counted, with the
    reason as its message and in a `requeued` event, or fails once its attempts are used
    up. Returns the job's state now ("failed" or "queued"), None if the lease is lost."""
    now = db_now(conn) if now is None else now
    if retry:
        r = conn.execute(text(
            "UPDATE jobs SET state = 'queued', message = :err, lease_owner = NULL, "
            "lease_token = NULL, lease_expires_at = NULL "
            "WHERE id = :id AND lease_token = :tok AND state = 'running' "
            "AND attempts < max_attempts RETURNING attempts"),
            {"err": error[:2000], "id": job_id, "tok": token}).fetchone()
        if r is not None:
            _event(conn, job_id, worker, "requeued", {"reason": error[-2000:],
                                                      "attempt": r.attempts}, at=now)
            return "queued"
    r = conn.execute(text(
        "UPDATE jobs SET state = 'failed', error = :err, finished_at = :now, "
        "lease_token = NULL, lease_expires_at = NULL "
        "WHERE id = :id AND lease_token = :tok AND state = 'running' RETURNING id"),
        {"err": error, "now": now, "id": job_id, "tok": token}).fetchone()
    if r is not None:
        _event(conn, job_id, worker, "failed", {"error": error[-2000:]}, at=now)
    return "failed" if r is not None else None


def release(conn, job_id, token, worker, reason="worker stopping", wait_for_stage=None):
    """Give a running job back to the queue (SIGTERM): another worker resumes it from
    its checkpoint; the attempt does not count. With `wait_for_stage` (a stage key the
    job needs and another running job computes), the job waits for it, not claimable
    until it is stored or its holder's stage lease lapses (service/queue/stage_waits.py;
    event `waiting_for_stage`); if nobody holds it any more, it is claimable at once."""
    holder = None if wait_for_stage is None else \
        stage_holder(conn, wait_for_stage, job_id)
    r = conn.execute(text(
        "UPDATE jobs SET state = 'queued', lease_owner = NULL, lease_token = NULL, "
        "lease_expires_at = NULL, attempts = attempts - 1, waits_for_stage = :w "
        "WHERE id = :id AND lease_token = :tok AND state = 'running' RETURNING id"),
        {"id": job_id, "tok": token, "w": wait_for_stage if holder else None}).fetchone()
    if r is not None:
        _event(conn, job_id, worker, "released", {"reason": reason})
        if holder is not None:
            _event(conn, job_id, worker, "waiting_for_stage",
                   {"key": wait_for_stage, "job": holder,
                    "reason": wait_reason(wait_for_stage, holder)})
    return r is not None


def child_ended(conn, job_id, token, worker, reason):
    """The worker confirms that its child for a job taken from it (cancelled, failed by
    the wall-time limit) has exited: the lease is void, a retried job claimable again."""
    r = conn.execute(text(
        "UPDATE jobs SET lease_token = NULL, lease_expires_at = NULL "
        "WHERE id = :id AND lease_token = :tok AND state <> 'running' RETURNING id"),
        {"id": job_id, "tok": token}).fetchone()
    if r is not None:
        _event(conn, job_id, worker, "ended", {"reason": reason})
    return r is not None


def record_event(conn, job_id, token, worker, event, detail=None, at=None):
    """A worker's note in a job's events (e.g. checkpoint_corrupt), written only while
    its lease token is the job's."""
    held = conn.execute(text("SELECT id FROM jobs WHERE id = :id AND lease_token = :tok"),
                        {"id": job_id, "tok": token}).fetchone()
    if held is not None:
        _event(conn, job_id, worker, event, detail, at=at)
    return held is not None


# ------------------------------------------------------------------ users


def cancel(conn, job_id, actor):
    """Queued or running → cancelled (a running job's lease is revoked: its worker sees
    that at its next heartbeat, ends the child and then clears the lease). Returns
    (changed, state); state is None if there is no such job."""
    now = db_now(conn)
    r = conn.execute(text(
        "UPDATE jobs SET state = 'cancelled', finished_at = :now "
        "WHERE id = :id AND state IN ('queued', 'running') "
        "RETURNING id"), {"id": job_id, "now": now}).fetchone()
    if r is not None:
        _event(conn, job_id, actor, "cancelled", at=now)
        return True, CANCELLED
    return False, conn.execute(text("SELECT state FROM jobs WHERE id = :id"),
                               {"id": job_id}).scalar()


def retry(conn, job_id, actor, engine=ENGINE_VERSION, served=()):
    """Failed, cancelled or suspect (succeeded, but a stage it used failed verification:
    its result is dropped, and the stages evicted are computed anew) → queued with fresh
    attempts, on its own (not attached, no result reused); a queued job keeps its place and
    gets fresh attempts. A job pinned to an engine identity that no worker has (not
    `engine`, the service's own, nor in `served`, the identities workers were seen with)
    is re-pinned to `engine`, and its `retried` event says so. Returns (changed, state);
    state is None if there is no such job."""
    row = conn.execute(text(
        "SELECT state, engine_version FROM jobs WHERE id = :id AND (state IN "
        "('failed', 'cancelled', 'queued') OR (state = 'succeeded' AND suspect = :t))"),
        {"id": job_id, "t": True}).fetchone()
    if row is None:
        return False, conn.execute(text("SELECT state FROM jobs WHERE id = :id"),
                                   {"id": job_id}).scalar()
    pin = row.engine_version
    if pin != engine and pin not in set(served):
        pin = engine
    if row.state == QUEUED:
        sql = ("UPDATE jobs SET attempts = 0, engine_version = :pin WHERE id = :id "
               "AND state = 'queued' RETURNING id")
    else:
        sql = ("UPDATE jobs SET state = 'queued', attempts = 0, error = NULL, "
               "finished_at = NULL, progress = 0.0, phase = NULL, message = NULL, "
               "suspect = :f, engine_version = :pin, "
               "reused_from = CASE WHEN state = 'succeeded' THEN NULL ELSE reused_from END, "
               "result_path = CASE WHEN state = 'succeeded' THEN NULL ELSE result_path END, "
               "result_checksum = CASE WHEN state = 'succeeded' THEN NULL "
               "ELSE result_checksum END, "
               "summary_json = CASE WHEN state = 'succeeded' THEN NULL ELSE summary_json END "
               "WHERE id = :id AND (state IN ('failed', 'cancelled') "
               "OR (state = 'succeeded' AND suspect = :t)) RETURNING id")
    if conn.execute(text(sql), {"id": job_id, "pin": pin, "t": True,
                                "f": False}).fetchone() is None:
        return False, conn.execute(text("SELECT state FROM jobs WHERE id = :id"),
                                   {"id": job_id}).scalar()
    drop_results(conn, job_id=job_id)     # its result, if it had one, is cleared
    detail = None
    if pin != row.engine_version:
        detail = {"repinned": {"from": row.engine_version, "to": pin},
                  "why": f"no worker runs engine {row.engine_version}"}
    _event(conn, job_id, actor, "retried", detail)
    return True, QUEUED


def cancel_sweep(conn, sweep_id, actor):
    now = db_now(conn)
    ids = conn.execute(text(
        "UPDATE jobs SET state = 'cancelled', finished_at = :now "
        "WHERE sweep_id = :s AND state IN ('queued', 'running') "
        "RETURNING id"), {"s": sweep_id, "now": now}).scalars().all()
    conn.execute(text("UPDATE sweeps SET cancelled = :t WHERE id = :s"),
                 {"s": sweep_id, "t": True})
    for jid in ids:
        _event(conn, jid, actor, "cancelled", {"sweep": sweep_id}, at=now)
    return list(ids)


def delete_sweep(conn, sweep_id):
    """Remove a finished or cancelled sweep and its jobs. Returns (the result paths no
    remaining job uses, the result checksums no remaining job has) for the caller to
    delete the files and the caches drawn from them, or None if jobs are still active.
    (A forced rerun's file may have the same bytes, hence the same checksum, as a
    deleted one: its caches stay.)"""
    active = conn.execute(text(
        "SELECT COUNT(*) FROM jobs WHERE sweep_id = :s AND state IN ('queued', 'running')"),
        {"s": sweep_id}).scalar()
    if active:
        return None
    mine = conn.execute(text(
        "SELECT DISTINCT result_path, result_checksum FROM jobs WHERE sweep_id = :s "
        "AND result_path IS NOT NULL"), {"s": sweep_id}).all()
    conn.execute(text("DELETE FROM job_events WHERE job_id IN "
                      "(SELECT id FROM jobs WHERE sweep_id = :s)"), {"s": sweep_id})
    drop_results(conn, sweep_id=sweep_id)
    conn.execute(text("DELETE FROM jobs WHERE sweep_id = :s"), {"s": sweep_id})
    conn.execute(text("DELETE FROM sweeps WHERE id = :s"), {"s": sweep_id})
    still = conn.execute(text(
        "SELECT DISTINCT result_path, result_checksum FROM jobs "
        "WHERE result_path IS NOT NULL")).all()
    paths = {p for p, _ in mine} - {p for p, _ in still}
    checksums = {c for _, c in mine if c} - {c for _, c in still}
    return sorted(paths), sorted(checksums)
