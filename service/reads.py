"""Reads shared by the JSON API and the HTML pages: a job or sweep by id (404 without
it), a sweep's public form, a results file loaded once per checksum, the engine version.
"""

import json
from functools import lru_cache

from fastapi import HTTPException

from . import queue
from .schemas import iso, sweep_state


def version():
    from engine import __version__

    return __version__


def get_job_or_404(conn, job_id):
    job = queue.get_job(conn, job_id)
    if job is None:
        raise HTTPException(404, f"no job {job_id}")
    return job


def sweep_out(conn, s):
    counts, progress = queue.sweep_counts(conn, s.id)
    return {"id": s.id, "name": s.name, "n_jobs": s.n_jobs, "state": sweep_state(counts),
            "counts": counts, "progress": progress / s.n_jobs if s.n_jobs else 1.0,
            "varied": s.varied if isinstance(s.varied, list) else json.loads(s.varied),
            "cancelled": bool(s.cancelled), "created_at": iso(s.created_at)}


def get_sweep_or_404(conn, sweep_id):
    s = queue.get_sweep(conn, sweep_id)
    if s is None:
        raise HTTPException(404, f"no sweep {sweep_id}")
    return s


def result_file(settings, path):
    """A job's results file: recorded relative to the service's data directory (where
    the worker routes store it), or absolute (older rows)."""
    from pathlib import Path

    p = Path(path)
    return str(p if p.is_absolute() else (settings.data_dir / p).resolve())


@lru_cache(maxsize=16)
def load_results(path, checksum):
    from engine import results

    return results.load(path)


def num(v):
    """A float for JSON: None for NaN and infinities."""
    v = float(v)
    return v if v == v and abs(v) != float("inf") else None
