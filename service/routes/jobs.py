"""/v1/jobs: submit, list, show, cancel, retry."""

import json
import time

from fastapi import APIRouter, Header, HTTPException, Query

from engine.io.spec import SpecError, canonical_json, load_spec, spec_hash

from .. import queue, reads
from ..http import idempotency
from ..models import JobState
from ..sweeps.budget_check import enforce_budget
from ..contract.schemas import JobDetail, JobIn, JobOut, iso, job_out
from ..contract.where import WhereError, parse as parse_where
from .common import ACTOR, db_of, spec_errors, unprocessable
from .worker import SEEN_SECONDS


def router(app, settings):
    r = APIRouter(prefix="/v1/jobs", tags=["jobs"])

    @r.post("", status_code=201, response_model=JobOut)
    def submit_job(body: JobIn, idempotency_key: str | None = Header(
            None, alias=idempotency.HEADER, max_length=idempotency.MAX_KEY,
            description="resending the same body with the same key returns the first "
                        "answer and stores nothing (24 h)")):
        idempotency.check_key(idempotency_key)
        try:
            exp = load_spec(body.spec)
        except SpecError as exc:
            raise unprocessable(spec_errors(exc, ["body", "spec"]))
        enforce_budget(exp, settings)   # particles, ramp levels, stresses, steps

        def create(conn):
            (row,) = queue.enqueue(conn, [{"spec_hash": spec_hash(exp),
                                           "spec_json": canonical_json(exp),
                                           "priority": body.priority, "params": {}}],
                                   actor=ACTOR, force=body.force,
                                   max_attempts=settings.max_attempts)
            return job_out(queue.get_job(conn, row["id"]), time.time())

        return idempotency.run_once(db_of(app), "POST /v1/jobs", idempotency_key,
                                    idempotency.body_hash(body),
                                    settings.idempotency_seconds, create)

    @r.get("", response_model=list[JobOut])
    def list_jobs(state: JobState | None = None, sweep: str | None = None,
                  limit: int = Query(1000, ge=1, le=100_000),
                  where: list[str] | None = Query(
                      None, max_length=20, description=(
                          "PATH=VALUE on the job's spec, repeatable (AND): "
                          "where=protocol.wetting.friction=0.2&where=specimen.seed=3; "
                          "numbers match numerically, strings exactly"))):
        try:
            filters = parse_where(where)
        except WhereError as exc:
            raise unprocessable([(["query", "where"], str(exc))])
        with db_of(app).read() as conn:
            rows = reads.jobs(conn, state.value if state else None, sweep, limit, filters)
        now = time.time()
        return [job_out(j, now) for j in rows]

    @r.get("/{job_id}", response_model=JobDetail)
    def show_job(job_id: str):
        with db_of(app).read() as conn:
            detail = reads.job_detail(conn, job_id)
            if detail is None:
                raise HTTPException(404, f"no job {job_id}")
            job, spec_json, events, dropped = detail
            spec = json.loads(spec_json)
        for e in events:
            e["at"] = iso(e["at"])
        return {**job_out(job, time.time()), "spec": spec, "events": events,
                "events_dropped": dropped}

    def transition(job_id, change, allowed, verb):
        """Apply queue.cancel or queue.retry; 404 without the job, 409 if its state
        does not allow the change."""
        with db_of(app).write() as conn:
            changed, state = change(conn, job_id, ACTOR)
            if state is None:
                raise HTTPException(404, f"no job {job_id}")
            job = queue.get_job(conn, job_id)
        if not changed:
            raise HTTPException(409, f"job {job_id} is {state}; only {allowed} jobs can be "
                                     f"{verb}")
        return job_out(job, time.time())

    @r.post("/{job_id}/cancel", response_model=JobOut)
    def cancel_job(job_id: str):
        return transition(job_id, queue.cancel, "queued or running", "cancelled")

    @r.post("/{job_id}/retry", response_model=JobOut)
    def retry_job(job_id: str):
        """Failed, cancelled, suspect or queued → queued with fresh attempts; a job of an
        engine identity no worker has is re-pinned to the service's (its events say so)."""
        seen = getattr(app.state, "workers", None)
        served = {e for _w, e, _age, _idle in seen.recent()} if seen else set()

        def retry(conn, jid, actor):     # and those other replicas served lately
            heard = served | queue.engines_heard(conn, SEEN_SECONDS)
            return queue.retry(conn, jid, actor, served=heard)

        return transition(job_id, retry, "failed, cancelled, suspect or queued",
                          "retried")

    return r
