"""The job queue: every statement about jobs' states lives here (design.md "The queue").

Each operation is one transaction: the state change (one UPDATE … RETURNING, or an
INSERT) and its line in the append-only job_events log. A worker's writes about a job
(heartbeat, finish, fail, release) carry its lease token in the WHERE clause, so a worker
that lost its lease — expired, or the job was cancelled — changes nothing.

Claims are one atomic statement: on SQLite `UPDATE … WHERE id = (SELECT … LIMIT 1)
RETURNING …` inside BEGIN IMMEDIATE; on PostgreSQL the same through a CTE with
`FOR UPDATE SKIP LOCKED`. A claim also takes running jobs whose lease expired.

A job taken from its worker by someone else (cancelled, or failed by the wall-time limit)
keeps its lease token and expiry: retried, it stays queued but is not claimable until
that worker confirms its child gone (`child_ended` clears the lease) or the lease
expires — so a job never has two live children.
"""

import json
import secrets

from sqlalchemy import text

from engine.identity import ENGINE_IDENTITY as ENGINE_VERSION

from .models import FINISHED, JobState

QUEUED, RUNNING = JobState.queued.value, JobState.running.value
SUCCEEDED, FAILED, CANCELLED = (JobState.succeeded.value, JobState.failed.value,
                                JobState.cancelled.value)

JOB_COLUMNS = ("id, sweep_id, spec_hash, engine_version, state, priority, attempts, "
               "max_attempts, lease_owner, lease_expires_at, heartbeat_at, progress, phase, "
               "message, error, params, seq, created_at, started_at, finished_at, "
               "result_path, result_checksum, summary_json, reused_from")


def new_id(kind):
    """IDs carry their kind: j… jobs, s… sweeps, c… schedules."""
    return kind + secrets.token_hex(8)


def _event(conn, job_id, actor, event, detail=None, at=None):
    conn.execute(text("INSERT INTO job_events (job_id, at, actor, event, detail) "
                      "VALUES (:j, :at, :actor, :event, :detail)"),
                 {"j": job_id, "at": db_now(conn) if at is None else at, "actor": actor, "event": event,
                  "detail": None if detail is None else json.dumps(detail)})


def db_now(conn):
    """The database's clock in epoch seconds: leases, heartbeats and events are stamped
    with it, never with a worker's clock (PostgreSQL now(), SQLite julianday('now'))."""
    if conn.dialect.name == "postgresql":
        sql = "SELECT EXTRACT(EPOCH FROM now())"
    else:
        sql = "SELECT (julianday('now') - 2440587.5) * 86400.0"
    return float(conn.execute(text(sql)).scalar())


def _row(r):
    if r is None:
        return None
    d = dict(r._mapping)
    if isinstance(d.get("params"), str):
        d["params"] = json.loads(d["params"])
    return d


# ------------------------------------------------------------------ submitting


def store_experiments(conn, specs):
    """Insert (spec_hash, canonical JSON) pairs that are not stored yet."""
    now = db_now(conn)
    rows = [{"h": h, "s": s, "t": now} for h, s in specs]
    if not rows:
        return
    if conn.dialect.name == "sqlite":
        sql = ("INSERT OR IGNORE INTO experiments (spec_hash, spec_json, created_at) "
               "VALUES (:h, :s, :t)")
    else:
        sql = ("INSERT INTO experiments (spec_hash, spec_json, created_at) "
               "VALUES (:h, :s, :t) ON CONFLICT (spec_hash) DO NOTHING")
    conn.execute(text(sql), rows)


def _in_chunks(values, size):
    """(":h0, :h1, …", {"h0": v0, …}) for each run of `size` values: the bound
    parameters of an `IN (…)` clause, kept under the databases' parameter limits."""
    for k in range(0, len(values), size):
        chunk = values[k:k + size]
        yield (", ".join(f":h{i}" for i in range(len(chunk))),
               {f"h{i}": v for i, v in enumerate(chunk)})


def reusable_results(conn, hashes):
    """spec_hash → the oldest succeeded job of this engine version with its result."""
    if not hashes:
        return {}
    out = {}
    for marks, params in _in_chunks(list(set(hashes)), 500):
        rows = conn.execute(text(
            f"SELECT id, spec_hash, result_path, result_checksum, summary_json FROM jobs "
            f"WHERE state = 'succeeded' AND engine_version = :v AND spec_hash IN ({marks}) "
            f"AND reused_from IS NULL ORDER BY finished_at, id"),
            {"v": ENGINE_VERSION, **params}).fetchall()
        for r in rows:
            out.setdefault(r.spec_hash, r)
    return out


def enqueue(conn, jobs, actor, sweep_id=None, force=False, max_attempts=3):
    """Insert jobs: dicts with spec_hash, spec_json, priority, params. A job whose
    (spec hash, engine version) already succeeded is created succeeded, sharing that
    result (`reused_from`), unless force; one whose twin is queued or running (or
    earlier in this batch) is created queued and attached to it (`reused_from`,
    settle_attached), unless force. Returns the new job rows."""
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
               "seq": seq, "created_at": now, "state": QUEUED, "progress": 0.0,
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
    return rows


# ------------------------------------------------------------------ workers


def claim(conn, worker, lease_seconds, now=None, engine=ENGINE_VERSION,
          take_expired=True, detail=None):
    """Take the most urgent queued job of engine identity `engine` whose last lease is
    void (cleared or expired), or (take_expired) a running one whose lease expired.
    Returns the job (with its new lease_token and spec_json) or None."""
    now = db_now(conn) if now is None else now
    token = secrets.token_hex(16)
    args = {"w": worker, "tok": token, "now": now, "exp": now + lease_seconds, "v": engine}
    expired = "OR (state = 'running' AND lease_expires_at < :now)" if take_expired else ""
    pick = ("SELECT id FROM jobs WHERE ((state = 'queued' AND (lease_token IS NULL "
            "OR lease_expires_at IS NULL OR lease_expires_at < :now)) "
            f"{expired}) AND attempts < max_attempts AND engine_version = :v "
            "AND reused_from IS NULL "
            "ORDER BY priority DESC, created_at, seq, id LIMIT 1")
    sets = ("state = 'running', lease_owner = :w, lease_token = :tok, "
            "lease_expires_at = :exp, heartbeat_at = :now, attempts = attempts + 1, "
            "started_at = COALESCE(started_at, :now), error = NULL")
    if conn.dialect.name == "postgresql":
        sql = (f"WITH c AS ({pick} FOR UPDATE SKIP LOCKED) UPDATE jobs SET {sets} "
               f"FROM c WHERE jobs.id = c.id RETURNING jobs.id, jobs.attempts, "
               f"jobs.spec_hash")
    else:
        sql = f"UPDATE jobs SET {sets} WHERE id = ({pick}) RETURNING id, attempts, spec_hash"
    r = conn.execute(text(sql), args).fetchone()
    if r is None:
        return None
    spec = conn.execute(text("SELECT spec_json FROM experiments WHERE spec_hash = :h"),
                        {"h": r.spec_hash}).scalar_one()
    _event(conn, r.id, worker, "claimed", {"attempt": r.attempts, **(detail or {})}, at=now)
    return {"id": r.id, "attempts": r.attempts, "spec_hash": r.spec_hash,
            "spec_json": spec, "lease_token": token}


def waiting_by_engine(conn):
    """engine identity → number of queued jobs (why a worker of another one is idle)."""
    return dict(conn.execute(text(
        "SELECT engine_version, COUNT(*) FROM jobs WHERE state = 'queued' "
        "GROUP BY engine_version")).fetchall())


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


def finish(conn, job_id, token, worker, result_path, checksum, summary_json, now=None):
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
    return r is not None


def fail(conn, job_id, token, worker, error, now=None):
    """The engine raised: the job fails with that error (a deterministic failure is not
    retried; use retry after fixing the cause)."""
    now = db_now(conn) if now is None else now
    r = conn.execute(text(
        "UPDATE jobs SET state = 'failed', error = :err, finished_at = :now, "
        "lease_token = NULL, lease_expires_at = NULL "
        "WHERE id = :id AND lease_token = :tok AND state = 'running' RETURNING id"),
        {"err": error, "now": now, "id": job_id, "tok": token}).fetchone()
    if r is not None:
        _event(conn, job_id, worker, "failed", {"error": error[-2000:]}, at=now)
    return r is not None


def release(conn, job_id, token, worker, reason="worker stopping"):
    """Give a running job back to the queue (SIGTERM): another worker resumes it from
    its checkpoint; the attempt does not count."""
    r = conn.execute(text(
        "UPDATE jobs SET state = 'queued', lease_owner = NULL, lease_token = NULL, "
        "lease_expires_at = NULL, attempts = attempts - 1 "
        "WHERE id = :id AND lease_token = :tok AND state = 'running' RETURNING id"),
        {"id": job_id, "tok": token}).fetchone()
    if r is not None:
        _event(conn, job_id, worker, "released", {"reason": reason})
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


def retry(conn, job_id, actor):
    """Failed or cancelled → queued with fresh attempts. Returns (changed, state); state
    is None if there is no such job."""
    r = conn.execute(text(
        "UPDATE jobs SET state = 'queued', attempts = 0, error = NULL, finished_at = NULL, "
        "progress = 0.0, phase = NULL, message = NULL "
        "WHERE id = :id AND state IN ('failed', 'cancelled') RETURNING id"),
        {"id": job_id}).fetchone()
    if r is not None:
        _event(conn, job_id, actor, "retried")
        return True, QUEUED
    return False, conn.execute(text("SELECT state FROM jobs WHERE id = :id"),
                               {"id": job_id}).scalar()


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
    """Remove a finished or cancelled sweep and its jobs. Returns the result paths no
    remaining job uses (for the caller to delete), or None if jobs are still active."""
    active = conn.execute(text(
        "SELECT COUNT(*) FROM jobs WHERE sweep_id = :s AND state IN ('queued', 'running')"),
        {"s": sweep_id}).scalar()
    if active:
        return None
    paths = set(conn.execute(text(
        "SELECT DISTINCT result_path FROM jobs WHERE sweep_id = :s "
        "AND result_path IS NOT NULL"), {"s": sweep_id}).scalars().all())
    conn.execute(text("DELETE FROM job_events WHERE job_id IN "
                      "(SELECT id FROM jobs WHERE sweep_id = :s)"), {"s": sweep_id})
    conn.execute(text("DELETE FROM jobs WHERE sweep_id = :s"), {"s": sweep_id})
    conn.execute(text("DELETE FROM sweeps WHERE id = :s"), {"s": sweep_id})
    still = set(conn.execute(text(
        "SELECT DISTINCT result_path FROM jobs WHERE result_path IS NOT NULL")).scalars())
    return sorted(paths - still)


# ------------------------------------------------------------------ reading


def get_job(conn, job_id):
    return _row(conn.execute(text(f"SELECT {JOB_COLUMNS} FROM jobs WHERE id = :id"),
                             {"id": job_id}).fetchone())


def list_jobs(conn, state=None, sweep=None, limit=1000):
    where, args = [], {"lim": limit}
    if state:
        where.append("state = :state")
        args["state"] = state
    if sweep:
        where.append("sweep_id = :sweep")
        args["sweep"] = sweep
    cond = ("WHERE " + " AND ".join(where)) if where else ""
    rows = conn.execute(text(f"SELECT {JOB_COLUMNS} FROM jobs {cond} "
                             f"ORDER BY created_at DESC, seq DESC LIMIT :lim"), args)
    return [_row(r) for r in rows]


def job_events(conn, job_id):
    rows = conn.execute(text("SELECT at, actor, event, detail FROM job_events "
                             "WHERE job_id = :id ORDER BY id"), {"id": job_id})
    return [{"at": r.at, "actor": r.actor, "event": r.event,
             "detail": json.loads(r.detail) if r.detail else None} for r in rows]


def spec_of(conn, spec_hash):
    return conn.execute(text("SELECT spec_json FROM experiments WHERE spec_hash = :h"),
                        {"h": spec_hash}).scalar()


SWEEP_COLUMNS = "id, name, n_jobs, varied, cancelled, created_at"


def get_sweep(conn, sweep_id):
    return conn.execute(text(f"SELECT {SWEEP_COLUMNS} FROM sweeps WHERE id = :id"),
                        {"id": sweep_id}).fetchone()


def list_sweeps(conn, limit=200):
    return conn.execute(text(f"SELECT {SWEEP_COLUMNS} FROM sweeps "
                             f"ORDER BY created_at DESC, id DESC LIMIT :lim"),
                        {"lim": limit}).fetchall()


def sweep_counts(conn, sweep_id):
    rows = conn.execute(text("SELECT state, COUNT(*) AS n, SUM(progress) AS p FROM jobs "
                             "WHERE sweep_id = :s GROUP BY state"), {"s": sweep_id})
    counts = {s.value: 0 for s in JobState}
    progress = 0.0
    for r in rows:
        counts[r.state] = r.n
        progress += float(r.p or 0.0) if r.state not in FINISHED else float(r.n)
    return counts, progress



def sweep_result_rows(conn, sweep_id, fields, compression=False):
    """The tidy rows of a sweep, lean: one row per (job, wetting entry) in seq order —
    id, state, params, seq, result_checksum, the job's number of warnings and `vals`,
    the list of the wetting entry's `fields` (dotted paths inside it, e.g.
    "fractal_after.B"), picked by the database from the summary JSON (json_each /
    json_array_elements), so that Python parses a few numbers, not 8 KB per job. A job
    without results has one row with vals None. With compression, also the summary's
    `compression` curve (JSON text). Rows as the driver gives them (attribute access;
    params and vals as JSON text, or params decoded by the PostgreSQL driver)."""
    for f in fields:
        if not all(part.isidentifier() for part in f.split(".")):
            raise ValueError(f"not a field path: {f!r}")
    pg = conn.dialect.name == "postgresql"
    if pg:
        pick = ", ".join("w.value" + "".join(f" -> '{p}'" for p in f.split("."))
                         for f in fields)
        cols = (f"json_build_array({pick})::text AS vals, "
                f"json_array_length(j.summary_json::json -> 'warnings') AS n_warnings")
        source = ("jobs j LEFT JOIN LATERAL json_array_elements(j.summary_json::json -> "
                  "'wetting') WITH ORDINALITY AS w(value, k) ON true")
        curve = "(j.summary_json::json -> 'compression')::text"
    else:
        pick = ", ".join(f"'$.{f}'" for f in fields)
        cols = (f"CASE WHEN w.value IS NULL THEN NULL ELSE json_extract(w.value, {pick}) "
                f"END AS vals, json_array_length(j.summary_json, '$.warnings') AS n_warnings")
        source = "jobs j LEFT JOIN json_each(j.summary_json, '$.wetting') w"
        curve = "json_extract(j.summary_json, '$.compression')"
    if compression:
        cols += f", {curve} AS compression"
    rows = conn.execute(text(
        f"SELECT j.id, j.state, j.params, j.seq, j.result_checksum, {cols} FROM {source} "
        f"WHERE j.sweep_id = :s ORDER BY j.seq, j.id, {'w.k' if pg else 'w.key'}"),
        {"s": sweep_id})
    return rows.all()


def sweep_results_mark(conn, sweep_id):
    """(succeeded jobs, latest finish among them) of a sweep: a job that succeeded stays
    so, so this pair changes exactly when the results of the sweep do (figure caches)."""
    r = conn.execute(text("SELECT COUNT(*) AS n_done, MAX(finished_at) AS last_done FROM jobs "
                          "WHERE sweep_id = :s AND state = 'succeeded'"),
                     {"s": sweep_id}).one()
    return int(r.n_done), float(r.last_done or 0.0)


# ------------------------------------------------------------------ stage cache, in flight
#
# A stage lease says that a running job computes a stage state (engine/stage_keys.py)
# now; it is valid while that job's own lease is (state running, same lease token, not
# expired), so a job cancelled, finished or whose worker died holds none: the next job
# that asks for the stage takes it over. A job submitted while a job with the same spec
# and engine is queued or running attaches to it (queued, `reused_from` = that job,
# not claimable) and finishes with its result; if that job fails or is cancelled, the
# attached job is detached and runs on its own (`settle_attached`).

_LEASE_VALID = ("EXISTS (SELECT 1 FROM jobs j WHERE j.id = stage_leases.job_id "
                "AND j.lease_token = stage_leases.lease_token AND j.state = 'running' "
                "AND j.lease_expires_at >= :now)")


def lease_stages(conn, job_id, token, keys, now=None):
    """Job `job_id` (holding lease `token`) leases each of `keys` that no running job
    computes now. Returns key → id of the job that holds it, for the keys held by
    another job."""
    now = db_now(conn) if now is None else now
    keys = sorted(set(keys))
    mine = conn.execute(text(
        "SELECT 1 FROM jobs WHERE id = :id AND lease_token = :tok AND state = 'running'"),
        {"id": job_id, "tok": token}).fetchone() is not None
    held = {}
    for k in range(0, len(keys), 400):
        chunk = keys[k:k + 400]
        params = {f"k{i}": key for i, key in enumerate(chunk)}
        marks = ", ".join(f":k{i}" for i in range(len(chunk)))
        conn.execute(text(f"DELETE FROM stage_leases WHERE key IN ({marks}) "
                          f"AND NOT {_LEASE_VALID}"), {"now": now, **params})
        if mine:
            conn.execute(text(
                "INSERT INTO stage_leases (key, job_id, lease_token, leased_at) "
                "VALUES (:key, :id, :tok, :now) ON CONFLICT (key) DO NOTHING"),
                [{"key": key, "id": job_id, "tok": token, "now": now} for key in chunk])
        rows = conn.execute(text(
            f"SELECT key, job_id FROM stage_leases WHERE key IN ({marks}) "
            f"AND NOT (job_id = :id AND lease_token = :tok)"),
            {"id": job_id, "tok": token, **params}).fetchall()
        held.update({r.key: r.job_id for r in rows})
    return held


def stage_leases(conn, job_id=None):
    """The valid stage leases: key → job id (of one job, if given)."""
    rows = conn.execute(text(f"SELECT key, job_id FROM stage_leases WHERE {_LEASE_VALID}"
                             + (" AND job_id = :id" if job_id else "")),
                        {"now": db_now(conn), "id": job_id}).fetchall()
    return {r.key: r.job_id for r in rows}


def job_force(conn, job_id):
    """True if the job was submitted with force (it bypasses the stage cache too)."""
    return bool(conn.execute(text("SELECT force FROM jobs WHERE id = :id"),
                             {"id": job_id}).scalar())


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


def settle_attached(conn, actor="service", now=None):
    """Attached jobs whose job finished: succeeded with its result, or (it failed, was
    cancelled or is gone) detached to run on their own; the others follow its progress.
    Also drops stage leases that are void. Returns (succeeded ids, detached ids)."""
    now = db_now(conn) if now is None else now
    rows = conn.execute(text(
        "SELECT a.id, a.reused_from, s.state, s.result_path, s.result_checksum, "
        "s.summary_json FROM jobs a LEFT JOIN jobs s ON s.id = a.reused_from "
        "WHERE a.state = 'queued' AND a.reused_from IS NOT NULL "
        "AND (s.id IS NULL OR s.state IN ('succeeded', 'failed', 'cancelled'))")).fetchall()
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
    conn.execute(text(
        "UPDATE jobs SET progress = COALESCE((SELECT s.progress FROM jobs s "
        "WHERE s.id = jobs.reused_from), progress) WHERE state = 'queued' AND reused_from IS NOT NULL"))
    conn.execute(text(f"DELETE FROM stage_leases WHERE NOT {_LEASE_VALID}"), {"now": now})
    return done, detached


def claimable(conn, now=None):
    """True if a claim would find a job now (reads only; the same condition as claim)."""
    now = db_now(conn) if now is None else now
    return conn.execute(text(
        "SELECT 1 FROM jobs WHERE ((state = 'queued' AND (lease_token IS NULL "
        "OR lease_expires_at IS NULL OR lease_expires_at < :now)) OR (state = 'running' "
        "AND lease_expires_at < :now)) AND attempts < max_attempts "
        "AND reused_from IS NULL LIMIT 1"), {"now": now}).fetchone() is not None
