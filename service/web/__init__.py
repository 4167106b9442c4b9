"""The HTML pages of the service: the sweeps and recent jobs, a sweep with its summary
table and figures, a job with its results and figures (the login form and logout are in
service/http/login.py, which uses this package's page shell).

Server-rendered with f-strings; every value that comes from the database or from a request
goes through `esc` (html.escape). `service/static/app.js` polls the JSON API (the routes
of service.app) every 2 s to keep states and progress bars live, and reloads a page once
when a job or sweep it shows has finished, so that its results and figures appear.

`install(app, settings)` adds the pages and mounts `/static`.

By role: layout.py (formatting and the page shell, shared), index_page.py (/: the
sweeps and recent jobs), sweep_page.py (/sweeps/{id}), job_page.py (/jobs/{id}).
"""

from fastapi import APIRouter
from fastapi.staticfiles import StaticFiles

from . import index_page, job_page, sweep_page
from .layout import (STATES, STATIC_DIR, TERMINAL, badge, bar, counts_text, duration, esc,
                     fmt, not_found, page, params_text, when)

__all__ = ["STATES", "STATIC_DIR", "TERMINAL", "badge", "bar", "counts_text", "duration",
           "esc", "fmt", "install", "not_found", "page", "params_text", "router", "when"]


def install(app, settings):
    """Mount the static files and add the pages to `app`."""
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.include_router(router(app, settings))


def router(app, settings) -> APIRouter:
    """Every page, in this order: /, /sweeps/{sweep_id}, /jobs/{job_id}."""
    r = APIRouter(include_in_schema=False)
    for pages in (index_page, sweep_page, job_page):
        r.include_router(pages.router(app, settings))
    return r
