"""/v1/worker/: the one protocol of workers, which reach the queue only through it.

Claim, the work waiting per engine identity (GET /queue, read-only), heartbeat
(progress, the child's notes), checkpoint upload and download, finish
(the results file streamed with its SHA-256), fail, release. Every route about a job is
fenced by its lease token (header `X-Wetdem-Lease`): a worker that lost its lease is
answered 409 and changes nothing; an upload is answered 404/409 before any of its body
is read, at most WETDEM_MAX_CONCURRENT_UPLOADS stream at once per worker token (429 with
Retry-After), and no HDF5 file is kept unless the gate (engine/io/h5gate.py) passes it.
Files are stored by the service under its own data directory, or in object storage
(service/storage/, by presigned uploads: service/routes/worker_objects.py), and recorded
by their key (`results/<job>.h5`), so every results route, a reused result and the
deletion of a sweep work wherever the worker ran. Leases are on the
database's clock (queue.db_now); for one lease period after the service starts no
expired lease is taken over (app.state.grace_until), so workers that outlived a restart
heartbeat first. The stage cache's routes are in service/routes/stages.py, the
verification of stored stages in service/routes/verify.py, the request bodies in
service/routes/worker_bodies.py.
"""

import json
import time
from pathlib import Path

from fastapi import APIRouter, Header, HTTPException, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, Response

from .. import queue
from ..queue.wakeups import ClaimWakeups
from ..sweeps.result_rows import result_rows
from ..contract import summary_check
from ..http import idempotency
from ..http.provenance import check_checkpoint
from ..http.uploads import (SHA_HEADER, Upload, UploadSlots, check_hdf5, check_sha,
                            file_sha256)
from .common import db_of
from .worker_bodies import ClaimIn, FailIn, HeartbeatIn, ReleaseIn
from .worker_objects import OBJECT_HEADER, Objects
from .worker_objects import router as objects_router
from .workers_seen import SEEN_SECONDS, WorkersSeen  # noqa: F401 - public here too

LEASE_HEADER = "x-wetdem-lease"
SUMMARY_HEADER = "x-wetdem-summary-bytes"
MAX_SUMMARY_BYTES = 64 * 1024 * 1024
CLOSE = {"Connection": "close"}   # an answer before the body is read ends the connection


def lease_lost(job_id, headers=None):
    return HTTPException(409, f"job {job_id}: this lease is not the job's any more "
                              f"(expired and taken over, cancelled or finished)",
                         headers=headers)


def router(app, settings):
    r = APIRouter(prefix="/v1/worker", tags=["worker"])
    app.state.workers = WorkersSeen()
    objects = Objects(settings)     # where files go: the data directory or object storage
    timing = {"lease_seconds": settings.lease_seconds,
              "heartbeat_seconds": settings.heartbeat_seconds,
              "checkpoint_upload_s": settings.checkpoint_upload_s}

    def checkpoint_key(job_id):
        return f"checkpoints/{job_id}.ckpt"

    def checkpoint_file(job_id):
        return objects.store.local_path(checkpoint_key(job_id))

    def stored_checkpoint(job_id):
        """{"sha256", "bytes"} of the job's stored checkpoint (with "url", a presigned GET,
        in object storage), or None."""
        if objects.presigned:
            got = objects.store.head(checkpoint_key(job_id))
            if got is None or not got[1]:
                return None
            return {"sha256": got[1], "bytes": got[0],
                    "url": objects.store.presign_get(checkpoint_key(job_id))}
        ckpt = checkpoint_file(job_id)
        if not ckpt.exists():
            return None
        return {"sha256": file_sha256(ckpt), "bytes": ckpt.stat().st_size}

    def write(fn):
        with db_of(app).write() as conn:
            return fn(conn)

    slots = app.state.upload_slots = UploadSlots(settings.max_concurrent_uploads)

    def before_body(job_id, lease):
        """Before any byte of an upload is read: 404 without the job, 409 unless this
        lease holds it (re-checked under the row lock when the file moves into place)."""
        def tx(conn):
            if queue.holds_lease(conn, job_id, lease):
                return True
            return None if queue.get_job(conn, job_id) is None else False

        ok = write(tx)
        if ok is None:
            raise HTTPException(404, f"no job {job_id}", headers=CLOSE)
        if not ok:
            raise lease_lost(job_id, CLOSE)

    async def gated(tmp, what):
        """The HDF5 gate on an arrived file; a refused one is removed at once."""
        try:
            await run_in_threadpool(check_hdf5, tmp, what, settings)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

    async def commit_upload(job_id, tmp, tx):
        """Run `tx` (which moves the uploaded `tmp` into place only while the lease
        holds); the temporary file never outlives the request; 409 if the lease is lost."""
        try:
            ok = await run_in_threadpool(write, tx)
        finally:
            tmp.unlink(missing_ok=True)
        if not ok:
            raise lease_lost(job_id)

    def take_expired():
        """Not for a lease period after a restart, nor while the sweeper is out of
        contact with the database or within a lease period of regaining it."""
        sweeper = getattr(app.state, "sweeper", None)
        return time.monotonic() >= getattr(app.state, "grace_until", 0.0) and \
            (sweeper is None or sweeper.in_contact())

    wakeups = app.state.claim_wakeups = ClaimWakeups(lambda: db_of(app),
                                                     take_expired=take_expired)

    def claim_once(body, key):
        def tx(conn):
            job = queue.claim(conn, body.worker, settings.lease_seconds,
                              engine=body.engine, take_expired=take_expired(),
                              detail={"engine": body.engine}, key=key)
            if job is None:
                return None
            job["force"] = queue.job_force(conn, job["id"])   # bypasses the stage cache
            job["waiting"] = queue.claimable(conn)              # others wait: no branches
            job["checkpoint"] = stored_checkpoint(job["id"])
            if job["checkpoint"] and not job.get("again"):
                queue.record_event(conn, job["id"], job["lease_token"], body.worker,
                                   "resuming", {k: job["checkpoint"][k]
                                                for k in ("sha256", "bytes")})
            return job

        return write(tx)

    def idle_reason(engine):
        with db_of(app).read() as conn:
            waiting = queue.waiting_by_engine(conn)
        other = {e: n for e, n in waiting.items() if e != engine}
        if not other:
            return "no queued job"
        return (f"{sum(other.values())} queued job(s) need another engine ("
                + ", ".join(f"{n} for {e}" for e, n in sorted(other.items()))
                + f"); this worker runs {engine}: different engine code or "
                f"different numpy/numba versions (install both sides from the same "
                f"code and constraints.txt; `wetdem retry` re-pins a queued job to "
                f"the service's engine, {queue.ENGINE_VERSION})")

    def lapsing_of(engine):
        with db_of(app).read() as conn:
            return queue.lapsing(conn, engine, 3 * settings.heartbeat_seconds)

    @r.post("/claim")
    async def claim(body: ClaimIn, request: Request,
                    key: str | None = Header(None, alias=idempotency.HEADER)):
        """The most urgent job of the worker's engine identity, with a fresh lease;
        {"job": null, "idle": why, "lapsing": n} when there is none (n: running jobs of its
        engine whose lease is lapsing, queued again once it is out — a burst worker waits
        for them). With "wait_s", a long-poll: waits
        up to that long (at most WETDEM_MAX_CLAIM_WAIT_S) for a job, holding no thread.
        With an Idempotency-Key, a repeated claim (its answer was lost) gets the same
        job and lease again."""
        idempotency.check_key(key)
        deadline = time.monotonic() + min(body.wait_s, settings.max_claim_wait_s)
        while True:
            seen = wakeups.seen(body.engine)
            job = await run_in_threadpool(claim_once, body, key)
            left = deadline - time.monotonic()
            if job is not None or left <= 0 or await request.is_disconnected():
                break
            await wakeups.wait(body.engine, seen, left)
        if job is None:
            idle = await run_in_threadpool(idle_reason, body.engine)
            app.state.workers.heard(body.worker, body.engine, idle)
            lapsing = await run_in_threadpool(lapsing_of, body.engine)
            return {"job": None, "idle": idle, "lapsing": lapsing, **timing}
        app.state.workers.heard(body.worker, body.engine)
        return {"job": job, **timing}

    @r.get("/queue")
    def work_waiting(engine: str = Query(..., min_length=1, max_length=80)):
        """Read-only: the jobs queued for and running on workers of engine identity
        `engine`, the stage verifications waiting for them, and the queued jobs of
        other identities (what `wetdem slurm autoscale` sizes its fleet by)."""
        with db_of(app).read() as conn:
            return {"engine": engine, **queue.demand(conn, engine)}

    @r.post("/jobs/{job_id}/heartbeat")
    def heartbeat(job_id: str, body: HeartbeatIn,
                  lease: str = Header(..., alias=LEASE_HEADER)):
        """Renew the lease, report progress and the child's notes (at most 50 kept per
        heartbeat and 1,000 per job, each detail cut to 4 KiB of JSON; the others are
        counted in the job's events_dropped); 409: stop the job."""
        def tx(conn):
            if not queue.heartbeat(conn, job_id, lease, settings.lease_seconds,
                                   body.progress, body.phase, body.message):
                return False
            if body.events:
                queue.record_worker_events(conn, job_id, lease, body.worker,
                                           [(e.event, e.detail) for e in body.events])
            return True

        if not write(tx):
            raise lease_lost(job_id)
        if body.engine:
            app.state.workers.heard(body.worker, body.engine)
        return timing

    @r.put("/jobs/{job_id}/checkpoint", status_code=204)
    async def put_checkpoint(job_id: str, request: Request,
                             lease: str = Header(..., alias=LEASE_HEADER),
                             sha256: str = Header(..., alias=SHA_HEADER),
                             obj: str | None = Header(None, alias=OBJECT_HEADER)):
        """The job's checkpoint, replacing the last one; kept while the lease holds and
        if the HDF5 gate passes it (422 naming the problem otherwise). With
        X-Wetdem-Object (the grant of upload-url): no body, the uploaded object is read
        and checked instead."""
        check_sha(sha256)
        with slots.hold(request):
            await run_in_threadpool(before_body, job_id, lease)
            dest = checkpoint_file(job_id)
            key = None if obj is None else objects.key_of(job_id, "checkpoint", obj)
            try:
                if key is None:
                    tmp = await Upload(request, settings.max_upload_bytes).save(dest, sha256)
                else:
                    tmp = await objects.arrived(key, "checkpoint", sha256, dest)

                def tx(conn):
                    if not queue.holds_lease(conn, job_id, lease):
                        return False
                    check_checkpoint(tmp, job_id,
                                     queue.get_job(conn, job_id)["spec_hash"])   # 422
                    # under the job row's lock: no claim races it
                    objects.place(tmp, checkpoint_key(job_id), sha256, key)
                    return True

                await gated(tmp, "checkpoint")
                await commit_upload(job_id, tmp, tx)
            finally:
                await objects.drop(key)

    @r.get("/jobs/{job_id}/checkpoint")
    def get_checkpoint(job_id: str, lease: str = Header(..., alias=LEASE_HEADER)):
        """The checkpoint's bytes (its SHA-256 in X-Wetdem-Sha256); in object storage a
        307 to a presigned GET, with the same header."""
        if not write(lambda conn: queue.holds_lease(conn, job_id, lease)):
            raise lease_lost(job_id)
        if objects.presigned:
            got = stored_checkpoint(job_id)
            if got is None:
                raise HTTPException(404, f"job {job_id} has no checkpoint")
            return Response(status_code=307, headers={"Location": got["url"],
                                                      SHA_HEADER: got["sha256"]})
        ckpt = checkpoint_file(job_id)
        if not ckpt.exists():
            raise HTTPException(404, f"job {job_id} has no checkpoint")
        return FileResponse(ckpt, media_type="application/octet-stream",
                            headers={SHA_HEADER: file_sha256(ckpt)})

    @r.post("/jobs/{job_id}/finish")
    async def finish(job_id: str, request: Request,
                     lease: str = Header(..., alias=LEASE_HEADER),
                     sha256: str = Header(..., alias=SHA_HEADER),
                     summary_bytes: int = Header(..., alias=SUMMARY_HEADER, ge=2,
                                                 le=MAX_SUMMARY_BYTES),
                     worker: str = Header("worker", alias="x-wetdem-worker",
                                          max_length=200),
                     obj: str | None = Header(None, alias=OBJECT_HEADER)):
        """Body: the summary JSON (its length in X-Wetdem-Summary-Bytes), then the HDF5
        results file (its SHA-256 in X-Wetdem-Sha256). The summary is checked against
        its contract (service/contract/summary_check.py) before the file is read, the file
        by the HDF5 gate before it is kept: a 422 naming the field or the HDF5 object, and
        nothing stored. The job succeeds with both; the worker's child is gone (as
        after fail and release). With X-Wetdem-Object (the grant of upload-url) the body
        is the summary alone: the uploaded object is read, its SHA-256 and the gate
        checked, before anything is recorded (a refused object is deleted)."""
        check_sha(sha256)
        with slots.hold(request):
            await run_in_threadpool(before_body, job_id, lease)
            key = None if obj is None else objects.key_of(job_id, "results", obj)
            try:
                upload = Upload(request, settings.max_upload_bytes)
                summary, problems = summary_check.parse_upload(
                    await upload.head(summary_bytes), settings.max_json_depth)
                if problems:
                    raise HTTPException(422, [{"loc": loc, "type": "value_error",
                                               "msg": msg} for loc, msg in problems],
                                        headers=CLOSE)
                rel = Path("results") / f"{job_id}.h5"
                dest = objects.store.local_path(rel.as_posix())
                if key is None:
                    tmp = await upload.save(dest, sha256)
                else:
                    tmp = await objects.arrived(key, "results", sha256, dest)

                def tx(conn):
                    ok = queue.finish(conn, job_id, lease, worker, rel.as_posix(), sha256,
                                      json.dumps(summary), results=result_rows(summary))
                    if ok:   # only the lease holder gets here
                        objects.place(tmp, rel.as_posix(), sha256, key)
                        objects.store.delete(checkpoint_key(job_id))
                    queue.child_ended(conn, job_id, lease, worker, "finished")
                    queue.settle_attached(conn, actor=worker, ended=job_id)
                    return ok

                await gated(tmp, "results")
                await commit_upload(job_id, tmp, tx)
            finally:
                await objects.drop(key)
        return {"state": "succeeded", "result_checksum": sha256}

    app.include_router(objects_router(objects, before_body))

    @r.post("/jobs/{job_id}/fail")
    def fail(job_id: str, body: FailIn, lease: str = Header(..., alias=LEASE_HEADER)):
        """The engine raised: the job fails with that error. With `"retry": true` (its
        process was killed by a signal) it is queued again, the attempt counted and the
        error its message, while attempts remain; the answer says which."""
        def tx(conn):
            state = queue.fail(conn, job_id, lease, body.worker, body.error,
                               retry=body.retry)
            queue.child_ended(conn, job_id, lease, body.worker, "failed")
            queue.settle_attached(conn, actor=body.worker, ended=job_id)
            return state

        state = write(tx)
        if not state:
            raise lease_lost(job_id)
        return {"state": state}

    @r.post("/jobs/{job_id}/release")
    def release(job_id: str, body: ReleaseIn, lease: str = Header(..., alias=LEASE_HEADER)):
        """The worker gives the job back (stopping, or its child was ended): queued
        again, the attempt not counted; for a job taken from it (cancelled, failed by the
        wall-time limit), this confirms the child gone so that a retry can be claimed."""
        def tx(conn):
            back = queue.release(conn, job_id, lease, body.worker, body.reason,
                                 wait_for_stage=body.wait_for_stage)
            ended = queue.child_ended(conn, job_id, lease, body.worker, body.reason)
            return back, ended

        back, ended = write(tx)
        if not (back or ended):
            raise lease_lost(job_id)
        return {"released": back}

    return r
