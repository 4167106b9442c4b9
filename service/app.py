"""The FastAPI service: jobs, sweeps and their results (design.md "The service").

`create_app(settings)` builds the app and does no work at import. Handlers are thin:
validation (engine.spec, service.sweeps), the queue's SQL (service.queue) and the
results file (engine.results).
"""

import json
import threading
import time
from contextlib import asynccontextmanager
from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter, FastAPI, HTTPException, Query, Request
from fastapi.responses import (FileResponse, JSONResponse, PlainTextResponse, RedirectResponse,
                               Response)

from engine.spec import SpecError, load_spec, canonical_json, spec_hash

from . import metrics, queue, schedules, security, table
from .db import Database
from .models import JobState
from pydantic import ValidationError

from .schemas import (JobDetail, JobIn, JobOut, ScheduleIn, SchedulePatch, SweepCreated,
                      SweepIn, SweepOut, iso, job_out, sweep_state)
from .settings import Settings
from .sweeps import SweepError, body_json, expand, varied_paths

ACTOR = "api"


def unprocessable(errors):
    """422 in FastAPI's shape: detail = [{loc, msg, type}]."""
    return HTTPException(status_code=422, detail=[
        {"loc": list(loc), "msg": msg, "type": "value_error"} for loc, msg in errors])


def _spec_errors(exc, prefix):
    return [(prefix + (p.split(".") if p else []), m) for p, m in exc.errors]


class Sweeper(threading.Thread):
    """Requeues jobs whose lease expired (and fails those past the attempt limit)."""

    def __init__(self, db, every):
        super().__init__(name="wetdem-sweeper", daemon=True)
        self.db, self.every = db, every
        self.stop = threading.Event()

    def run(self):
        while not self.stop.wait(self.every):
            try:
                with self.db.write() as conn:
                    queue.requeue_expired(conn, actor="service")
            except Exception:  # the database may be briefly unavailable; try again
                pass


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app):
        settings.ensure_dirs()
        db = Database(settings.sqlalchemy_url)
        db.upgrade()
        app.state.db = db
        sweeper = Sweeper(db, settings.sweeper_seconds)
        sweeper.start()
        scheduler = schedules.Scheduler(db, settings, create_sweep_in,
                                        every=settings.scheduler_seconds)
        scheduler.start()
        yield
        sweeper.stop.set()
        scheduler.stop.set()
        db.dispose()

    app = FastAPI(title="wetdem", version=_version(), lifespan=lifespan,
                  description="2D DEM of wetting-induced collapse in an oedometer: "
                              "experiments, sweeps and their results.")
    app.state.settings = settings

    @app.middleware("http")
    async def require_token(request: Request, call_next):
        if not security.authorized(request, settings.api_token):
            if request.method == "GET" and "text/html" in request.headers.get("accept", ""):
                from urllib.parse import quote

                target = request.url.path + (f"?{request.url.query}" if request.url.query
                                             else "")
                return RedirectResponse(f"/login?next={quote(target)}", status_code=303)
            return JSONResponse(status_code=401, headers={"WWW-Authenticate": "Bearer"},
                                content={"detail": "this service needs its API token: "
                                                   "Authorization: Bearer <token>"})
        return await call_next(request)

    @app.middleware("http")
    async def limit_body(request: Request, call_next):
        size = request.headers.get("content-length")
        if size is not None and size.isdigit() and int(size) > settings.max_body_bytes:
            return JSONResponse(status_code=413, content={
                "detail": f"request body of {size} bytes is over the limit of "
                          f"{settings.max_body_bytes} bytes"})
        return await call_next(request)

    @app.get("/healthz", tags=["health"])
    def healthz():
        with app.state.db.read() as conn:
            conn.exec_driver_sql("SELECT 1")
        return {"status": "ok", "version": _version()}

    @app.get("/metrics", tags=["health"], include_in_schema=True)
    def prometheus_metrics():
        body, content_type = metrics.render(app.state.db)
        return Response(body, media_type=content_type)

    app.include_router(_jobs_router(app, settings))
    app.include_router(_schedules_router(app, settings))
    app.include_router(_sweeps_router(app, settings))
    app.include_router(_results_router(app, settings))
    from . import web  # the HTML pages (/, /sweeps/…, /jobs/…, /login) and /static

    web.install(app, settings)
    return app


def _version():
    from engine import __version__

    return __version__


def _db(app) -> Database:
    return app.state.db


def _get_job_or_404(conn, job_id):
    job = queue.get_job(conn, job_id)
    if job is None:
        raise HTTPException(404, f"no job {job_id}")
    return job


# ------------------------------------------------------------------ jobs


def _jobs_router(app, settings):
    r = APIRouter(prefix="/v1/jobs", tags=["jobs"])

    @r.post("", status_code=201, response_model=JobOut)
    def submit_job(body: JobIn):
        try:
            exp = load_spec(body.spec)
        except SpecError as exc:
            raise unprocessable(_spec_errors(exc, ["body", "spec"]))
        count = exp.specimen.count or len(exp.specimen.particles_csv.splitlines()) - 1
        if count > settings.max_particles:
            raise unprocessable([(["body", "spec", "specimen", "count"],
                                  f"{count} particles, more than the limit of "
                                  f"{settings.max_particles}")])
        with _db(app).write() as conn:
            (row,) = queue.enqueue(conn, [{"spec_hash": spec_hash(exp),
                                           "spec_json": canonical_json(exp),
                                           "priority": body.priority, "params": {}}],
                                   actor=ACTOR, force=body.force,
                                   max_attempts=settings.max_attempts)
            job = queue.get_job(conn, row["id"])
        return job_out(job, time.time())

    @r.get("", response_model=list[JobOut])
    def list_jobs(state: JobState | None = None, sweep: str | None = None,
                  limit: int = Query(1000, ge=1, le=100_000)):
        with _db(app).read() as conn:
            rows = queue.list_jobs(conn, state.value if state else None, sweep, limit)
        now = time.time()
        return [job_out(j, now) for j in rows]

    @r.get("/{job_id}", response_model=JobDetail)
    def show_job(job_id: str):
        with _db(app).read() as conn:
            job = _get_job_or_404(conn, job_id)
            spec = json.loads(queue.spec_of(conn, job["spec_hash"]))
            events = queue.job_events(conn, job_id)
        for e in events:
            e["at"] = iso(e["at"])
        return {**job_out(job, time.time()), "spec": spec, "events": events}

    def transition(job_id, change, allowed, verb):
        """Apply queue.cancel or queue.retry; 404 without the job, 409 if its state
        does not allow the change."""
        with _db(app).write() as conn:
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
        return transition(job_id, queue.retry, "failed or cancelled", "retried")

    return r


# ------------------------------------------------------------------ sweeps


def _sweep_out(conn, s):
    counts, progress = queue.sweep_counts(conn, s.id)
    return {"id": s.id, "name": s.name, "n_jobs": s.n_jobs, "state": sweep_state(counts),
            "counts": counts, "progress": progress / s.n_jobs if s.n_jobs else 1.0,
            "varied": s.varied if isinstance(s.varied, list) else json.loads(s.varied),
            "cancelled": bool(s.cancelled), "created_at": iso(s.created_at)}


def _get_sweep(conn, sweep_id):
    s = queue.get_sweep(conn, sweep_id)
    if s is None:
        raise HTTPException(404, f"no sweep {sweep_id}")
    return s


def create_sweep_in(conn, settings, body: SweepIn, jobs, schedule_id=None, actor=ACTOR):
    """Store a sweep and its (already expanded and validated) jobs on `conn`."""
    from sqlalchemy import text

    sid = queue.new_id("s")
    varied = varied_paths(body.grid, body.zip, body.overrides)
    conn.execute(text(
        "INSERT INTO sweeps (id, name, body_json, varied, n_jobs, cancelled, "
        "schedule_id, created_at) VALUES (:id, :name, :body, :varied, :n, :c, :sch, "
        ":t)"), {"id": sid, "name": body.name,
                 "body": body_json(body.base, body.grid, body.zip, body.overrides),
                 "varied": json.dumps(varied), "n": len(jobs), "c": False,
                 "sch": schedule_id, "t": time.time()})
    rows = queue.enqueue(conn, [{"spec_hash": h, "spec_json": js,
                                 "priority": body.priority, "params": params}
                                for params, _exp, js, h in jobs],
                         actor=actor, sweep_id=sid, force=body.force,
                         max_attempts=settings.max_attempts)
    out = _sweep_out(conn, _get_sweep(conn, sid))
    out["job_ids"] = [r["id"] for r in rows]
    return out


def create_sweep(db, settings, body: SweepIn, schedule_id=None, actor=ACTOR):
    """Validate the whole expansion, then store the sweep and its jobs in one
    transaction. Raises SweepError (nothing stored) on any bad combination."""
    jobs = expand(body.base, body.grid, body.zip, body.overrides,
                  max_jobs=settings.max_sweep_jobs, max_particles=settings.max_particles)
    with db.write() as conn:
        return create_sweep_in(conn, settings, body, jobs, schedule_id, actor)


def _sweeps_router(app, settings):
    r = APIRouter(prefix="/v1/sweeps", tags=["sweeps"])

    @r.post("", status_code=201, response_model=SweepCreated)
    def submit_sweep(body: SweepIn):
        try:
            return create_sweep(_db(app), settings, body)
        except SweepError as exc:
            raise unprocessable(exc.errors)

    @r.get("", response_model=list[SweepOut])
    def list_sweeps(limit: int = Query(200, ge=1, le=10_000)):
        with _db(app).read() as conn:
            return [_sweep_out(conn, s) for s in queue.list_sweeps(conn, limit)]

    @r.get("/{sweep_id}", response_model=SweepOut)
    def show_sweep(sweep_id: str):
        with _db(app).read() as conn:
            return _sweep_out(conn, _get_sweep(conn, sweep_id))

    @r.post("/{sweep_id}/cancel", response_model=SweepOut)
    def cancel_sweep(sweep_id: str):
        with _db(app).write() as conn:
            _get_sweep(conn, sweep_id)
            counts, _ = queue.sweep_counts(conn, sweep_id)
            if not counts["queued"] + counts["running"]:
                raise HTTPException(409, f"sweep {sweep_id} has no queued or running jobs "
                                         f"to cancel")
            queue.cancel_sweep(conn, sweep_id, ACTOR)
            return _sweep_out(conn, _get_sweep(conn, sweep_id))

    @r.delete("/{sweep_id}", status_code=204)
    def delete_sweep(sweep_id: str):
        with _db(app).write() as conn:
            _get_sweep(conn, sweep_id)
            orphans = queue.delete_sweep(conn, sweep_id)
        if orphans is None:
            raise HTTPException(409, f"sweep {sweep_id} still has queued or running jobs; "
                                     f"cancel it first")
        for p in orphans:
            Path(p).unlink(missing_ok=True)
        return Response(status_code=204)

    @r.get("/{sweep_id}/summary")
    def sweep_summary(sweep_id: str, format: str = Query("json", pattern="^(json|csv)$"),
                      aggregate: str | None = None):
        with _db(app).read() as conn:
            s = _get_sweep(conn, sweep_id)
            jobs = queue.list_jobs(conn, sweep=sweep_id, limit=10**9)
        varied = s.varied if isinstance(s.varied, list) else json.loads(s.varied)
        rows = table.sweep_rows(jobs, varied)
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


# ------------------------------------------------------------------ results


@lru_cache(maxsize=16)
def _load_results(path, checksum):
    from engine import results

    return results.load(path)


def _results_router(app, settings):
    r = APIRouter(prefix="/v1/jobs/{job_id}", tags=["results"])

    def finished(job_id):
        with _db(app).read() as conn:
            job = _get_job_or_404(conn, job_id)
        if job["state"] != JobState.succeeded.value or not job["result_path"]:
            when = "yet" if job["state"] in ("queued", "running") else "(it did not succeed)"
            raise HTTPException(409, f"job {job_id} is {job['state']}: no results {when}")
        return job

    def loaded(job_id):
        job = finished(job_id)
        if not Path(job["result_path"]).exists():
            raise HTTPException(410, f"the results file of job {job_id} is gone")
        return job, _load_results(job["result_path"], job["result_checksum"])

    @r.get("/results")
    def summary(job_id: str):
        return JSONResponse(json.loads(finished(job_id)["summary_json"]))

    def curves(job_id, curve_keys, wetting_keys):
        """The named columns of the compression (and reference) curves and of every
        wetting entry of a job's summary."""
        s = json.loads(finished(job_id)["summary_json"])
        out = {"compression": {k: s["compression"][k] for k in curve_keys},
               "wetting": [{k: w.get(k) for k in wetting_keys} for w in s["wetting"]]}
        if "reference_compression" in s:
            out["reference_compression"] = {k: s["reference_compression"][k]
                                            for k in curve_keys}
        return out

    @r.get("/results/void-ratio")
    def void_ratio(job_id: str):
        return curves(job_id, ("sigma_v_mpa", "e"),
                      ("sigma_v_mpa", "kind", "e_before", "e_after", "delta_e",
                       "vertical_strain"))

    @r.get("/results/stress-path")
    def stress_path(job_id: str):
        return curves(job_id, ("sigma_v_mpa", "sigma_h_mpa"),
                      ("sigma_v_mpa", "sigma_h_before_mpa", "sigma_h_after_mpa"))

    @r.get("/results/k0")
    def k0(job_id: str):
        return curves(job_id, ("sigma_v_mpa", "k0"),
                      ("sigma_v_mpa", "k0_before", "k0_after", "k0_eq10_before",
                       "k0_eq10_after"))

    @r.get("/results/gsd")
    def gsd(job_id: str):
        _, res = loaded(job_id)
        return {label: {k: res.analysis[label]["gsd"][k].tolist() for k in
                        ("diameter_mm", "count", "percent_finer_by_mass",
                         "percent_finer_by_number")} for label in res.analysis}

    @r.get("/results/fractal")
    def fractal(job_id: str):
        _, res = loaded(job_id)
        out = {}
        for label, an in res.analysis.items():
            f = an["fractal"]
            out[label] = {"A": _num(f["A"]), "B": _num(f["B"]), "r2": _num(f["r2"]),
                          "cutoff_mm": _num(f["cutoff_mm"]),
                          "points": f["points"].tolist()}
        return out

    @r.get("/results/fabric")
    def fabric(job_id: str):
        _, res = loaded(job_id)
        out = {}
        for label, an in res.analysis.items():
            fab = an["fabric"]
            out[label] = {**{k: [_num(v) for v in fab[k].tolist()] for k in
                             ("theta_deg", "count", "density", "mean_fn", "mean_ft")},
                          "a_kn": _num(an["a"] / 1e3), "b_kn": _num(an["b"] / 1e3),
                          "c_kn": _num(an["c"] / 1e3), "k0_eq10": _num(an["k0_eq10"])}
        return out

    @r.get("/plots")
    def plot_names(job_id: str):
        from engine import plots

        _, res = loaded(job_id)
        return {"plots": plots.plot_names(res)}

    @r.get("/plots/{name}.png")
    def plot(job_id: str, name: str):
        from engine import plots

        job, res = loaded(job_id)
        if name not in plots.plot_names(res):
            raise HTTPException(404, f"no plot {name!r} for job {job_id}")
        cache = settings.plots_dir / job["result_checksum"] / f"{name}.png"
        if not cache.exists():
            cache.parent.mkdir(parents=True, exist_ok=True)
            tmp = cache.with_suffix(".tmp")
            tmp.write_bytes(plots.render(res, name))
            tmp.replace(cache)
        return FileResponse(cache, media_type="image/png")

    @r.get("/hdf5")
    def hdf5(job_id: str):
        job = finished(job_id)
        if not Path(job["result_path"]).exists():
            raise HTTPException(410, f"the results file of job {job_id} is gone")
        return FileResponse(job["result_path"], media_type="application/x-hdf5",
                            filename=f"{job_id}.h5",
                            headers={"ETag": f'"{job["result_checksum"]}"'})

    return r


def _num(v):
    v = float(v)
    return v if v == v and abs(v) != float("inf") else None


# ------------------------------------------------------------------ schedules


def _schedule_out(conn, row):
    fired = schedules.firings(conn, row["id"], limit=20)
    return {**row, "next_fire_at": iso(row["next_fire_at"]),
            "last_fire_at": iso(row["last_fire_at"]), "created_at": iso(row["created_at"]),
            "updated_at": iso(row["updated_at"]),
            "firings": [{"fire_time": iso(f["fire_time"]), "sweep_id": f["sweep_id"],
                         "error": f["error"]} for f in fired]}


def _check_schedule(settings, cron, timezone, sweep):
    errors = [(["body", field], msg) for field, msg in schedules.check(cron, timezone)]
    if sweep is not None:
        try:
            body = SweepIn(**sweep)
            expand(body.base, body.grid, body.zip, body.overrides,
                   max_jobs=settings.max_sweep_jobs, max_particles=settings.max_particles)
        except SweepError as exc:
            errors += [(["body", "sweep"] + list(loc)[1:], m) for loc, m in exc.errors]
        except ValidationError as exc:
            errors += [(["body", "sweep"] + list(e["loc"]), e["msg"]) for e in exc.errors()]
    if errors:
        raise unprocessable(errors)


def _schedules_router(app, settings):
    r = APIRouter(prefix="/v1/schedules", tags=["schedules"])

    @r.post("", status_code=201)
    def add_schedule(body: ScheduleIn):
        _check_schedule(settings, body.cron, body.timezone, body.sweep)
        with _db(app).write() as conn:
            sid = schedules.create(conn, body.name, body.cron, body.timezone, body.sweep,
                                   body.enabled)
            return _schedule_out(conn, schedules.get(conn, sid))

    @r.get("")
    def list_schedules():
        with _db(app).read() as conn:
            return [_schedule_out(conn, row) for row in schedules.list_all(conn)]

    @r.get("/{schedule_id}")
    def show_schedule(schedule_id: str):
        with _db(app).read() as conn:
            row = schedules.get(conn, schedule_id)
            if row is None:
                raise HTTPException(404, f"no schedule {schedule_id}")
            return _schedule_out(conn, row)

    @r.patch("/{schedule_id}")
    def edit_schedule(schedule_id: str, body: SchedulePatch):
        with _db(app).read() as conn:
            row = schedules.get(conn, schedule_id)
        if row is None:
            raise HTTPException(404, f"no schedule {schedule_id}")
        _check_schedule(settings, body.cron or row["cron"], body.timezone or row["timezone"],
                        body.sweep)
        with _db(app).write() as conn:
            row = schedules.update(conn, schedule_id, body.model_dump())
            return _schedule_out(conn, row)

    @r.delete("/{schedule_id}", status_code=204)
    def remove_schedule(schedule_id: str):
        with _db(app).write() as conn:
            if not schedules.delete(conn, schedule_id):
                raise HTTPException(404, f"no schedule {schedule_id}")
        return Response(status_code=204)

    return r
