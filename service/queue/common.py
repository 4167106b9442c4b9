"""What every part of the queue shares: the state names, the job columns, ids, the
database's clock, a job's event line and the chunked IN (…) parameters."""

import json
import secrets

from sqlalchemy import text

from engine.identity import ENGINE_IDENTITY as ENGINE_VERSION

from ..models import JobState

QUEUED, RUNNING = JobState.queued.value, JobState.running.value
SUCCEEDED, FAILED, CANCELLED = (JobState.succeeded.value, JobState.failed.value,
                                JobState.cancelled.value)

JOB_COLUMNS = ("id, sweep_id, spec_hash, engine_version, state, priority, attempts, "
               "max_attempts, lease_owner, lease_expires_at, heartbeat_at, progress, phase, "
               "message, error, params, seq, created_at, started_at, finished_at, "
               "result_path, result_checksum, summary_json, reused_from, suspect")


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


def _in_chunks(values, size):
    """(":h0, :h1, …", {"h0": v0, …}) for each run of `size` values: the bound
    parameters of an `IN (…)` clause, kept under the databases' parameter limits."""
    for k in range(0, len(values), size):
        chunk = values[k:k + size]
        yield (", ".join(f":h{i}" for i in range(len(chunk))),
               {f"h{i}": v for i, v in enumerate(chunk)})
