"""The HTML pages of the service: the sweeps and recent jobs, a sweep with its summary
table and figures, a job with its results and figures (the login form and logout are in
service/login.py, which uses this module's page shell).

Server-rendered with f-strings; every value that comes from the database or from a request
goes through `esc` (html.escape). `service/static/app.js` polls the JSON API (the routes
of service.app) every 2 s to keep states and progress bars live, and reloads a page once
when a job or sweep it shows has finished, so that its results and figures appear.

`install(app, settings)` adds the pages and mounts `/static`.
"""

import datetime as dt
import html
import json
import math
import re
import time
from pathlib import Path
from urllib.parse import quote

from fastapi import APIRouter, HTTPException
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from . import queue, reads, table, tidy
from .movies_page import movies_section
from .schemas import job_out

STATIC_DIR = Path(__file__).resolve().parent / "static"
TERMINAL = ("succeeded", "failed", "cancelled")
STATES = ("succeeded", "running", "queued", "failed", "cancelled")  # display order
EAGER_FIGURES = 12      # a sweep page loads this many figures at once, the rest lazily
MAX_SWEEP_FIGURES = 500


def install(app, settings):
    """Mount the static files and add the pages to `app`."""
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.include_router(router(app, settings))


# ------------------------------------------------------------------ formatting


def esc(v) -> str:
    return html.escape("" if v is None else str(v), quote=True)


def fmt(v, digits=4) -> str:
    """A value for a table cell (escaped): floats to `digits` significant digits, ints
    as they are, None/NaN as a dash, lists joined."""
    if v is None:
        return '<span class="na">—</span>'
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        s = f"{v:,}".replace(",", "\u202f") if abs(v) >= 10_000 else str(v)
        return s.replace("-", "−")
    if isinstance(v, float):
        if not math.isfinite(v):
            return '<span class="na">—</span>'
        s = f"{v:.{digits}g}"
        if "e" in s:
            mant, exp = s.split("e")
            s = f"{mant}×10<sup>{int(exp)}</sup>"
        return s.replace("-", "−")
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x, digits) for x in v)
    if isinstance(v, dict):
        return esc(json.dumps(v, sort_keys=True))
    return esc(v)


def when(t) -> str:
    """An epoch time or ISO string as `YYYY-MM-DD HH:MM:SS UTC` in a <time> element."""
    if t is None:
        return '<span class="na">—</span>'
    if isinstance(t, (int, float)):
        d = dt.datetime.fromtimestamp(t, dt.timezone.utc)
    else:
        d = dt.datetime.fromisoformat(str(t))
    return (f'<time datetime="{esc(d.isoformat())}">'
            f'{esc(d.strftime("%Y-%m-%d %H:%M:%S"))} UTC</time>')


def duration(s) -> str:
    if s is None:
        return ""
    s = int(round(s))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def badge(state) -> str:
    return f'<span class="badge s-{esc(state)}" data-f="state">{esc(state)}</span>'


def bar(progress, state) -> str:
    pct = max(0.0, min(1.0, float(progress or 0.0))) * 100
    return (f'<div class="progress" data-f="progress"><div class="bar s-{esc(state)}" '
            f'role="progressbar" aria-valuemin="0" aria-valuemax="100" '
            f'aria-valuenow="{pct:.0f}"><span style="width:{pct:.1f}%"></span></div>'
            f'<span class="pct" data-f="pct">{pct:.0f}%</span></div>')


def counts_text(counts, n_jobs) -> str:
    parts = [f"{counts[s]} {s}" for s in STATES if counts.get(s)]
    return f"{n_jobs} job{'s' if n_jobs != 1 else ''}" + "".join(" · " + p for p in parts)


def params_text(params) -> str:
    if not params:
        return '<span class="na">—</span>'
    return ", ".join(f"<code>{esc(k)}</code> = {fmt(v)}" for k, v in params.items())


def _mpa(tag) -> str:
    """'0.100MPa' or '0.1MPa' → '0.1 MPa'."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)MPa", tag)
    return f"{float(m.group(1)):g} MPa" if m else tag


# ------------------------------------------------------------------ the page shell


def _version():
    return reads.version()


def page(title, body, *, kind="", data=None, status=200, inline_css=False, crumbs=(),
         signed_in=False):
    """A whole HTML page. `inline_css` for the login form: /static needs the token;
    `signed_in` (a token is set) adds the sign-out button (POST /logout)."""
    v = esc(_version())
    if inline_css:
        head = f"<style>{(STATIC_DIR / 'app.css').read_text()}</style>"
        script = ""
    else:
        head = f'<link rel="stylesheet" href="/static/app.css?v={v}">'
        script = f'<script src="/static/app.js?v={v}" defer></script>'
    attrs = f' data-page="{esc(kind)}"' + "".join(
        f' data-{k}="{esc(val)}"' for k, val in (data or {}).items())
    nav = "".join(f' <span class="sep">/</span> {c}' for c in crumbs)
    logout = ('<form class="logout" method="post" action="/logout">'
              '<button type="submit">Sign out</button></form>' if signed_in else "")
    return HTMLResponse(status_code=status, content=f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{esc(title)} · wetdem</title>
<link rel="icon" href="data:,">
{head}
</head>
<body{attrs}>
<header class="top"><nav><a class="brand" href="/">wetdem</a>{nav}</nav>
<span id="live" class="live" aria-live="polite"></span>{logout}</header>
<main>
{body}
</main>
<footer>wetdem {v} · <a href="/docs">API documentation</a></footer>
{script}
</body>
</html>
""")


def not_found(what, ident, signed_in=False):
    body = (f'<h1>No {esc(what)} {esc(ident)}</h1>'
            f'<p>There is no {esc(what)} with the id <code>{esc(ident)}</code>; it may have '
            f'been deleted. <a href="/">Back to the sweeps and jobs</a>.</p>')
    return page(f"No {what} {ident}", body, kind="missing", status=404,
                signed_in=signed_in)


# ------------------------------------------------------------------ table columns

# result columns of the sweep summary (key → header), in this order
RESULT_COLUMNS = {
    "delta_e": "Δe",
    "e_before": "e before",
    "e_after": "e after",
    "k0_before": "K<sub>0</sub> before",
    "k0_after": "K<sub>0</sub> after",
    "k0_eq10_after": "K<sub>0</sub> eq. 10 after",
    "sigma_h_before_mpa": "σ<sub>h</sub> before [MPa]",
    "sigma_h_after_mpa": "σ<sub>h</sub> after [MPa]",
    "n_particles_before": "particles before",
    "n_particles_after": "particles after",
    "n_breakage_events": "breakage events",
    "vertical_strain": "vertical strain",
    "fractal_B": "fractal B",
    "a_kn": "a [kN]",
    "b_kn": "b [kN]",
    "c_kn": "c [kN]",
}
STAT_LABELS = {"mean": "mean", "std": "std", "n": "n", "ci95_low": "95 % CI low",
               "ci95_high": "95 % CI high"}


def _result_header(key):
    return RESULT_COLUMNS.get(key, esc(key))


def _split_result_columns(rows):
    """{tag: [key, …]} from columns named key@tag (or key@tag:stat), tags in order of
    appearance, keys in RESULT_COLUMNS order, unknown keys after."""
    groups = {}
    for r in rows:
        for c in r:
            if "@" not in c:
                continue
            key, tag = c.split("@", 1)
            tag = tag.split(":", 1)[0]
            keys = groups.setdefault(tag, [])
            if key not in keys:
                keys.append(key)
    order = list(RESULT_COLUMNS)
    for tag, keys in groups.items():
        keys.sort(key=lambda k: (order.index(k) if k in order else len(order), k))
    return groups


# ------------------------------------------------------------------ the routes


def router(app, settings) -> APIRouter:
    r = APIRouter(include_in_schema=False)
    signed = bool(settings.api_token)   # every page but the login form needs the token

    def db():
        return app.state.db

    # ---------------------------------------------------------------- /

    @r.get("/", response_class=HTMLResponse)
    def index():
        with db().read() as conn:
            sweeps = [reads.sweep_out(conn, s) for s in queue.list_sweeps(conn, 200)]
            jobs = queue.list_jobs(conn, limit=50)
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

    # ---------------------------------------------------------------- /sweeps/{id}

    @r.get("/sweeps/{sweep_id}", response_class=HTMLResponse)
    def sweep_page(sweep_id: str, aggregate: str | None = None):
        with db().read() as conn:
            try:
                s = reads.get_sweep_or_404(conn, sweep_id)
            except HTTPException:
                return not_found("sweep", sweep_id, signed)
            sw = reads.sweep_out(conn, s)
            jobs = queue.list_jobs(conn, sweep=sweep_id, limit=10**9)
            _lean, tidy_rows = tidy.read(conn, sweep_id, sw["varied"])
        varied = sw["varied"]
        rows = table.sweep_rows(jobs, varied)
        notice = ""
        if aggregate and aggregate not in varied:
            notice = (f'<p class="error">Cannot aggregate over <code>{esc(aggregate)}</code>: '
                      f'it is not varied in this sweep.</p>')
            aggregate = None
        if aggregate:
            rows = table.aggregate(rows, aggregate, varied)
        done = sum(sw["counts"].get(k, 0) for k in TERMINAL)
        csv = f"/v1/sweeps/{quote(sweep_id)}/summary?format=csv"
        if aggregate:
            csv += f"&aggregate={quote(aggregate)}"
        views = ['<a href="?">per job</a>' if aggregate else '<strong>per job</strong>']
        for p in varied:
            label = f"mean over <code>{esc(p)}</code>"
            views.append(f"<strong>{label}</strong>" if p == aggregate else
                         f'<a href="?aggregate={esc(quote(p))}">{label}</a>')
        table_html = (_aggregate_table(rows, varied, aggregate) if aggregate
                      else _summary_table(rows, varied, job_flags(jobs)))
        body = f"""
<div class="title"><h1>{esc(sw['name'])}</h1>{badge(sw['state'])}</div>
<section class="panel" id="status">
{bar(sw['progress'], sw['state'])}
<p class="counts" data-f="counts">{esc(counts_text(sw['counts'], sw['n_jobs']))}</p>
<dl class="facts">
<dt>ID</dt><dd><code>{esc(sw['id'])}</code></dd>
<dt>Created</dt><dd>{when(sw['created_at'])}</dd>
<dt>Varied</dt><dd>{', '.join(f'<code>{esc(p)}</code>' for p in varied) or 'nothing'}</dd>
</dl>
</section>

<h2>Trends</h2>
{_trend_figures(sweep_id, tidy_rows, varied)}

<h2>Summary</h2>
{notice}
<p class="links">View: {' · '.join(views)} · <a href="{esc(csv)}" download>CSV</a> ·
<a href="/v1/sweeps/{esc(quote(sweep_id))}/summary">JSON</a></p>
{table_html}

<h2>Compression curves</h2>
{_sweep_figures(jobs, varied)}
"""
        return page(sw["name"], body, kind="sweep",
                    data={"id": sweep_id, "state": sw["state"], "done": done},
                    crumbs=[f"sweep {esc(sw['id'])}"], signed_in=signed)

    # ---------------------------------------------------------------- /jobs/{id}

    @r.get("/jobs/{job_id}", response_class=HTMLResponse)
    def job_page(job_id: str):
        with db().read() as conn:
            job = queue.get_job(conn, job_id)
            if job is None:
                return not_found("job", job_id, signed)
            spec = queue.spec_of(conn, job["spec_hash"])
            events = queue.job_events(conn, job_id)
            sweep_name = None
            if job["sweep_id"]:
                try:
                    sweep_name = reads.get_sweep_or_404(conn, job["sweep_id"]).name
                except HTTPException:
                    pass
        out = job_out(job, time.time())
        summary = json.loads(job["summary_json"]) if job["summary_json"] else None
        succeeded = job["state"] == "succeeded" and job["result_path"]
        q = quote(job_id)
        crumbs = []
        if job["sweep_id"]:
            crumbs.append(f'<a href="/sweeps/{esc(quote(job["sweep_id"]))}">'
                          f'{esc(sweep_name or job["sweep_id"])}</a>')
        crumbs.append(f"job {esc(job_id)}")

        links = [f'<a href="/v1/jobs/{esc(q)}">job (JSON)</a>']
        if succeeded:
            links[:0] = [f'<a href="/v1/jobs/{esc(q)}/hdf5" download>HDF5 results file</a>',
                         f'<a href="/v1/jobs/{esc(q)}/results">results (JSON)</a>']
        figures, results_note = "", ""
        if succeeded:
            path = reads.result_file(settings, job["result_path"])
            if Path(path).exists():
                try:
                    res = reads.load_results(path, job["result_checksum"])
                    figures = _job_figures(job_id, res)
                    figures += movies_section(job_id, path, _version())
                except Exception as exc:  # a damaged file: say so, keep the page
                    results_note = (f'<p class="error">The results file cannot be read: '
                                    f'{esc(exc)}</p>')
            else:
                results_note = '<p class="error">The results file of this job is gone.</p>'

        error = (f'<pre class="error" data-f="error">{esc(job["error"])}</pre>'
                 if job["error"] else '<pre class="error" data-f="error" hidden></pre>')
        sweep_dd = (f'<a href="/sweeps/{esc(quote(job["sweep_id"]))}">'
                    f'{esc(sweep_name or job["sweep_id"])}</a>' if job["sweep_id"]
                    else '<span class="na">—</span>')
        reused = (f'<dt>Reused from</dt><dd><a href="/jobs/{esc(quote(job["reused_from"]))}">'
                  f'{esc(job["reused_from"])}</a></dd>' if job["reused_from"] else "")
        eta = duration(out["eta_seconds"])
        message = job["message"] if job["message"] != job["phase"] else ""
        body = f"""
<div class="title"><h1>Job {esc(job_id)}</h1>{badge(job['state'])}</div>
<section class="panel" id="status">
{bar(job['progress'], job['state'])}
<p class="phase"><span data-f="phase">{esc(job['phase'] or '')}</span>
<span class="message" data-f="message">{esc(message)}</span>
<span class="eta" data-f="eta">{esc('about ' + eta + ' left' if eta else '')}</span></p>
{error}
<dl class="facts">
<dt>Sweep</dt><dd>{sweep_dd}</dd>
<dt>Parameters</dt><dd>{params_text(job['params'])}</dd>
<dt>Attempts</dt><dd data-f="attempts">{esc(job['attempts'])} of {esc(job['max_attempts'])}</dd>
<dt>Created</dt><dd>{when(job['created_at'])}</dd>
<dt>Started</dt><dd data-f="started">{when(job['started_at'])}</dd>
<dt>Finished</dt><dd data-f="finished">{when(job['finished_at'])}</dd>
{reused}
<dt>Spec hash</dt><dd><code class="hash">{esc(job['spec_hash'])}</code></dd>
<dt>Engine</dt><dd>{esc(job['engine_version'])}</dd>
</dl>
<p class="links">{' · '.join(links)}</p>
</section>
{results_note}
{_job_results(summary) if summary else ''}
{figures}
{_job_details(spec, events)}
"""
        return page(f"Job {job_id}", body, kind="job",
                    data={"id": job_id, "state": job["state"]}, crumbs=crumbs,
                    signed_in=signed)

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


# ------------------------------------------------------------------ sweep page parts


def job_flags(jobs):
    """{job_id: [flag text, …]} of the jobs that did not converge or have warnings."""
    out = {}
    for j in jobs:
        if not j.get("summary_json"):
            continue
        s = json.loads(j["summary_json"])
        flags = [f"not converged at {w['sigma_v_mpa']:g} MPa" for w in s.get("wetting", [])
                 if w.get("converged") is False]
        n = len(s.get("warnings") or [])
        if n:
            flags.append(f"{n} warning{'s' if n != 1 else ''}")
        if flags:
            out[j["id"]] = flags
    return out


def _flag_cell(flags):
    return ('<td class="flags">' + " ".join(f'<span class="warn">{esc(f)}</span>'
                                            for f in flags) + "</td>")


def _summary_table(rows, varied, flags=None):
    if not rows:
        return '<p class="na">This sweep has no jobs.</p>'
    flags = flags or {}
    groups = _split_result_columns(rows)
    has_error = any(r.get("error") for r in rows)
    span = ' rowspan="2"' if groups else ""
    head1 = [f'<th{span} class="stick">Job</th>', f'<th{span}>State</th>']
    head1 += [f'<th{span} class="param"><code>{esc(p)}</code></th>' for p in varied]
    head1 += [f'<th colspan="{len(keys)}" class="group">σ<sub>v</sub> = {esc(_mpa(tag))}</th>'
              for tag, keys in groups.items()]
    head1.append(f'<th{span} title="did not reach equilibrium, or has warnings">Flags</th>')
    if has_error:
        head1.append(f'<th{span}>Error</th>')
    head2 = [f'<th class="num{" first" if i == 0 else ""}">{_result_header(k)}</th>'
             for keys in groups.values() for i, k in enumerate(keys)]
    body = []
    for r in rows:
        jid = r["job_id"]
        cells = [f'<td class="stick"><a href="/jobs/{esc(quote(jid))}"><code>{esc(jid)}</code>'
                 f'</a></td>',
                 f'<td class="state">{badge(r["state"])}'
                 f'<span class="pct" data-f="pct"></span></td>']
        cells += [f'<td class="param">{fmt(r.get(p))}</td>' for p in varied]
        for tag, keys in groups.items():
            cells += [f'<td class="num{" first" if i == 0 else ""}">'
                      f'{fmt(r.get(f"{k}@{tag}"))}</td>' for i, k in enumerate(keys)]
        cells.append(_flag_cell(flags.get(jid, [])))
        if has_error:
            cells.append(f'<td class="error-cell">{esc(r.get("error") or "")}</td>')
        body.append(f'<tr data-job="{esc(jid)}"'
                    f'{" class=flagged" if jid in flags else ""}>{"".join(cells)}</tr>')
    head = f'<tr>{"".join(head1)}</tr>' + (f'<tr>{"".join(head2)}</tr>' if groups else "")
    return (f'<div class="scroll"><table id="summary" class="data">'
            f'<thead>{head}</thead><tbody>{"".join(body)}</tbody></table></div>')


def _aggregate_table(rows, varied, over):
    keep = [p for p in varied if p != over]
    groups = _split_result_columns(rows)
    head1 = [f'<th rowspan="2" class="param"><code>{esc(p)}</code></th>' for p in keep]
    head1 += ['<th rowspan="2">Jobs</th>',
              f'<th rowspan="2" class="param"><code>{esc(over)}</code></th>']
    head1 += [f'<th colspan="{len(keys)}" class="group">σ<sub>v</sub> = {esc(_mpa(tag))}'
              f' <span class="unit">(mean ± 95 % CI half-width)</span></th>'
              for tag, keys in groups.items()]
    head2 = [f'<th class="num{" first" if i == 0 else ""}">{_result_header(k)}</th>'
             for keys in groups.values() for i, k in enumerate(keys)]
    body = []
    for r in rows:
        cells = [f'<td class="param">{fmt(r.get(p))}</td>' for p in keep]
        cells += [f'<td class="num">{fmt(r.get("n_jobs"))}</td>',
                  f'<td class="param">{fmt(r.get(over))}</td>']
        for tag, keys in groups.items():
            for i, k in enumerate(keys):
                c = f"{k}@{tag}"
                mean, high = r.get(f"{c}:mean"), r.get(f"{c}:ci95_high")
                title = "; ".join(f"{STAT_LABELS[s]} {_plain(r.get(f'{c}:{s}'))}"
                                  for s in STAT_LABELS)
                text = fmt(mean) + (f' <span class="ci">± {fmt(high - mean, 2)}</span>'
                                    if high is not None and mean is not None else "")
                cells.append(f'<td class="num{" first" if i == 0 else ""}" '
                             f'title="{esc(title)}">{text}</td>')
        body.append(f'<tr>{"".join(cells)}</tr>')
    head = f'<tr>{"".join(head1)}</tr><tr>{"".join(head2)}</tr>'
    return (f'<div class="scroll"><table id="summary" class="data aggregate">'
            f'<thead>{head}</thead><tbody>{"".join(body)}</tbody></table></div>')


def _plain(v):
    if isinstance(v, float) and math.isfinite(v):
        return f"{v:.4g}"
    return "—" if v is None else str(v)


def _trend_figures(sweep_id, rows, varied):
    """The sweep's trend (and map) figures, from its tidy rows."""
    from engine import sweep_plots
    from engine.plots import DPI, FIGSIZES

    names = [n for n in sweep_plots.plot_names(rows, varied)
             if n.startswith(("trend_", "map_"))]
    if not names:
        return '<p class="na">The trend figures appear here as the jobs succeed.</p>'
    w, h = (round(x * DPI) for x in FIGSIZES["compression"])
    q = esc(quote(sweep_id))
    cards = []
    for n in names:
        src = f"/v1/sweeps/{q}/plots/{esc(quote(n))}"
        metric = n.split("_", 1)[1]
        what = ("mean ± 95 % CI half-width over replicates against σv"
                if n.startswith("trend_") else "heat map of the replicate mean")
        cards.append(f'<figure class="card"><a href="{src}.png"><img class="trend" '
                     f'src="{src}.png" width="{w}" height="{h}" alt="{esc(n)}"></a>'
                     f'<figcaption><code>{esc(metric)}</code>: {what} · '
                     f'<a href="{src}.svg">SVG</a> · <a href="{src}.pdf">PDF</a>'
                     f'</figcaption></figure>')
    return f'<div class="figures" id="trends">{"".join(cards)}</div>'


def _sweep_figures(jobs, varied):
    from engine.plots import DPI, FIGSIZES

    done = [j for j in jobs if j["state"] == "succeeded" and j["result_path"]]
    if not done:
        return '<p class="na">The figures appear here as the jobs succeed.</p>'
    w, h = (round(x * DPI) for x in FIGSIZES["compression"])
    cards = []
    for k, j in enumerate(done[:MAX_SWEEP_FIGURES]):
        q = esc(quote(j["id"]))
        label = ", ".join(f"{esc(p)} = {fmt(j['params'].get(p))}" for p in varied)
        lazy = ' loading="lazy"' if k >= EAGER_FIGURES else ""
        cards.append(
            f'<figure class="card"><a href="/jobs/{q}">'
            f'<img src="/v1/jobs/{q}/plots/compression.png" width="{w}" height="{h}"{lazy} '
            f'alt="compression curve of job {esc(j["id"])}"></a>'
            f'<figcaption><a href="/jobs/{q}"><code>{esc(j["id"])}</code></a>'
            f'{" · " + label if label else ""}</figcaption></figure>')
    more = ""
    if len(done) > MAX_SWEEP_FIGURES:
        more = (f'<p class="na">The first {MAX_SWEEP_FIGURES} of {len(done)} succeeded '
                f'jobs; the others on their own pages.</p>')
    return f'<div class="figures">{"".join(cards)}</div>{more}'


# ------------------------------------------------------------------ job page parts

# the per-wetting-stress table of a job: (group, [(header, getter), …])
def _get(*path):
    def g(w):
        v = w
        for p in path:
            v = v.get(p) if isinstance(v, dict) else None
        return v
    return g


JOB_COLUMNS = [
    ("Void ratio", [("e before", _get("e_before")), ("e after", _get("e_after")),
                    ("Δe", _get("delta_e"))]),
    ("K<sub>0</sub>", [("before", _get("k0_before")), ("after", _get("k0_after")),
                       ("eq. 10 after", _get("k0_eq10_after"))]),
    ("Particles", [("before", _get("n_particles_before")),
                   ("after", _get("n_particles_after")),
                   ("breakage events", _get("n_breakage_events"))]),
    ("Fractal", [("B", _get("fractal_after", "B"))]),
    ("Force fit after wetting [kN]", [("a", _get("fabric_fit_after", "a_kn")),
                                      ("b", _get("fabric_fit_after", "b_kn")),
                                      ("c", _get("fabric_fit_after", "c_kn"))]),
]
SHOWN = {"sigma_v_mpa", "kind", "e_before", "e_after", "delta_e", "k0_before", "k0_after",
         "k0_eq10_after", "n_particles_before", "n_particles_after", "n_breakage_events",
         "fractal_after", "fabric_fit_after"}
MORE_LABELS = {
    "sigma_h_before_mpa": "σ<sub>h</sub> before [MPa]",
    "sigma_h_after_mpa": "σ<sub>h</sub> after [MPa]",
    "vertical_strain": "vertical strain",
    "solid_area_lost_fraction": "solid area lost (fraction)",
    "coordination_before": "coordination before",
    "coordination_after": "coordination after",
    "mean_fn_before_kn": "mean F<sub>n</sub> before [kN]",
    "mean_fn_after_kn": "mean F<sub>n</sub> after [kN]",
    "mean_abs_ft_before_kn": "mean |F<sub>t</sub>| before [kN]",
    "mean_abs_ft_after_kn": "mean |F<sub>t</sub>| after [kN]",
    "k0_eq10_before": "K<sub>0</sub> eq. 10 before",
    "fabric_fit_before": "force fit before wetting [kN]",
    "breakage_rounds": "breakage rounds",
    "converged": "converged",
    "steps": "steps",
}


def _job_results(summary):
    wet = summary.get("wetting") or []
    parts = ['<h2>Results</h2>']
    if wet:
        head1 = ['<th rowspan="2" class="num">σ<sub>v</sub> [MPa]</th>',
                 '<th rowspan="2">Wetting</th>']
        head1 += [f'<th colspan="{len(cols)}" class="group center">{g}</th>'
                  for g, cols in JOB_COLUMNS]
        head2 = [f'<th class="num{" first" if i == 0 else ""}">{h}</th>'
                 for _, cols in JOB_COLUMNS for i, (h, _g) in enumerate(cols)]
        rows = []
        for w in wet:
            warn = ("" if w.get("converged", True) else
                    ' <span class="warn" title="this stage reached max_steps without '
                    'equilibrium">not converged</span>')
            cells = [f'<td class="num">{fmt(w.get("sigma_v_mpa"))}</td>',
                     f'<td>{esc(w.get("kind"))}{warn}</td>']
            cells += [f'<td class="num{" first" if i == 0 else ""}">{fmt(g(w))}</td>'
                      for _, cols in JOB_COLUMNS for i, (_h, g) in enumerate(cols)]
            rows.append(f'<tr>{"".join(cells)}</tr>')
        parts.append(f'<div class="scroll"><table id="results" class="data"><thead>'
                     f'<tr>{"".join(head1)}</tr><tr>{"".join(head2)}</tr></thead>'
                     f'<tbody>{"".join(rows)}</tbody></table></div>')
        parts.append(_more_results(wet))
    else:
        parts.append('<p class="na">This experiment has no wetting stage.</p>')
    facts = []
    timing = summary.get("timing") or {}
    if timing.get("wall_seconds") is not None:
        facts.append(f"<dt>Wall time</dt><dd>{fmt(timing['wall_seconds'], 3)} s, "
                     f"{fmt(timing.get('steps'))} steps</dd>")
    qs = summary.get("quasi_static") or {}
    if qs:
        facts.append(f"<dt>Largest kinetic / elastic energy</dt>"
                     f"<dd>{fmt(qs.get('max_kinetic_to_elastic'), 3)}</dd>"
                     f"<dt>Largest inertial number</dt>"
                     f"<dd>{fmt(qs.get('max_inertial_number'), 3)}</dd>")
    if facts:
        parts.append(f'<dl class="facts">{"".join(facts)}</dl>')
    parts.append(_quasi_static(summary))
    warnings = summary.get("warnings") or []
    if warnings:
        parts.append('<div class="warnings"><h3>Warnings</h3><ul>'
                     + "".join(f"<li>{esc(w)}</li>" for w in warnings) + "</ul></div>")
    return "\n".join(parts)


def _quasi_static(summary):
    """The flags (not converged, warnings) and, beside them, the quasi-static measures
    of each stage; no threshold: breakage stages are dynamic by design."""
    flags = [f"did not converge at σv = {w['sigma_v_mpa']:g} MPa"
             for w in summary.get("wetting") or [] if w.get("converged") is False]
    n = len(summary.get("warnings") or [])
    if n:
        flags.append(f"{n} warning{'s' if n != 1 else ''} (below)")
    stages = (summary.get("quasi_static") or {}).get("stages") or {}
    flag_html = ('<p class="flags" id="flags">' + " ".join(
        f'<span class="warn">{esc(f)}</span>' for f in flags) + "</p>") if flags else ""
    if not stages:
        return flag_html
    rows = "".join(f'<tr><th scope="row">{esc(st)}</th>'
                   f'<td class="num">{fmt(q.get("max_kinetic_to_elastic"), 3)}</td>'
                   f'<td class="num">{fmt(q.get("max_inertial_number"), 3)}</td></tr>'
                   for st, q in stages.items())
    return (f'{flag_html}<table class="data kv" id="quasi-static"><thead><tr><th>Stage</th>'
            f'<th class="num">largest kinetic / elastic energy</th>'
            f'<th class="num">largest inertial number</th></tr></thead><tbody>{rows}'
            f'</tbody></table>')


def _more_results(wet):
    keys = []
    for w in wet:
        for k, v in w.items():
            if k not in SHOWN and k not in keys and not isinstance(v, list):
                keys.append(k)
    order = list(MORE_LABELS)
    keys.sort(key=lambda k: (order.index(k) if k in order else len(order), k))
    if not keys:
        return ""
    head = "".join(f'<th class="num">σ<sub>v</sub> = {fmt(w.get("sigma_v_mpa"))} MPa</th>'
                   for w in wet)
    rows = []
    for k in keys:
        cells = []
        for w in wet:
            v = w.get(k)
            if isinstance(v, dict):
                v = ", ".join(f"{esc(a.removesuffix('_kn'))} {fmt(b)}" for a, b in v.items())
                cells.append(f'<td class="num">{v}</td>')
            else:
                cells.append(f'<td class="num">{fmt(v)}</td>')
        rows.append(f'<tr><th scope="row">{MORE_LABELS.get(k, esc(k))}</th>{"".join(cells)}</tr>')
    return (f'<details class="more"><summary>More results per wetting stress</summary>'
            f'<div class="scroll"><table class="data kv"><thead><tr><th></th>{head}</tr>'
            f'</thead><tbody>{"".join(rows)}</tbody></table></div></details>')


FIGURE_SECTIONS = [("Curves", ("compression", "stress_path", "gsd", "fractal")),
                   ("Fabric and contact forces", ("fabric_", "forces_")),
                   ("Specimen", ("specimen_",)),
                   ("Force chains", ("forcechains_",))]


def _state_label(label):
    if label == "initial":
        return "initial state"
    m = re.fullmatch(r"(\d+(?:\.\d+)?MPa)_(before|after)", label)
    if m:
        return f"σv = {_mpa(m.group(1))}, {m.group(2)} wetting"
    m = re.fullmatch(r"(\d+(?:\.\d+)?MPa)", label)
    return f"σv = {_mpa(label)}" if m else label


def figure_caption(name):
    fixed = {"compression": "Compression: void ratio e against σv, with the wetting jumps",
             "stress_path": "Stress path: σh against σv",
             "gsd": "Grain size distribution",
             "fractal": "Fractal fit of the grain sizes"}
    if name in fixed:
        return fixed[name]
    kind, _, label = name.partition("_")
    what = {"fabric": "Contact-angle fabric before and after wetting",
            "forces": "Mean contact forces before and after wetting, with the fits",
            "specimen": "Specimen", "forcechains": "Force chains"}.get(kind)
    if what is None:
        return name
    return f"{what}, {_state_label(label)}"


def _job_figures(job_id, res):
    from engine import plots

    names = plots.plot_names(res)
    if not names:
        return ""
    q = esc(quote(job_id))
    sections, used = [], set()
    for title, prefixes in FIGURE_SECTIONS + [("Other figures", None)]:
        mine = [n for n in names if n not in used and
                (prefixes is None or n in prefixes or
                 any(p.endswith("_") and n.startswith(p) for p in prefixes))]
        if not mine:
            continue
        used.update(mine)
        cards = []
        for n in mine:
            try:
                w, h = plots.size_px(res, n)
                size = f' width="{w}" height="{h}"'
            except Exception:
                size = ""
            src = f"/v1/jobs/{q}/plots/{esc(quote(n))}.png"
            cards.append(f'<figure class="card"><a href="{src}"><img src="{src}"{size} '
                         f'alt="{esc(figure_caption(n))}"></a><figcaption>'
                         f'{esc(figure_caption(n))} <code>{esc(n)}</code></figcaption>'
                         f'</figure>')
        sections.append(f'<h3>{esc(title)}</h3><div class="figures">{"".join(cards)}</div>')
    return f'<h2>Figures</h2>{"".join(sections)}'


def _job_details(spec_json, events):
    parts = []
    if spec_json:
        pretty = json.dumps(json.loads(spec_json), indent=2, sort_keys=True)
        parts.append(f'<details><summary>Spec</summary><pre class="spec">{esc(pretty)}'
                     f'</pre></details>')
    if events:
        def detail(d):
            return esc(json.dumps(d, sort_keys=True)) if d else ""

        rows = "".join(
            f'<tr><td>{when(e["at"])}</td><td>{esc(e["event"])}</td><td>{esc(e["actor"])}</td>'
            f'<td class="detail">{detail(e["detail"])}</td></tr>' for e in events)
        parts.append(f'<details><summary>Event log ({len(events)})</summary>'
                     f'<div class="scroll"><table class="data events"><thead><tr><th>At</th>'
                     f'<th>Event</th><th>By</th><th>Detail</th></tr></thead><tbody>{rows}'
                     f'</tbody></table></div></details>')
    return "\n".join(parts)
