"""/v1/worker/stages and /v1/worker/jobs/{id}/stage-leases: the stage cache as workers
reach it (engine/protocol/stage_cache.py), with provenance.

The service's DirStageStore in `<data_dir>/stages` holds the blobs; `stage_entries` says
who stored each (service/queue/stages.py). Every call is fenced by the lease of the job
named in X-Wetdem-Job, and a key must be a cacheable stage of THAT job's plan
(engine.protocol.stage_keys with the job's engine identity; computed once per spec and
engine). A PUT also needs the key's stage lease (and a job not suspect:
service/queue/verify.py), all checked before its body is read;
the blob then passes the HDF5 gate and must carry its own key and the job's engine
identity (422 otherwise). The first entry of a key wins: the same bytes again are a
no-op, other bytes a 409. A GET serves only a live entry whose file still holds its
bytes, and records which job was served what (stage_uses), so that a verification that
finds an entry forged can tell which jobs used it (service/routes/verify.py).
With object storage (service/storage/) a newly stored blob is also written there
(`stages/<key>`), and a replica whose own store lacks a live entry's file fetches it
from there (its SHA-256 checked as any entry's); the local store stays the bounded cache.
"""

import hashlib
import logging
import os
import threading
from collections import OrderedDict

from fastapi import APIRouter, Header, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field

from .. import queue, storage
from ..queue import verify as vq
from ..http.uploads import SHA_HEADER, Upload, check_sha, temp_beside
from .common import db_of

LEASE_HEADER = "x-wetdem-lease"
JOB_HEADER = "x-wetdem-job"
PLANS_KEPT = 1024


class StageLeasesIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    keys: list[str] = Field(..., max_length=10_000)


class Plans:
    """(spec hash, engine identity) → the spec's plan: its stage keys (in plan order),
    their parents and which of them are cacheable; the most recent PLANS_KEPT."""

    def __init__(self):
        self.plans, self.lock = OrderedDict(), threading.Lock()

    def get(self, spec_hash, engine, spec_json):
        with self.lock:
            if (spec_hash, engine) in self.plans:
                self.plans.move_to_end((spec_hash, engine))
                return self.plans[(spec_hash, engine)]
        from engine.protocol.stages import plan
        from engine.io.spec import load_spec
        from engine.protocol.stage_keys import cacheable, parents, stage_keys

        spec = load_spec(spec_json() if callable(spec_json) else spec_json)
        stages = plan(spec)
        keys = stage_keys(spec, identity=engine)
        out = {"keys": keys, "parents": parents(stages),
               "cacheable": frozenset(k for k, st in zip(keys, stages)
                                      if cacheable(spec, st)),
               "spec": spec}
        with self.lock:
            self.plans[(spec_hash, engine)] = out
            while len(self.plans) > PLANS_KEPT:
                self.plans.popitem(last=False)
        return out


def client_addr(request):
    return request.client.host if request.client else "unknown"


def stage_store(app, settings):
    """The service's DirStageStore (one per app)."""
    st = getattr(app.state, "stage_store", None)
    if st is None:
        from engine.protocol.stage_cache import DirStageStore

        st = app.state.stage_store = DirStageStore(settings.stages_dir,
                                                   settings.stage_cache_bytes)
    return st


def stage_key(key):
    from engine.protocol.stage_cache import check_key

    try:
        return check_key(key)
    except ValueError as exc:
        raise HTTPException(422, [{"loc": ["path", "key"], "type": "value_error",
                                   "msg": str(exc)}])


def framed_sha(path):
    """The SHA-256 (hex) a framed stage file says its payload has, or None."""
    from engine.protocol.stage_cache import DIGEST_BYTES, MAGIC

    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC) + DIGEST_BYTES)
    except FileNotFoundError:
        return None
    return head[len(MAGIC):].hex() if head.startswith(MAGIC) and \
        len(head) == len(MAGIC) + DIGEST_BYTES else None


def live_blob(st, entry):
    """The bytes of a live entry (not found different by a verification, its file
    holding exactly its bytes), or None."""
    if entry is None or entry["status"] == "mismatch":
        return None
    data = st.get(entry["key"])
    if data is None or hashlib.sha256(data).hexdigest() != entry["sha256"]:
        return None
    return data


def fetch_blob(settings, st, key):
    """A stage file missing from this replica's store, fetched from object storage
    (nothing without it; a failure is a miss: the job computes the stage)."""
    store = storage.of(settings)
    if not store.presigned:
        return
    tmp = temp_beside(st.path / key)
    try:
        store.read_to(f"stages/{key}", tmp, settings.max_upload_bytes + 64)
        os.replace(tmp, st.path / key)
    except FileNotFoundError:
        pass
    except Exception as exc:  # noqa: BLE001 - the store is down: a miss
        tmp.unlink(missing_ok=True)
        logging.getLogger("wetdem").warning("stage %s: object storage: %s", key, exc)


def keep_blob(settings, path, key, sha256):
    """A newly stored stage file written to object storage too (if there is one)."""
    store = storage.of(settings)
    if store.presigned:
        try:
            store.put_file(path, f"stages/{key}", sha256)
        except Exception as exc:  # noqa: BLE001 - kept here; other replicas miss it
            logging.getLogger("wetdem").warning("stage %s: object storage: %s", key, exc)


def check_blob(path, offset, key, engine):
    """422 unless the uploaded blob (the file from `offset`) passes the HDF5 gate and
    carries `key` and `engine` (engine/stage_cache.header)."""
    from engine.protocol.stage_cache import StageRefused, header

    with open(path, "rb") as f:
        f.seek(offset)
        data = f.read()
    try:
        header(data, key=key, identity=engine)
    except StageRefused as exc:
        raise HTTPException(422, [{"loc": ["body"], "type": "value_error",
                                   "msg": f"stage {key} refused: {exc}"}])


def router(app, settings):
    r = APIRouter(prefix="/v1/worker", tags=["worker"])
    plans = app.state.stage_plans = Plans()

    def write(fn):
        with db_of(app).write() as conn:
            return fn(conn)

    def admit(conn, job_id, lease, key, stage_lease):
        """The job (spec hash, engine, worker) if `lease` is its lease and `key` a
        cacheable stage of its plan (and, with stage_lease, it holds the key's stage
        lease); else the HTTP error."""
        if not queue.holds_lease(conn, job_id, lease):
            raise HTTPException(409, f"job {job_id}: this lease is not the job's any more "
                                     f"(expired and taken over, cancelled or finished)")
        job = queue.job_plan_source(conn, job_id)
        plan = plans.get(job.spec_hash, job.engine_version,
                         lambda: queue.spec_of(conn, job.spec_hash))
        if key not in plan["cacheable"]:
            raise HTTPException(403, f"stage {key} is not a cached stage of job {job_id}'s "
                                     f"plan")
        if stage_lease and job.suspect:
            raise HTTPException(403, f"job {job_id} is suspect (a stage it used failed "
                                     f"verification): it stores no stage")
        if stage_lease and not queue.holds_stage_lease(conn, job_id, lease, key) and \
                (queue.stage_entry(conn, key) or {}).get("job_id") != job_id:
            # (a job that stored the key, its stage lease released then, may PUT again)
            raise HTTPException(409, f"job {job_id} does not hold the stage lease of {key} "
                                     f"(POST /v1/worker/jobs/{job_id}/stage-leases first)")
        return job

    @r.get("/stages/{key}")
    def get_stage(key: str, job: str = Header(..., alias=JOB_HEADER, max_length=32),
                  lease: str = Header(..., alias=LEASE_HEADER)):
        """A stage state of the job's plan (its SHA-256 in X-Wetdem-Sha256), or 404."""
        stage_key(key)

        def entry_of(conn):
            admit(conn, job, lease, key, False)
            return queue.stage_entry(conn, key)

        entry = write(entry_of)
        st = stage_store(app, settings)
        data = live_blob(st, entry)
        if data is None and entry is not None and entry["status"] != "mismatch":
            fetch_blob(settings, st, key)
            data = live_blob(st, entry)
        if data is None:
            raise HTTPException(404, f"no stage {key}")
        write(lambda conn: queue.record_stage_use(conn, job, key, entry["sha256"]))
        return Response(data, media_type="application/octet-stream",
                        headers={SHA_HEADER: entry["sha256"]})

    @r.put("/stages/{key}", status_code=204)
    async def put_stage(key: str, request: Request,
                        job: str = Header(..., alias=JOB_HEADER, max_length=32),
                        lease: str = Header(..., alias=LEASE_HEADER),
                        sha256: str = Header(..., alias=SHA_HEADER)):
        """A stage state the job computed, under its stage lease: streamed into the
        store's framed file (engine/stage_cache.frame) once checked; the first entry
        wins (the same bytes: 204, nothing changes; other bytes: 409). Then the store is
        evicted down to stage_cache_bytes. Stored, the key's stage lease is released and the
        jobs waiting for it are claimable again, their long-poll claims woken
        (service/queue/stage_waits.py)."""
        from engine.protocol.stage_cache import MAGIC

        stage_key(key)
        check_sha(sha256)
        addr = client_addr(request)
        info = await run_in_threadpool(write, lambda conn: admit(conn, job, lease, key, True))
        st = stage_store(app, settings)
        dest = st.path / key
        head = MAGIC + bytes.fromhex(sha256)
        with app.state.upload_slots.hold(request):     # WETDEM_MAX_CONCURRENT_UPLOADS
            tmp = await Upload(request, settings.max_upload_bytes).save(dest, sha256,
                                                                        head=head)

        def tx(conn):
            admit(conn, job, lease, key, True)
            offer = queue.offer_stage(conn, key, sha256, lambda s: framed_sha(dest) == s)
            if offer == "same":
                return False, queue.stage_stored(conn, key, info.lease_owner or "worker")
            if offer != "new":
                raise HTTPException(409, f"stage {key} is stored already with other "
                                         f"content (sha256 {offer['sha256']}, by job "
                                         f"{offer['job_id']}): the first entry stays")
            os.replace(tmp, dest)    # under the database's write lock: row and file agree
            size = dest.stat().st_size - len(head)
            queue.store_stage_entry(conn, key, sha256, size, job, info.spec_hash,
                                    info.lease_owner or "worker", addr, info.engine_version)
            vq.maybe_enqueue(conn, settings.verify_fraction, key, sha256,
                             info.engine_version, job, info.lease_owner or "worker", addr,
                             info.spec_hash)
            # the stage lease released, the jobs waiting for the stage claimable
            return True, queue.stage_stored(conn, key, info.lease_owner or "worker")

        try:
            await run_in_threadpool(check_blob, tmp, len(head), key, info.engine_version)
            stored, woken = await run_in_threadpool(write, tx)
            if stored:
                await run_in_threadpool(keep_blob, settings, dest, key, sha256)
        finally:
            tmp.unlink(missing_ok=True)
        await run_in_threadpool(st.evict, key)
        if woken:
            await app.state.claim_wakeups.wake(woken)

    @r.post("/jobs/{job_id}/stage-leases")
    def stage_leases(job_id: str, body: StageLeasesIn,
                     lease: str = Header(..., alias=LEASE_HEADER)):
        """Lease the stages no other running job computes now; {"held": key → job} for
        the others."""
        for key in body.keys:
            stage_key(key)

        def tx(conn):
            if queue.holds_lease(conn, job_id, lease):   # (else lease_stages takes none)
                job = queue.job_plan_source(conn, job_id)
                plan = plans.get(job.spec_hash, job.engine_version,
                                 lambda: queue.spec_of(conn, job.spec_hash))
                alien = sorted(set(body.keys) - plan["cacheable"])
                if alien:
                    raise HTTPException(403, f"{len(alien)} key(s) are not cached stages "
                                             f"of job {job_id}'s plan, e.g. {alien[0]}")
            return queue.lease_stages(conn, job_id, lease, body.keys)

        return {"held": write(tx)}

    return r
