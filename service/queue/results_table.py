"""The results table (job_results, models.JobResult): one typed row per (job, wetting
entry), written with the job's summary — at finish (the rows the caller extracted,
service/sweeps/result_rows.py), copied for a reused or attached result, removed when a
retry clears the result or the sweep is deleted — and read for the tidy routes."""

from sqlalchemy import text

from ..models import JobResult

COLUMNS = tuple(c.name for c in JobResult.__table__.columns)
_Q = ", ".join(f'"{c}"' for c in COLUMNS)
_REST = ", ".join(f'"{c}"' for c in COLUMNS if c != "job_id")


def store_results(conn, job_id, rows):
    """The rows of one job (dicts of the table's columns but job_id), replacing any."""
    conn.execute(text("DELETE FROM job_results WHERE job_id = :j"), {"j": job_id})
    if rows:
        marks = ", ".join(f":{c}" for c in COLUMNS)
        conn.execute(text(f"INSERT INTO job_results ({_Q}) VALUES ({marks})"),
                     [{**{c: None for c in COLUMNS}, **r, "job_id": job_id} for r in rows])


def copy_results(conn, pairs):
    """[(new job id, the job whose result it shares)]: the rows of the second for the
    first."""
    for new, src in pairs:
        conn.execute(text("DELETE FROM job_results WHERE job_id = :n"), {"n": new})
        conn.execute(text(f"INSERT INTO job_results ({_Q}) SELECT :n, {_REST} "
                          f"FROM job_results WHERE job_id = :s"), {"n": new, "s": src})


def drop_results(conn, job_id=None, sweep_id=None):
    if job_id is not None:
        conn.execute(text("DELETE FROM job_results WHERE job_id = :j"), {"j": job_id})
    if sweep_id is not None:
        conn.execute(text("DELETE FROM job_results WHERE job_id IN "
                          "(SELECT id FROM jobs WHERE sweep_id = :s)"), {"s": sweep_id})


def sweep_table_rows(conn, sweep_id):
    """Every job of a sweep in seq order with its result rows (in entry order; one row
    with k None for a job without any): id, state, params, seq, result_checksum, error,
    then the table's columns but job_id."""
    cols = ", ".join(f'r."{c}"' for c in COLUMNS if c != "job_id")
    return conn.execute(text(
        # params as text: parsed once a job in one call (sweeps.tidy), not per row by the
        # driver (PostgreSQL's json loader per row was a third of a 10,000-job read)
        f"SELECT j.id, j.state, CAST(j.params AS TEXT) AS params, j.seq, "
        f"j.result_checksum, j.error, {cols} "
        f"FROM jobs j "
        f"LEFT JOIN job_results r ON r.job_id = j.id AND j.summary_json IS NOT NULL "
        f"WHERE j.sweep_id = :s ORDER BY j.seq, j.id, r.k"), {"s": sweep_id}).all()
