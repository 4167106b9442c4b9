"""Reads: jobs, their events, sweeps and their counts, the lean tidy rows of a
sweep and the mark that says when its results changed."""

import json

from sqlalchemy import text
from sqlalchemy.exc import DBAPIError

from ..models import FINISHED, JobState
from .common import JOB_COLUMNS, _row


def get_job(conn, job_id):
    return _row(conn.execute(text(f"SELECT {JOB_COLUMNS} FROM jobs WHERE id = :id"),
                             {"id": job_id}).fetchone())


def list_jobs(conn, state=None, sweep=None, limit=1000, where_spec=None):
    """Jobs newest first; where_spec: parsed `where` filters on the spec
    (service/contract/where.py), matched in SQL on the stored canonical spec."""
    where, args = [], {"lim": limit}
    if where_spec:
        from ..contract.where import sql

        cond, extra = sql(where_spec, conn.dialect.name)
        where.append(cond)
        args.update(extra)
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


SWEEP_COLUMNS = "id, name, n_jobs, varied, cancelled, created_at, study_json"


def get_sweep(conn, sweep_id):
    return conn.execute(text(f"SELECT {SWEEP_COLUMNS} FROM sweeps WHERE id = :id"),
                        {"id": sweep_id}).fetchone()


def list_sweeps(conn, limit=200):
    return conn.execute(text(f"SELECT {SWEEP_COLUMNS} FROM sweeps "
                             f"ORDER BY created_at DESC, id DESC LIMIT :lim"),
                        {"lim": limit}).fetchall()


def sweep_counts(conn, sweep_id):
    """(jobs by state, the work done in jobs): a job that ran to an end (succeeded or
    failed) counts 1, a cancelled one 0, a queued or running one its progress."""
    rows = conn.execute(text("SELECT state, COUNT(*) AS n, SUM(progress) AS p FROM jobs "
                             "WHERE sweep_id = :s GROUP BY state"), {"s": sweep_id})
    counts = {s.value: 0 for s in JobState}
    progress = 0.0
    for r in rows:
        counts[r.state] = r.n
        if r.state == JobState.cancelled.value:
            continue
        progress += float(r.p or 0.0) if r.state not in FINISHED else float(r.n)
    return counts, progress


def sweep_timing(conn, sweep_id):
    """What a sweep's ETA is made of: (its running jobs' (message, heartbeat_at,
    started_at), the wall seconds of its jobs that succeeded by computing)."""
    running = conn.execute(text(
        "SELECT message, heartbeat_at, started_at FROM jobs WHERE sweep_id = :s AND "
        "state = 'running'"), {"s": sweep_id}).fetchall()
    took = conn.execute(text(
        "SELECT finished_at - started_at AS d FROM jobs WHERE sweep_id = :s AND "
        "state = 'succeeded' AND reused_from IS NULL AND started_at IS NOT NULL AND "
        "finished_at IS NOT NULL"), {"s": sweep_id}).fetchall()
    return ([(r.message, r.heartbeat_at, r.started_at) for r in running],
            [float(r.d) for r in took if r.d is not None and r.d > 0])



def sweep_result_rows(conn, sweep_id, fields, compression=False):
    """The tidy rows of a sweep, lean: one row per (job, wetting entry) in seq order —
    id, state, params, seq, result_checksum, the job's number of warnings and `vals`,
    the list of the wetting entry's `fields` (dotted paths inside it, e.g.
    "fractal_after.B"), picked by the database from the summary JSON (json_each /
    json_array_elements), so that Python parses a few numbers, not 8 KB per job. A job
    without results has one row with vals None. With compression, also the summary's
    `compression` curve (JSON text). Rows as the driver gives them (attribute access;
    params and vals as JSON text, or params decoded by the PostgreSQL driver). None on
    PostgreSQL when a stored summary of the sweep is not JSON at all (then
    sweep_summaries gives the texts to parse in Python)."""
    for f in fields:
        if not all(part.isidentifier() for part in f.split(".")):
            raise ValueError(f"not a field path: {f!r}")
    pg = conn.dialect.name == "postgresql"
    # guarded: a stored summary of another shape (no wetting list, entries that are not
    # objects, warnings not a list) gives nulls, not an error
    if pg:
        doc = "s.doc"     # parsed once per job (OFFSET 0: not inlined into each use)
        pick = ", ".join("w.value" + "".join(f" -> '{p}'" for p in f.split("."))
                         for f in fields)
        cols = (f"CASE WHEN w.value IS NULL THEN NULL ELSE json_build_array({pick})::text "
                f"END AS vals, CASE WHEN json_typeof({doc} -> 'warnings') = 'array' THEN "
                f"json_array_length({doc} -> 'warnings') END AS n_warnings")
        source = (f"jobs j CROSS JOIN LATERAL (SELECT j.summary_json::json AS doc OFFSET 0)"
                  f" s LEFT JOIN LATERAL (SELECT e.value, e.k FROM json_array_elements("
                  f"CASE WHEN json_typeof({doc} -> 'wetting') = 'array' THEN {doc} -> "
                  f"'wetting' END) WITH ORDINALITY AS e(value, k) WHERE json_typeof(e.value)"
                  f" = 'object') w ON true")
        curve = f"({doc} -> 'compression')::text"
    else:
        doc = "CASE WHEN json_valid(j.summary_json) THEN j.summary_json END"
        pick = ", ".join(f"'$.{f}'" for f in fields)
        cols = (f"CASE WHEN w.value IS NULL THEN NULL ELSE json_extract(w.value, {pick}) "
                f"END AS vals, CASE WHEN json_type({doc}, '$.warnings') = 'array' THEN "
                f"json_array_length({doc}, '$.warnings') END AS n_warnings")
        source = (f"jobs j LEFT JOIN json_each(CASE WHEN json_type({doc}, '$.wetting') = "
                  f"'array' THEN j.summary_json END, '$.wetting') w ON w.type = 'object'")
        curve = f"json_extract({doc}, '$.compression')"
    if compression:
        cols += f", {curve} AS compression"
    query = text(
        f"SELECT j.id, j.state, j.params, j.seq, j.result_checksum, {cols} FROM {source} "
        f"WHERE j.sweep_id = :s ORDER BY j.seq, j.id, {'w.k' if pg else 'w.key'}")
    if not pg:
        return conn.execute(query, {"s": sweep_id}).all()
    try:
        with conn.begin_nested():
            return conn.execute(query, {"s": sweep_id}).all()
    except DBAPIError as exc:
        # a stored summary that is not JSON (22: data exception) or nests too deep for
        # PostgreSQL's parser (54: program limit exceeded)
        if (getattr(exc.orig, "sqlstate", None) or "")[:2] not in ("22", "54"):
            raise
        return None


def sweep_summaries(conn, sweep_id):
    """id, state, params, seq, result_checksum and summary_json of a sweep's jobs in seq
    order (what sweep_result_rows picks from, for a reader that parses it itself)."""
    return conn.execute(text(
        "SELECT id, state, params, seq, result_checksum, summary_json FROM jobs "
        "WHERE sweep_id = :s ORDER BY seq, id"), {"s": sweep_id}).all()


def sweep_results_mark(conn, sweep_id):
    """(succeeded jobs, latest finish among them) of a sweep: a job that succeeded stays
    so, so this pair changes exactly when the results of the sweep do (figure caches)."""
    r = conn.execute(text("SELECT COUNT(*) AS n_done, MAX(finished_at) AS last_done FROM jobs "
                          "WHERE sweep_id = :s AND state = 'succeeded'"),
                     {"s": sweep_id}).one()
    return int(r.n_done), float(r.last_done or 0.0)


def demand(conn, engine):
    """The work waiting for and held by workers of engine identity `engine` (what
    `wetdem slurm autoscale` sizes its fleet by): {"queued": jobs a claim could take
    (not attached to a twin, attempts left), "running": jobs running,
    "verifications": stage verifications queued or running, "other_engines":
    {identity: queued jobs} of the others}."""
    jobs = conn.execute(text(
        "SELECT engine_version, state, COUNT(*) FROM jobs WHERE (state = 'running' OR "
        "(state = 'queued' AND attempts < max_attempts AND reused_from IS NULL)) "
        "GROUP BY engine_version, state")).fetchall()
    checks = conn.execute(text(
        "SELECT COUNT(*) FROM stage_verifications WHERE engine = :e AND state IN "
        "('queued', 'running')"), {"e": engine}).scalar()
    out = {"queued": 0, "running": 0, "verifications": int(checks or 0),
           "other_engines": {}}
    for identity, state, n in jobs:
        if identity == engine:
            out[state] += int(n)
        elif state == "queued":
            out["other_engines"][identity] = int(n)
    return out


def engines_heard(conn, seconds, now=None):
    """Engine identities of the jobs claimed or heartbeated in the last `seconds` (on
    the database's clock): workers that served any replica of the database lately."""
    from .common import db_now

    now = db_now(conn) if now is None else now
    return {r[0] for r in conn.execute(text(
        "SELECT DISTINCT engine_version FROM jobs WHERE heartbeat_at > :since"),
        {"since": now - seconds})}
