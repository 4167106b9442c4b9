"""Verification of stored stage states (service/queue/verify.py), and the views of it.

Workers: `POST /v1/worker/verify/claim` hands out a stage to recompute — only to a worker
whose name and client address both differ from the producer's, of the same engine
identity — with a lease renewed by `POST …/verify/{id}/heartbeat`; `GET
…/verify/{id}/stages/{key}` serves the entry under test and the cached states of its
ancestors in the plan (the recomputation's inputs); `POST …/verify/{id}/result` takes the
verdict (match, mismatch, error, gone). A mismatch evicts the entry, and what was built
on it, and makes the jobs that used it suspect. Every call is fenced by the lease token.

Users: `GET /v1/jobs/{id}/stages` (the stages a job was served or stored, each verified,
unverified, mismatch or evicted) and `GET /v1/stages/{key}` (an entry's provenance and
its verifications).
"""

from typing import Literal

from fastapi import APIRouter, Header, HTTPException, Path, Request
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field

from .. import queue
from ..queue import verify as vq
from ..reads import get_job_or_404
from ..contract.schemas import iso
from ..http.uploads import SHA_HEADER
from .common import db_of
from .stages import LEASE_HEADER, client_addr, framed_sha, live_blob, stage_key, stage_store


class ClaimIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    worker: str = Field(..., min_length=1, max_length=200)
    engine: str = Field(..., min_length=1, max_length=80)


class VerdictIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    worker: str = Field(..., min_length=1, max_length=200)
    verdict: Literal["match", "mismatch", "error", "gone"]
    detail: str = Field("", max_length=4000)


# a verification's id: the table's 32-bit integer key (larger ids are a 422, not a 500)
VerificationId = Path(..., ge=1, le=2 ** 31 - 1)


def lost(vid):
    return HTTPException(409, f"verification {vid}: this lease is not its own any more")


def router(app, settings):
    r = APIRouter(prefix="/v1/worker/verify", tags=["worker"])
    timing = {"lease_seconds": settings.lease_seconds,
              "heartbeat_seconds": settings.heartbeat_seconds}

    def write(fn):
        with db_of(app).write() as conn:
            return fn(conn)

    @r.post("/claim")
    def claim(body: ClaimIn, request: Request):
        """{"task": {id, key, sha256, spec_json, lease_token, …} | null}: a stored stage
        to recompute, never one this worker (by name or address) stored."""
        addr = client_addr(request)
        task = write(lambda conn: vq.claim(conn, body.worker, addr, body.engine,
                                           settings.lease_seconds))
        if task is None:
            return {"task": None, **timing}
        keep = ("id", "key", "sha256", "engine", "spec_hash", "spec_json", "lease_token",
                "attempts")
        return {"task": {k: task[k] for k in keep}, **timing}

    @r.post("/{vid}/heartbeat")
    def heartbeat(vid: int = VerificationId,
                  lease: str = Header(..., alias=LEASE_HEADER)):
        if not write(lambda conn: vq.heartbeat(conn, vid, lease, settings.lease_seconds)):
            raise lost(vid)
        return timing

    @r.get("/{vid}/stages/{key}")
    def get_stage(key: str, vid: int = VerificationId,
                  lease: str = Header(..., alias=LEASE_HEADER)):
        """The entry under test, or a cached state of one of its ancestors; 404 "no
        stage" when it is not stored (any more)."""
        stage_key(key)

        def tx(conn):
            task = vq.held(conn, vid, lease)
            if task is None:
                raise lost(vid)
            plan = app.state.stage_plans.get(task["spec_hash"], task["engine"],
                                             lambda: queue.spec_of(conn, task["spec_hash"]))
            keys, parents = plan["keys"], plan["parents"]
            chain, k = set(), parents[keys.index(task["key"])]
            while k is not None:
                chain.add(keys[k])
                k = parents[k]
            if key != task["key"] and key not in chain:
                raise HTTPException(403, f"stage {key} is not an input of the stage under "
                                         f"verification {vid}")
            return task, queue.stage_entry(conn, key)

        task, entry = write(tx)
        st = stage_store(app, settings)
        if key == task["key"] and (entry is None or entry["sha256"] != task["sha256"]
                                   or framed_sha(st.path / key) != task["sha256"]):
            entry = None
        data = live_blob(st, entry)
        if data is None:
            raise HTTPException(404, f"no stage {key}")
        return Response(data, media_type="application/octet-stream",
                        headers={SHA_HEADER: entry["sha256"]})

    @r.post("/{vid}/result")
    def result(body: VerdictIn, vid: int = VerificationId,
               lease: str = Header(..., alias=LEASE_HEADER)):
        """The verdict. A mismatch evicts the entry (and the entries of the jobs made
        suspect by it) and marks those jobs suspect."""
        st = stage_store(app, settings)

        def tx(conn):
            out = vq.finish(conn, vid, lease, body.worker, body.verdict, body.detail)
            for key, sha in (out or {}).get("evicted", []):
                if framed_sha(st.path / key) == sha:   # not a newer entry's file
                    (st.path / key).unlink(missing_ok=True)
            return out

        out = write(tx)
        if out is None:
            raise lost(vid)
        return {"verdict": body.verdict, "suspect": out["suspect"],
                "evicted": len(out["evicted"])}

    return r


def views(app, settings):
    """The users' side: a job's stages, an entry's provenance."""
    u = APIRouter(prefix="/v1", tags=["stages"])

    @u.get("/jobs/{job_id}/stages")
    def job_stages(job_id: str):
        """The stage states the job was served ("used") or stored ("stored"), each
        verified, unverified, mismatch or evicted, with its producer."""
        with db_of(app).read() as conn:
            job = get_job_or_404(conn, job_id)
            stages = vq.job_stages(conn, job_id)
        return {"job": job_id, "suspect": bool(job.get("suspect")), "stages": stages}

    @u.get("/stages/{key}")
    def stage_entry(key: str):
        """Who stored stage `key` (job, worker, client address, engine identity), its
        status and its verifications."""
        stage_key(key)
        with db_of(app).read() as conn:
            entry = queue.stage_entry(conn, key)
            checks = vq.entry_verifications(conn, key)
        if entry is None and not checks:
            raise HTTPException(404, f"no stage entry {key}")
        if entry is not None:
            entry = {**entry, "stored_at": iso(entry["stored_at"]),
                     "verified_at": iso(entry["verified_at"])}
        for c in checks:
            c["created_at"], c["finished_at"] = iso(c["created_at"]), iso(c["finished_at"])
        return {"key": key, "entry": entry, "verifications": checks}

    return u
