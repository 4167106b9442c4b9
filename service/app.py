"""The FastAPI service: jobs, sweeps and their results (docs/service.md).

`create_app(settings)` builds the app and does no work at import: middleware (body
limits, Host/token/Origin guard, JSON checks: service/http/middleware.py), error handlers
(service/http/errors.py), health, metrics, offline /docs, the routers of `service/routes/`
(thin handlers over engine.io.spec, service.sweeps.expansion, service.queue and
engine.io.results) and the HTML pages of `service/web/`.
"""

import os
import shutil
import threading
import time
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.responses import JSONResponse, Response

from . import queue
from .http import errors, idempotency
from .routes import metrics
from .sweeps import schedules
from .db import Database
from .http.middleware import BodyLimit, Forwarded, Guard, JsonGuard, Replica
from .reads import version as _version
from .routes.renders import Renders
from .routes import (docs, exports, jobs, results, stages, sweep_extend, sweep_results,
                     sweeps, verify, worker)
from .routes import schedules as schedule_routes
from .routes.sweeps import create_sweep_in
from .settings import Settings
from .http.uploads import remove_stale_temps

LOGIN_BODY_BYTES = 16 * 1024
DISK_FULL_MEMORY_S = 15.0   # /healthz reports a write failed on a full disk this long


def health(settings, disk_full_at=None, now=None):
    """{"status": "ok" | "degraded", "free_bytes", "reason"?}: degraded while the data
    directory has less than min_free_bytes free, or a write failed on a full disk in the
    last 15 s (the database may be on another host)."""
    now = time.time() if now is None else now
    try:
        free = shutil.disk_usage(settings.data_dir).free
    except OSError as exc:
        return {"status": "degraded", "free_bytes": None,
                "reason": f"the data directory cannot be read: {exc.strerror}"}
    out = {"status": "ok", "free_bytes": free}
    reasons = []
    if free < settings.min_free_bytes:
        reasons.append(f"the data directory has {free} bytes free, less than "
                       f"WETDEM_MIN_FREE_BYTES = {settings.min_free_bytes}")
    if disk_full_at is not None and now - disk_full_at < DISK_FULL_MEMORY_S:
        reasons.append(f"a write failed on a full disk {now - disk_full_at:.0f} s ago")
    if reasons:
        out.update(status="degraded", reason="; ".join(reasons))
    return out


class Sweeper(threading.Thread):
    """Requeues jobs whose lease expired; fails those past the attempt limit or the
    wall-time limit (job_wall_seconds: workers reach the queue only over HTTP, so the
    service applies it); purges expired idempotency keys; settles jobs attached to a
    finished twin (queue.settle_attached). For the first `grace` seconds it expires
    nothing, so that workers that outlived a restart of the service can heartbeat first;
    nor for `grace` seconds after it regained the database (a tick that failed or waited
    `outage_s` or more for it): the workers' heartbeats were kept out as long."""

    def __init__(self, db, every, idempotency_seconds=24 * 3600.0, wall_seconds=None,
                 grace=0.0, beat_slack=None, outage_s=None):
        super().__init__(name="wetdem-sweeper", daemon=True)
        self.db, self.every, self.wall_seconds = db, every, wall_seconds
        self.idempotency_seconds = idempotency_seconds
        self.grace = grace
        self.grace_until = time.monotonic() + grace
        self.beat_slack = beat_slack
        self.outage_s = (max(3 * every, beat_slack or 0.0, grace / 4) if outage_s is None
                         else outage_s)
        self.last_ok = time.monotonic()
        self.stop = threading.Event()

    def in_contact(self):
        """False while the database may be out of reach (and until the tick after it
        came back): expired leases are then taken over by nobody, claims included."""
        now = time.monotonic()
        return now >= self.grace_until and now - self.last_ok < self.outage_s

    def run(self):
        while not self.stop.wait(self.every):
            try:
                with self.db.write() as conn:
                    now = time.monotonic()
                    if now - self.last_ok >= self.outage_s + self.every:
                        self.grace_until = max(self.grace_until, now + self.grace)
                    self.last_ok = now
                    if now < self.grace_until:
                        continue
                    queue.requeue_expired(conn, actor="service",
                                          wall_seconds=self.wall_seconds,
                                          beat_slack=self.beat_slack)
                    idempotency.purge(conn, time.time() - self.idempotency_seconds)
                    queue.settle_attached(conn, actor="service")
                    queue.end_lapsed_waits(conn, actor="service")
                self.last_ok = time.monotonic()
            except Exception:  # the database may be briefly unavailable; try again
                pass


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app):
        umask = settings.ensure_dirs()      # 077 while the service runs
        # the temporary files of uploads a stopped service did not finish
        remove_stale_temps([settings.results_dir, settings.checkpoints_dir,
                            settings.stages_dir, settings.data_dir / "objects" / "results",
                            settings.data_dir / "objects" / "checkpoints"])
        db = Database(settings.sqlalchemy_url)
        db.upgrade()
        app.state.db = db
        app.state.renders = Renders(db, settings.max_renders, settings.render_lock_seconds)
        app.state.grace_until = time.monotonic() + settings.lease_seconds
        sweeper = app.state.sweeper = Sweeper(
            db, settings.sweeper_seconds, settings.idempotency_seconds,
            settings.job_wall_seconds, grace=settings.lease_seconds,
            beat_slack=2 * settings.heartbeat_seconds)
        sweeper.start()
        scheduler = schedules.Scheduler(db, settings, create_sweep_in,
                                        every=settings.scheduler_seconds)
        scheduler.start()
        yield
        await app.state.claim_wakeups.close()
        sweeper.stop.set()
        scheduler.stop.set()
        app.state.renders.stop()
        db.dispose()
        os.umask(umask)

    app = FastAPI(title="wetdem", version=_version(), lifespan=lifespan,
                  docs_url=None, redoc_url=None,
                  description="2D DEM of wetting-induced collapse in an oedometer: "
                              "experiments, sweeps and their results.")
    app.state.settings = settings
    errors.install(app)
    # added innermost first: Replica sees the request first, JsonGuard last
    app.add_middleware(JsonGuard, max_depth=settings.max_json_depth,
                       max_bytes=settings.max_body_bytes)
    app.add_middleware(Guard, settings=settings)
    app.add_middleware(BodyLimit, default=settings.max_body_bytes,
                       limits=[("/v1/worker/", settings.max_upload_bytes),
                               ("/login", LOGIN_BODY_BYTES)])
    app.add_middleware(Forwarded, trusted=settings.forwarded_allow_ips)
    app.state.replica = settings.replica
    app.add_middleware(Replica, replica=app.state.replica)

    @app.get("/healthz", tags=["health"])
    def healthz():
        try:
            with app.state.db.read() as conn:
                conn.exec_driver_sql("SELECT 1")
        except Exception as exc:   # the one state in which the service cannot serve
            return JSONResponse(status_code=503, content={
                "status": "down", "version": _version(),
                "reason": f"the database does not answer ({type(exc).__name__})"})
        return {**health(settings, app.state.disk_full_at), "version": _version()}

    @app.get("/metrics", tags=["health"], include_in_schema=True)
    def prometheus_metrics():
        body, content_type = metrics.render(app.state.db, settings.data_dir,
                                            workers=app.state.workers,
                                            replica=app.state.replica)
        return Response(body, media_type=content_type)

    app.include_router(docs.router(app))
    app.include_router(jobs.router(app, settings))
    app.include_router(schedule_routes.router(app, settings))
    app.include_router(sweeps.router(app, settings))
    app.include_router(sweep_extend.router(app, settings))
    app.include_router(results.router(app, settings))
    app.include_router(exports.router(app, settings))
    app.include_router(sweep_results.router(app, settings))
    app.include_router(worker.router(app, settings))
    app.include_router(stages.router(app, settings))   # the stage cache, with provenance
    app.include_router(verify.router(app, settings))   # verification of stored stages
    app.include_router(verify.views(app, settings))
    from . import web
    from .http import login  # the HTML pages (/, /sweeps/…, /jobs/…) and /static

    web.install(app, settings)
    app.include_router(login.router(app, settings))   # /login, /logout
    from .contract import openapi

    openapi.install(app)   # the statuses and media types FastAPI cannot infer
    return app
