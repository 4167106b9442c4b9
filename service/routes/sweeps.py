"""/v1/sweeps: submit (expansion validated whole first), list, show, cancel, delete,
the wide summary."""

import json
import shutil
import time

from fastapi import APIRouter, Header, HTTPException, Query
from fastapi.responses import JSONResponse, PlainTextResponse, Response

from .. import queue, reads, storage
from ..http import idempotency
from ..sweeps import table
from ..reads import get_sweep_or_404, sweep_out
from ..contract.schemas import SweepCreated, SweepIn, SweepOut
from ..sweeps.budget_check import budget_of
from ..sweeps.expansion import SweepError, body_json, expand, varied_paths
from .common import ACTOR, db_of, unprocessable


def create_sweep_in(conn, settings, body: SweepIn, jobs, schedule_id=None, actor=ACTOR):
    """Store a sweep and its (already expanded and validated) jobs on `conn`."""
    from sqlalchemy import text

    sid = queue.new_id("s")
    varied = varied_paths(body.grid, body.zip, body.overrides)
    conn.execute(text(
        "INSERT INTO sweeps (id, name, body_json, varied, n_jobs, cancelled, "
        "schedule_id, created_at, study_json) VALUES (:id, :name, :body, :varied, :n, :c, "
        ":sch, :t, :study)"), {"id": sid, "name": body.name,
                 "study": None if body.study is None else json.dumps(body.study.stored()),
                 "body": queue.pack_body(conn, body_json(body.base, body.grid, body.zip,
                                                          body.overrides)),
                 "varied": json.dumps(varied), "n": len(jobs), "c": False,
                 "sch": schedule_id, "t": time.time()})
    rows = queue.enqueue(conn, [{"spec_hash": h, "spec_json": js,
                                 "priority": body.priority, "params": params}
                                for params, _exp, js, h in jobs],
                         actor=actor, sweep_id=sid, force=body.force,
                         max_attempts=settings.max_attempts)
    out = sweep_out(conn, get_sweep_or_404(conn, sid))
    out["job_ids"] = [r["id"] for r in rows]
    return out


def router(app, settings):
    r = APIRouter(prefix="/v1/sweeps", tags=["sweeps"])

    @r.post("", status_code=201, response_model=SweepCreated)
    def submit_sweep(body: SweepIn, idempotency_key: str | None = Header(
            None, alias=idempotency.HEADER, max_length=idempotency.MAX_KEY,
            description="resending the same body with the same key returns the first "
                        "answer and stores nothing (24 h)")):
        """Validate the whole expansion, then store the sweep and its jobs in one
        transaction (nothing stored on any bad combination)."""
        idempotency.check_key(idempotency_key)
        try:
            jobs = expand(body.base, body.grid, body.zip, body.overrides,
                          max_jobs=settings.max_sweep_jobs,
                          max_particles=settings.max_particles,
                          budget=budget_of(settings),
                          max_spec_bytes=settings.max_sweep_spec_bytes)
        except SweepError as exc:
            raise unprocessable(exc.errors)
        return idempotency.run_once(
            db_of(app), "POST /v1/sweeps", idempotency_key, idempotency.body_hash(body),
            settings.idempotency_seconds,
            lambda conn: create_sweep_in(conn, settings, body, jobs))

    @r.get("", response_model=list[SweepOut])
    def list_sweeps(limit: int = Query(200, ge=1, le=10_000)):
        with db_of(app).read() as conn:
            return reads.sweeps_out(conn, limit)

    @r.get("/{sweep_id}", response_model=SweepOut)
    def show_sweep(sweep_id: str):
        with db_of(app).read() as conn:
            return sweep_out(conn, get_sweep_or_404(conn, sweep_id))

    @r.post("/{sweep_id}/cancel", response_model=SweepOut)
    def cancel_sweep(sweep_id: str):
        with db_of(app).write() as conn:
            get_sweep_or_404(conn, sweep_id)
            counts, _ = queue.sweep_counts(conn, sweep_id)
            if not counts["queued"] + counts["running"]:
                raise HTTPException(409, f"sweep {sweep_id} has no queued or running jobs "
                                         f"to cancel")
            queue.cancel_sweep(conn, sweep_id, ACTOR)
            return sweep_out(conn, get_sweep_or_404(conn, sweep_id))

    @r.delete("/{sweep_id}", status_code=204)
    def delete_sweep(sweep_id: str):
        with db_of(app).write() as conn:
            get_sweep_or_404(conn, sweep_id)
            ids = [j["id"] for j in queue.list_jobs(conn, sweep=sweep_id, limit=10 ** 9)]
            deleted = queue.delete_sweep(conn, sweep_id)
        if deleted is None:
            raise HTTPException(409, f"sweep {sweep_id} still has queued or running jobs; "
                                     f"cancel it first")
        orphans, gone = deleted
        store = storage.of(settings)
        store.delete_files(orphans, ids)   # results, checkpoints, uploads
        # the figures, exports and movies drawn from files no job has any more
        for checksum in gone:
            for rendered in ("exports", "movies"):
                store.delete_tree(f"{rendered}/{checksum}")
            for cache in ("plots", "exports", "movies"):    # this replica's work folders
                shutil.rmtree(settings.data_dir / cache / checksum, ignore_errors=True)
        shutil.rmtree(settings.plots_dir / "sweeps" / sweep_id, ignore_errors=True)
        return Response(status_code=204)

    @r.get("/{sweep_id}/summary")
    def sweep_summary(sweep_id: str, format: str = Query("json", pattern="^(json|csv)$"),
                      aggregate: str | None = None):
        with db_of(app).read() as conn:
            s = get_sweep_or_404(conn, sweep_id)
            found = queue.sweep_table_rows(conn, sweep_id)    # the results table
        varied = s.varied if isinstance(s.varied, list) else json.loads(s.varied)
        rows = table.table_sweep_rows(found, varied)
        if aggregate:
            if aggregate not in varied:
                raise unprocessable([(["query", "aggregate"],
                                      f"{aggregate} is not varied in this sweep "
                                      f"(varied: {', '.join(varied) or 'nothing'})")])
            rows = table.aggregate(rows, aggregate, varied)
        if format == "csv":
            return PlainTextResponse(table.to_csv(rows), media_type="text/csv")
        return JSONResponse({"sweep_id": sweep_id, "varied": varied, "rows": rows})

    return r
