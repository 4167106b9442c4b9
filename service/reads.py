"""Reads shared by the JSON API and the HTML pages: a job or sweep by id (404 without
it), a job with its spec and events, the lists of jobs and sweeps, a sweep's public form,
the results files of finished jobs (`ResultsReader`: opened through the HDF5 gate, read by
parts, the parts kept in memory up to WETDEM_RESULTS_CACHE_BYTES), the engine version.
The pages read through these, as the routes do, never the queue directly.
"""

import json
import threading
import time
from collections import OrderedDict
from contextlib import contextmanager

from fastapi import HTTPException

from . import queue
from .contract import summary_check
from .contract.schemas import iso, sweep_eta, sweep_state
from .contract.study import replicate_dims

MISSING = object()


def version():
    from engine import __version__

    return __version__


def get_job_or_404(conn, job_id):
    job = queue.get_job(conn, job_id)
    if job is None:
        raise HTTPException(404, f"no job {job_id}")
    return job


def job_detail(conn, job_id):
    """(job, its spec's JSON text, its events, the number of its events not kept), or None
    without the job: what GET /v1/jobs/{id} and the job page show."""
    job = queue.get_job(conn, job_id)
    if job is None:
        return None
    return (job, queue.spec_of(conn, job["spec_hash"]), queue.job_events(conn, job_id),
            queue.events_dropped(conn, job_id))


def jobs(conn, state=None, sweep=None, limit=1000, where=None):
    """Jobs, newest first (of one state, of one sweep, matching parsed `where` filters)."""
    return queue.list_jobs(conn, state, sweep, limit, where_spec=where)


def sweeps_out(conn, limit=200):
    """The newest sweeps, in their public form."""
    return [sweep_out(conn, s) for s in queue.list_sweeps(conn, limit)]


def sweep_study(s):
    """A sweep row's study table (a dict), or None."""
    return json.loads(s.study_json) if s.study_json else None


def sweep_out(conn, s, now=None):
    counts, progress = queue.sweep_counts(conn, s.id)
    eta = None
    if counts.get("running", 0):
        running, durations = queue.sweep_timing(conn, s.id)
        eta = sweep_eta(counts, running, durations, time.time() if now is None else now)
    share = progress / s.n_jobs if s.n_jobs else 1.0
    if counts.get("queued", 0) + counts.get("running", 0):
        share = min(share, 0.999)   # 100 % only at the end
    varied = s.varied if isinstance(s.varied, list) else json.loads(s.varied)
    study = sweep_study(s)
    return {"id": s.id, "name": s.name, "n_jobs": s.n_jobs,
            "state": sweep_state(counts, bool(s.cancelled)), "counts": counts,
            "progress": share, "eta_seconds": eta, "varied": varied,
            "cancelled": bool(s.cancelled), "created_at": iso(s.created_at),
            "study": study, "replicates": replicate_dims(study, varied)}


def get_sweep_or_404(conn, sweep_id):
    s = queue.get_sweep(conn, sweep_id)
    if s is None:
        raise HTTPException(404, f"no sweep {sweep_id}")
    return s


def result_file(settings, path):
    """A job's results file on this machine: recorded relative to the service's data
    directory (the storage key, service/storage/), or absolute (older rows); with object
    storage, a local copy fetched once and checked against the object's SHA-256."""
    from .storage import of

    return of(settings).local_file(path)


class BytesLRU:
    """Values by key; the least recently used go first once their sizes pass
    `max_bytes` (a value larger than that alone is not kept)."""

    def __init__(self, max_bytes):
        self.max_bytes, self.total = max_bytes, 0
        self.items, self.lock = OrderedDict(), threading.Lock()

    def get(self, key, default=None):
        with self.lock:
            if key not in self.items:
                return default
            self.items.move_to_end(key)
            return self.items[key][0]

    def put(self, key, value, size):
        with self.lock:
            if key in self.items:
                self.total -= self.items.pop(key)[1]
            if size > self.max_bytes:
                return
            self.items[key] = (value, size)
            self.total += size
            while self.total > self.max_bytes:
                self.total -= self.items.popitem(last=False)[1][1]


def value_bytes(v):
    if hasattr(v, "nbytes"):
        return int(v.nbytes) + 100
    if isinstance(v, (bytes, str)):
        return len(v) + 50
    return 100


class ResultsReader:
    """Finished jobs' results files for the routes and pages. `open(path, checksum)`
    yields an engine.io.lazy_results.LazyResults: its index and each dataset it is asked
    for come from the cache (by checksum) or from the file, opened through the HDF5 gate
    at most once per request (so a stored file the gate refuses is never inflated: 409,
    as for a dataset that cannot be read); its summary is the file's, cleaned by the
    summary contract."""

    def __init__(self, settings):
        self.settings = settings
        self.cache = BytesLRU(settings.results_cache_bytes)
        # HDF5 shares an open dataset between the handles of one file in a process, and
        # refuses to open it with other access prefixes meanwhile (the gate's walk uses
        # the default, its reads an empty one): one file's accesses take turns
        self.locks = [threading.Lock() for _ in range(32)]

    def _open_file(self, path):
        from engine.io.h5gate import open_checked

        return open_checked(path, max_dataset_bytes=self.settings.max_dataset_bytes,
                            max_total_bytes=self.settings.max_upload_bytes)

    @contextmanager
    def open(self, path, checksum, job_id=""):
        from engine.io import lazy_results
        from engine.io.h5gate import UnsafeHDF5

        files = []
        lock = self.locks[hash(str(path)) % len(self.locks)]

        def file():
            if not files:
                files.append(self._open_file(path))
            return files[0]

        def read(h5path):
            value = self.cache.get((checksum, h5path), MISSING)
            if value is MISSING:
                with lock:
                    value = lazy_results.read_dataset(file(), h5path)
                self.cache.put((checksum, h5path), value, value_bytes(value))
            return value

        try:
            idx = self.cache.get((checksum, None), MISSING)
            if idx is MISSING:
                with lock:
                    idx = lazy_results.index(file())
                idx["summary"] = summary_check.clean(idx["summary"])
                idx["spec"] = idx["spec"] if isinstance(idx["spec"], dict) else {}
                size = lazy_results.index_bytes({"members": idx["tree"]}) + len(
                    json.dumps([idx["spec"], idx["summary"]], default=str))
                self.cache.put((checksum, None), idx, size)
            yield lazy_results.LazyResults(idx, read)
        except UnsafeHDF5 as exc:
            raise HTTPException(409, f"the results file of job {job_id} is refused by "
                                     f"the HDF5 gate: {exc}"[:500]) from None
        except OSError as exc:   # a dataset HDF5 cannot read (damaged, unknown filter)
            raise HTTPException(409, f"the results file of job {job_id} cannot be "
                                     f"read: {exc}"[:500]) from None
        finally:
            for f in files:
                f.close()


def num(v):
    """A float for JSON: None for NaN and infinities."""
    v = float(v)
    return v if v == v and abs(v) != float("inf") else None
