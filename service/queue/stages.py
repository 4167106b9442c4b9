"""Stage leases: a running job computing a stage state (engine/stage_keys.py) holds
its key, so that no other job computes it at the same time.

A stage lease is valid while that job's own lease is (state running, same lease token,
not expired), so a job cancelled, finished or whose worker died holds none: the next job
that asks for the stage takes it over."""

from sqlalchemy import text

from .common import db_now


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
