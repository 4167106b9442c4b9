"""The index page (/): the sweeps and the recent jobs, with row templates that
static/app.js fills in as new ones appear."""

from urllib.parse import quote

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from .. import reads
from .layout import badge, bar, counts_text, esc, page, when


def router(app, settings) -> APIRouter:
    """The index page: /."""
    r = APIRouter(include_in_schema=False)
    signed = bool(settings.api_token)   # every page but the login form needs the token

    def db():
        return app.state.db

    # ---------------------------------------------------------------- /

    @r.get("/", response_class=HTMLResponse)
    def index():
        with db().read() as conn:
            sweeps = reads.sweeps_out(conn, 200)
            jobs = reads.jobs(conn, limit=50)
        names = {s["id"]: s["name"] for s in sweeps}
        blank_sweep = {"id": "", "name": "", "state": "queued", "progress": 0.0,
                       "counts": {}, "n_jobs": 0, "created_at": None}
        blank_job = {"id": "", "state": "queued", "progress": 0.0, "phase": None,
                     "message": None, "sweep_id": None, "created_at": None}
        body = f"""
<h1>Sweeps</h1>
<div class="scroll">
<table id="sweeps" class="list">
<thead><tr><th>Name</th><th>ID</th><th>State</th><th class="w-progress">Progress</th>
<th>Jobs</th><th>Created</th></tr></thead>
<tbody>{''.join(_sweep_row(s) for s in sweeps)}<tr class="empty" data-empty
{' hidden' if sweeps else ''}><td colspan="6">No sweeps yet. Submit one with
<code>wetdem submit examples/paper_sweep.toml</code>.</td></tr></tbody>
</table>
</div>
<template id="tpl-sweeps">{_sweep_row(blank_sweep)}</template>

<h1>Recent jobs</h1>
<div class="scroll">
<table id="jobs" class="list">
<thead><tr><th>ID</th><th>State</th><th class="w-progress">Progress</th><th>Phase</th>
<th>Sweep</th><th>Created</th></tr></thead>
<tbody>{''.join(_job_row(j, names) for j in jobs)}<tr class="empty" data-empty
{' hidden' if jobs else ''}><td colspan="6">No jobs yet.</td></tr></tbody>
</table>
</div>
<template id="tpl-jobs">{_job_row(blank_job, {})}</template>
"""
        return page("Sweeps and jobs", body, kind="index", signed_in=signed)

    return r


# ------------------------------------------------------------------ index rows


def _sweep_row(s):
    sid = esc(s["id"])
    return (f'<tr data-id="{sid}">'
            f'<td><a data-f="name" href="/sweeps/{esc(quote(s["id"]))}">{esc(s["name"])}</a></td>'
            f'<td><code data-f="id">{sid}</code></td>'
            f'<td>{badge(s["state"])}</td>'
            f'<td>{bar(s["progress"], s["state"])}</td>'
            f'<td data-f="counts">{esc(counts_text(s["counts"], s["n_jobs"]))}</td>'
            f'<td data-f="created">{when(s["created_at"])}</td></tr>')


def _job_row(j, sweep_names):
    sweep = j["sweep_id"]
    sweep_cell = (f'<a data-f="sweep" href="/sweeps/{esc(quote(sweep))}">'
                  f'{esc(sweep_names.get(sweep, sweep))}</a>' if sweep else
                  '<a data-f="sweep" hidden></a>')
    return (f'<tr data-id="{esc(j["id"])}">'
            f'<td><a data-f="link" href="/jobs/{esc(quote(j["id"]))}"><code>{esc(j["id"])}'
            f'</code></a></td>'
            f'<td>{badge(j["state"])}</td>'
            f'<td>{bar(j["progress"], j["state"])}</td>'
            f'<td><span data-f="phase" title="{esc(j["message"])}">{esc(j["phase"] or "")}'
            f'</span></td>'
            f'<td>{sweep_cell}</td>'
            f'<td data-f="created">{when(j["created_at"])}</td></tr>')
