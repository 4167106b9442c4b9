"""The FastAPI service: jobs, sweeps and their results (design.md "The service").

`create_app(settings)` builds the app and does no work at import: middleware, health,
metrics, the routers of `service/routes/` (thin handlers over engine.spec, service.sweeps,
service.queue and engine.results) and the HTML pages of `service/web.py`.
"""

import threading
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, RedirectResponse, Response

from . import metrics, queue, schedules, security
from .db import Database
from .reads import version as _version
from .routes import jobs, results, sweeps
from .routes import schedules as schedule_routes
from .routes.sweeps import create_sweep_in
from .settings import Settings

class Sweeper(threading.Thread):
    """Requeues jobs whose lease expired (and fails those past the attempt limit);
    settles jobs attached to a finished twin (queue.settle_attached)."""

    def __init__(self, db, every):
        super().__init__(name="wetdem-sweeper", daemon=True)
        self.db, self.every = db, every
        self.stop = threading.Event()

    def run(self):
        while not self.stop.wait(self.every):
            try:
                with self.db.write() as conn:
                    queue.requeue_expired(conn, actor="service")
                    queue.settle_attached(conn, actor="service")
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

    app.include_router(jobs.router(app, settings))
    app.include_router(schedule_routes.router(app, settings))
    app.include_router(sweeps.router(app, settings))
    app.include_router(results.router(app, settings))
    from . import web  # the HTML pages (/, /sweeps/…, /jobs/…, /login) and /static

    web.install(app, settings)
    return app
