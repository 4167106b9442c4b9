"""Verification by redundancy: a share of newly stored stage states (WETDEM_VERIFY_FRACTION)
is recomputed by another worker and compared bitwise.

A verification is claimed and fenced like a job (lease token, expiry, heartbeats), and
only by a worker whose name and client address both differ from the producer's and
whose engine identity is the entry's. A match marks the entry verified. A mismatch marks
it `mismatch` (its file goes), and every job that used or produced it is `suspect`
(jobs.suspect, a "suspect" event naming the producing worker); so are, transitively, the
jobs that used a stage a suspect job stored (those entries are evicted as well) and the
jobs that took a suspect job's result (reused_from). A suspect job can be retried.
"""

import secrets

from sqlalchemy import text

from .common import _event, _in_chunks, db_now

MAX_ATTEMPTS = 3
VERDICTS = ("match", "mismatch", "error", "gone")
TASK_COLUMNS = ("id, key, sha256, engine, producer_job, producer_worker, producer_addr, "
                "spec_hash, state, attempts, lease_owner, lease_addr, verdict, detail, "
                "created_at, finished_at")


def maybe_enqueue(conn, fraction, key, sha256, engine, job_id, worker, addr, spec_hash):
    """Queue the entry just stored for verification with probability `fraction` (drawn
    from the OS's randomness: which stages are checked cannot be predicted from keys).
    Returns the verification's id or None."""
    if fraction <= 0 or (fraction < 1 and secrets.randbelow(1_000_000) >= fraction * 1e6):
        return None
    return conn.execute(text(
        "INSERT INTO stage_verifications (key, sha256, engine, producer_job, "
        "producer_worker, producer_addr, spec_hash, state, attempts, created_at) VALUES "
        "(:k, :s, :e, :j, :w, :a, :h, 'queued', 0, :now) RETURNING id"),
        {"k": key, "s": sha256, "e": engine, "j": job_id, "w": worker, "a": addr,
         "h": spec_hash, "now": db_now(conn)}).scalar()


def claim(conn, worker, addr, engine, lease_seconds, now=None):
    """The oldest verification this worker may do (another name, another address, the
    same engine; its entry still unverified), with a fresh lease: {"id", "key",
    "sha256", "spec_json", "lease_token", ...} or None."""
    now = db_now(conn) if now is None else now
    conn.execute(text(
        "UPDATE stage_verifications SET state = 'done', verdict = 'error', "
        "finished_at = :now, lease_token = NULL WHERE state = 'running' "
        "AND lease_expires_at < :now AND attempts >= :max"), {"now": now, "max": MAX_ATTEMPTS})
    token = secrets.token_hex(16)
    pick = ("SELECT v.id FROM stage_verifications v WHERE (v.state = 'queued' OR "
            "(v.state = 'running' AND v.lease_expires_at < :now)) AND v.engine = :e "
            "AND v.producer_worker <> :w AND v.producer_addr <> :a "
            "AND v.attempts < :max AND EXISTS (SELECT 1 FROM stage_entries s "
            "WHERE s.key = v.key AND s.sha256 = v.sha256 AND s.status = 'unverified') "
            "ORDER BY v.id LIMIT 1")
    sets = ("state = 'running', lease_owner = :w, lease_addr = :a, lease_token = :tok, "
            "lease_expires_at = :exp, attempts = attempts + 1")
    args = {"now": now, "e": engine, "w": worker, "a": addr, "max": MAX_ATTEMPTS,
            "tok": token, "exp": now + lease_seconds}
    if conn.dialect.name == "postgresql":
        sql = (f"WITH c AS ({pick} FOR UPDATE OF v SKIP LOCKED) UPDATE stage_verifications "
               f"SET {sets} FROM c WHERE stage_verifications.id = c.id "
               f"RETURNING stage_verifications.id")
    else:
        sql = f"UPDATE stage_verifications SET {sets} WHERE id = ({pick}) RETURNING id"
    vid = conn.execute(text(sql), args).scalar()
    if vid is None:
        return None
    task = get(conn, vid)
    task["spec_json"] = conn.execute(text(
        "SELECT spec_json FROM experiments WHERE spec_hash = :h"),
        {"h": task["spec_hash"]}).scalar()
    task["lease_token"] = token
    return task


def get(conn, vid):
    r = conn.execute(text(f"SELECT {TASK_COLUMNS} FROM stage_verifications WHERE id = :id"),
                     {"id": vid}).fetchone()
    return None if r is None else dict(r._mapping)


def held(conn, vid, token, now=None):
    """The verification if `token` is its live lease, else None."""
    now = db_now(conn) if now is None else now
    r = conn.execute(text(
        "SELECT id FROM stage_verifications WHERE id = :id AND lease_token = :tok "
        "AND state = 'running' AND lease_expires_at >= :now"),
        {"id": vid, "tok": token, "now": now}).fetchone()
    return None if r is None else get(conn, vid)


def heartbeat(conn, vid, token, lease_seconds):
    now = db_now(conn)
    return conn.execute(text(
        "UPDATE stage_verifications SET lease_expires_at = :exp WHERE id = :id "
        "AND lease_token = :tok AND state = 'running' RETURNING id"),
        {"exp": now + lease_seconds, "id": vid, "tok": token}).fetchone() is not None


def finish(conn, vid, token, worker, verdict, detail):
    """The verifier's verdict. Returns None if the lease is not its own any more, else
    {"evicted": [(key, sha256), …] (files to delete), "suspect": [job ids]}."""
    now = db_now(conn)
    back = verdict == "error"
    r = conn.execute(text(
        "UPDATE stage_verifications SET state = :st, verdict = :v, detail = :d, "
        "finished_at = :fin, lease_token = NULL, lease_expires_at = NULL "
        "WHERE id = :id AND lease_token = :tok AND state = 'running' RETURNING attempts"),
        {"st": "queued" if back else "done", "v": verdict, "d": (detail or "")[:4000],
         "fin": None if back else now, "id": vid, "tok": token}).fetchone()
    if r is None:
        return None
    task = get(conn, vid)
    if back and r.attempts >= MAX_ATTEMPTS:
        conn.execute(text("UPDATE stage_verifications SET state = 'done', finished_at = :now "
                          "WHERE id = :id"), {"now": now, "id": vid})
    out = {"evicted": [], "suspect": []}
    if verdict == "match":
        conn.execute(text(
            "UPDATE stage_entries SET status = 'verified', verified_by = :w, "
            "verified_at = :now WHERE key = :k AND sha256 = :s AND status = 'unverified'"),
            {"w": worker, "now": now, "k": task["key"], "s": task["sha256"]})
    elif verdict == "mismatch":
        out = _mismatch(conn, task, worker, detail, now)
    return out


def _mismatch(conn, task, verifier, detail, now):
    key, sha = task["key"], task["sha256"]
    conn.execute(text("UPDATE stage_entries SET status = 'mismatch' WHERE key = :k "
                      "AND sha256 = :s"), {"k": key, "s": sha})
    producer = {"job": task["producer_job"], "worker": task["producer_worker"],
                "address": task["producer_addr"]}
    why = (f"stage {key} stored by worker {producer['worker']} (job {producer['job']}, "
           f"from {producer['address']}) differs from its recomputation by worker "
           f"{verifier} ({detail}): that worker forged it, or the engine is not "
           f"deterministic between the two hosts, which is itself a determinism defect")
    base = {"key": key, "sha256": sha, "producer": producer, "verifier": verifier,
            "difference": (detail or "")[:2000], "reason": why}
    evicted, suspects = [(key, sha)], {}
    users = [r.job_id for r in conn.execute(text(
        "SELECT job_id FROM stage_uses WHERE key = :k AND sha256 = :s"), {"k": key, "s": sha})]
    frontier = {j: dict(base, role="used it") for j in users}
    frontier.setdefault(task["producer_job"], dict(base, role="stored it"))
    while frontier:
        suspects.update(frontier)
        ids = sorted(frontier)
        frontier = {}
        for marks, params in _in_chunks(ids, 400):
            tainted = conn.execute(text(
                f"DELETE FROM stage_entries WHERE job_id IN ({marks}) AND status <> "
                f"'mismatch' RETURNING key, sha256, job_id"), params).fetchall()
            for t in tainted:
                evicted.append((t.key, t.sha256))
                for u in conn.execute(text(
                        "SELECT job_id FROM stage_uses WHERE key = :k AND sha256 = :s"),
                        {"k": t.key, "s": t.sha256}):
                    frontier.setdefault(u.job_id, dict(
                        base, role=f"used stage {t.key}, stored by suspect job {t.job_id}"))
            for r in conn.execute(text(f"SELECT id, reused_from FROM jobs WHERE reused_from "
                                       f"IN ({marks})"), params):
                frontier.setdefault(r.id, dict(base, role=f"took the result of suspect job "
                                                          f"{r.reused_from}"))
        frontier = {j: d for j, d in frontier.items() if j not in suspects}
    for k, s in evicted[1:]:
        conn.execute(text(
            "UPDATE stage_verifications SET state = 'done', verdict = 'stale', "
            "finished_at = :now, lease_token = NULL WHERE key = :k AND sha256 = :s "
            "AND state <> 'done'"), {"k": k, "s": s, "now": now})
    marked = []
    for jid in sorted(suspects):
        r = conn.execute(text("UPDATE jobs SET suspect = :t WHERE id = :id RETURNING id"),
                         {"t": True, "id": jid}).fetchone()
        if r is not None:
            _event(conn, jid, verifier, "suspect", suspects[jid], at=now)
            marked.append(jid)
    return {"evicted": evicted, "suspect": marked}


# ------------------------------------------------------------------ reads


def stage_status(conn, key, sha256):
    """verified / unverified / mismatch for a blob of `key`; "evicted" if it is not
    stored any more (and no verification found it different)."""
    r = conn.execute(text("SELECT status FROM stage_entries WHERE key = :k AND sha256 = :s"),
                     {"k": key, "s": sha256}).fetchone()
    if r is not None:
        return r.status
    bad = conn.execute(text("SELECT 1 FROM stage_verifications WHERE key = :k AND "
                            "sha256 = :s AND verdict = 'mismatch'"),
                       {"k": key, "s": sha256}).fetchone()
    return "mismatch" if bad is not None else "evicted"


def job_stages(conn, job_id):
    """The stage states a job was served ("used") and those it stored ("stored"), each
    with its status and producer."""
    out = []
    for r in conn.execute(text(
            "SELECT u.key, u.sha256, u.used_at, e.job_id, e.worker, e.sha256 AS esha "
            "FROM stage_uses u LEFT JOIN stage_entries e ON e.key = u.key "
            "WHERE u.job_id = :j ORDER BY u.used_at, u.key"), {"j": job_id}):
        same = r.esha == r.sha256
        out.append({"key": r.key, "sha256": r.sha256, "role": "used",
                    "status": stage_status(conn, r.key, r.sha256),
                    "producer_job": r.job_id if same else None,
                    "producer_worker": r.worker if same else None})
    for r in conn.execute(text(
            "SELECT key, sha256, status, worker FROM stage_entries WHERE job_id = :j "
            "ORDER BY stored_at, key"), {"j": job_id}):
        out.append({"key": r.key, "sha256": r.sha256, "role": "stored", "status": r.status,
                    "producer_job": job_id, "producer_worker": r.worker})
    return out


def entry_verifications(conn, key):
    rows = conn.execute(text(f"SELECT {TASK_COLUMNS} FROM stage_verifications "
                             f"WHERE key = :k ORDER BY id"), {"k": key})
    return [dict(r._mapping) for r in rows]


def counts(conn):
    """For /metrics: mismatches found, suspect jobs, verifications by state, entries by
    status."""
    mism = conn.execute(text("SELECT COUNT(*) FROM stage_verifications "
                             "WHERE verdict = 'mismatch'")).scalar()
    suspect = conn.execute(text("SELECT COUNT(*) FROM jobs WHERE suspect = :t"),
                           {"t": True}).scalar()
    by_state = dict(conn.execute(text("SELECT state, COUNT(*) FROM stage_verifications "
                                      "GROUP BY state")).fetchall())
    by_status = dict(conn.execute(text("SELECT status, COUNT(*) FROM stage_entries "
                                       "GROUP BY status")).fetchall())
    return {"mismatches": int(mism or 0), "suspect_jobs": int(suspect or 0),
            "verifications": by_state, "entries": by_status}
