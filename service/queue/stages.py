"""Stage leases and stage provenance.

A running job computing a stage state (engine/protocol/stage_keys.py) holds its key, so that
no other job computes it at the same time. A stage lease is valid while that job's own
lease is (state running, same lease token, not expired), so a job cancelled, finished or
whose worker died holds none: the next job that asks for the stage takes it over.

Provenance: `stage_entries` says who stored each key (job, worker, client address,
engine identity; the first entry wins) and whether another worker has recomputed it
(service/queue/verify.py); `stage_uses` which job was served which blob."""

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


# ------------------------------------------------------------------ provenance


def holds_stage_lease(conn, job_id, token, key):
    """True if job `job_id`, under its lease `token` (still the running job's, checked
    here; a heartbeat merely late does not void it), holds the stage lease of `key`: no
    other job took it over meanwhile."""
    return conn.execute(text(
        "SELECT 1 FROM stage_leases s JOIN jobs j ON j.id = s.job_id WHERE s.key = :k "
        "AND s.job_id = :id AND s.lease_token = :tok AND j.lease_token = :tok "
        "AND j.state = 'running'"), {"k": key, "id": job_id, "tok": token}
    ).fetchone() is not None


def job_plan_source(conn, job_id):
    """(spec_hash, engine_version, lease_owner, suspect) of a job, or None: what its plan
    of stage keys is computed from, the worker that holds it, and whether a stage it used
    failed verification."""
    return conn.execute(text("SELECT spec_hash, engine_version, lease_owner, suspect "
                             "FROM jobs WHERE id = :id"), {"id": job_id}).fetchone()


ENTRY_COLUMNS = ("key, sha256, size, job_id, spec_hash, worker, client_addr, engine, "
                 "stored_at, status, verified_by, verified_at")


def stage_entry(conn, key):
    """The stored entry of a stage key (a dict), or None."""
    r = conn.execute(text(f"SELECT {ENTRY_COLUMNS} FROM stage_entries WHERE key = :k"),
                     {"k": key}).fetchone()
    return None if r is None else dict(r._mapping)


def offer_stage(conn, key, sha256, on_disk):
    """What a PUT of `key` with blob `sha256` does: "new" (no live entry: none, one whose
    content failed verification, or one whose file is gone — on_disk(sha) says), "same"
    (the entry holds these bytes: a no-op) or the entry that wins (another blob)."""
    row = stage_entry(conn, key)
    if row is None or row["status"] == "mismatch" or not on_disk(row["sha256"]):
        return "new"
    return "same" if row["sha256"] == sha256 else row


def store_stage_entry(conn, key, sha256, size, job_id, spec_hash, worker, addr, engine):
    """Record who stored `key` (replacing a dead entry: offer_stage said "new"); its
    verifications not yet run are void."""
    now = db_now(conn)
    conn.execute(text("DELETE FROM stage_entries WHERE key = :k"), {"k": key})
    conn.execute(text(
        "UPDATE stage_verifications SET state = 'done', verdict = 'stale', "
        "finished_at = :now, lease_token = NULL WHERE key = :k AND state <> 'done'"),
        {"k": key, "now": now})
    conn.execute(text(
        f"INSERT INTO stage_entries ({ENTRY_COLUMNS}) VALUES (:k, :sha, :size, :job, "
        f":spec, :w, :addr, :eng, :now, 'unverified', NULL, NULL)"),
        {"k": key, "sha": sha256, "size": int(size), "job": job_id, "spec": spec_hash,
         "w": worker, "addr": addr, "eng": engine, "now": now})


def record_stage_use(conn, job_id, key, sha256):
    """The service served stage `key` (blob `sha256`) to job `job_id`."""
    conn.execute(text(
        "INSERT INTO stage_uses (job_id, key, sha256, used_at) VALUES (:j, :k, :s, :now) "
        "ON CONFLICT (job_id, key) DO UPDATE SET sha256 = excluded.sha256, "
        "used_at = excluded.used_at"),
        {"j": job_id, "k": key, "s": sha256, "now": db_now(conn)})
