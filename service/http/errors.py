"""Exception handlers: one 422 shape that never echoes the input, 507 on a full disk, and
a 405 whose `Allow` lists every method the path takes.

A 422 is `detail: [{loc, msg, type}]` — FastAPI's shape without `input` and `ctx`, so a
NaN or a megabyte string in the request cannot break or bloat the answer. A write that
fails because the disk (or the database's disk) is full answers 507 and the time is kept
for /healthz; any other database or OS error stays a 500.
"""

import errno
import time

from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
PG_DISK_FULL = "53100"


def _loc_part(p):
    return p if isinstance(p, int) else str(p)[:200]


def validation_detail(errors):
    out = []
    for e in errors[:50]:
        out.append({"loc": [_loc_part(p) for p in e.get("loc", ())],
                    "msg": str(e.get("msg", "invalid"))[:500],
                    "type": str(e.get("type", "value_error"))})
    return out


def is_disk_full(exc) -> bool:
    """ENOSPC/EDQUOT, SQLite's "database or disk is full", PostgreSQL's disk_full."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
            return True
        if isinstance(exc, DBAPIError):
            orig = exc.orig
            if "database or disk is full" in str(orig).lower():
                return True
            if getattr(orig, "sqlstate", None) == PG_DISK_FULL:
                return True
        exc = exc.__cause__ or exc.__context__
    return False


METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")


def allowed_methods(app, scope):
    """Every method some route takes on this path (Starlette's own 405 names only the
    first matching route's: `POST` on /v1/jobs, which takes GET too)."""
    return [m for m in METHODS
            if any(route.matches({**scope, "method": m})[0] == Match.FULL
                   for route in app.router.routes)]


def install(app):
    app.state.disk_full_at = None

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request, exc):
        if exc.status_code == 405:
            allowed = allowed_methods(app, request.scope)
            if allowed:
                exc.headers = {**(exc.headers or {}), "Allow": ", ".join(allowed)}
        return await http_exception_handler(request, exc)

    @app.exception_handler(RequestValidationError)
    async def unprocessable(request, exc):
        return JSONResponse(status_code=422,
                            content={"detail": validation_detail(exc.errors())})

    async def disk_full(request, exc):
        if not is_disk_full(exc):
            raise exc
        app.state.disk_full_at = time.time()
        return JSONResponse(status_code=507, content={
            "detail": "the service's disk is full (its data directory or database): "
                      "nothing was stored; free some space and send the request again"})

    app.add_exception_handler(OSError, disk_full)
    app.add_exception_handler(DBAPIError, disk_full)
