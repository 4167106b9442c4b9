"""POST /v1/sweeps/{id}/extend: new grid values or zip tuples added to a stored sweep
(service/sweeps/extension.py); the existing jobs keep their ids, only the new state
points become jobs, each reusing a stored result where one exists (queue.enqueue)."""

import json

from fastapi import APIRouter, Header, HTTPException
from sqlalchemy import text

from .. import queue
from ..contract.schemas import SweepExtend, SweepExtended
from ..http import idempotency
from ..reads import get_sweep_or_404, sweep_out
from ..sweeps.budget_check import budget_of
from ..sweeps.expansion import SweepError
from ..sweeps.extension import new_jobs
from ..queue.spec_store import unpack_body
from .common import ACTOR, db_of, unprocessable


def _params(stored):
    """A job's params as read (JSON text on SQLite, already parsed on PostgreSQL)."""
    return stored if isinstance(stored, dict) else json.loads(stored or "{}")


def extend_in(conn, settings, sweep_id, body: SweepExtend, actor=ACTOR):
    """Extend a sweep on `conn` (a write transaction): 404, 409 (cancelled) or 422
    before anything is written."""
    conn.execute(text("UPDATE sweeps SET n_jobs = n_jobs WHERE id = :id"),
                 {"id": sweep_id})         # holds the row: one extension at a time
    s = get_sweep_or_404(conn, sweep_id)
    if s.cancelled:
        raise HTTPException(409, f"sweep {sweep_id} was cancelled; submit a new sweep")
    stored = unpack_body(conn, conn.execute(text(
        "SELECT body_json FROM sweeps WHERE id = :id"), {"id": sweep_id}).scalar())
    old = conn.execute(text("SELECT params, priority, seq FROM jobs WHERE sweep_id = :s"),
                       {"s": sweep_id}).fetchall()
    try:
        ext, jobs, total = new_jobs(
            stored, [_params(r.params) for r in old], body.grid, body.zip,
            max_jobs=settings.max_sweep_jobs, max_particles=settings.max_particles,
            budget=budget_of(settings), max_spec_bytes=settings.max_sweep_spec_bytes)
    except SweepError as exc:
        raise unprocessable(exc.errors)
    priority = body.priority if body.priority is not None else \
        max((r.priority for r in old), default=0)
    rows = queue.enqueue(conn, [{"spec_hash": h, "spec_json": js, "priority": priority,
                                 "params": params} for params, _exp, js, h in jobs],
                         actor=actor, sweep_id=sweep_id, force=body.force,
                         max_attempts=settings.max_attempts,
                         seq_start=max((r.seq for r in old), default=-1) + 1) if jobs else []
    conn.execute(text("UPDATE sweeps SET body_json = :b, n_jobs = :n WHERE id = :id"),
                 {"b": queue.pack_body(conn, json.dumps(ext, sort_keys=True)),
                  "n": len(old) + len(rows), "id": sweep_id})
    out = sweep_out(conn, get_sweep_or_404(conn, sweep_id))
    out["job_ids"] = [r["id"] for r in rows]
    out["reused"] = sum(1 for r in rows if r["reused_from"])
    return out


def router(app, settings):
    r = APIRouter(prefix="/v1/sweeps", tags=["sweeps"])

    @r.post("/{sweep_id}/extend", response_model=SweepExtended)
    def extend_sweep(sweep_id: str, body: SweepExtend, idempotency_key: str | None = Header(
            None, alias=idempotency.HEADER, max_length=idempotency.MAX_KEY,
            description="resending the same body with the same key returns the first "
                        "answer and stores nothing (24 h)")):
        """Add grid values (e.g. seeds 6–10) or zip tuples to a sweep. The existing jobs
        keep their ids; only the new state points become jobs (one whose spec has a
        result already reuses it); the budget and WETDEM_MAX_SWEEP_JOBS apply to the
        extended total. A path the sweep does not vary, a value it has already, a bad
        value: a 422 naming the field, nothing stored."""
        idempotency.check_key(idempotency_key)
        return idempotency.run_once(
            db_of(app), f"POST /v1/sweeps/{sweep_id}/extend", idempotency_key,
            idempotency.body_hash(body), settings.idempotency_seconds,
            lambda conn: extend_in(conn, settings, sweep_id, body), status=200)

    return r
