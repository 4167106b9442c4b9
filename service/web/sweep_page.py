"""A sweep's page (/sweeps/{sweep_id}): status, trend figures, the summary table (per
job or aggregated over a varied parameter) and the jobs' compression curves."""

import math
from urllib.parse import quote

from fastapi import APIRouter, HTTPException
from fastapi.responses import HTMLResponse

from .. import reads
from ..sweeps import table, tidy
from ..contract.study import replicate_dims
from ..contract.summary_check import wetting_of
from .layout import (TERMINAL, _mpa, badge, bar, counts_text, duration, esc, fmt,
                     not_found, page, when)

EAGER_FIGURES = 12      # a sweep page loads this many figures at once, the rest lazily
MAX_SWEEP_FIGURES = 500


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


def router(app, settings) -> APIRouter:
    """A sweep's page: /sweeps/{sweep_id}."""
    r = APIRouter(include_in_schema=False)
    signed = bool(settings.api_token)   # every page but the login form needs the token

    def db():
        return app.state.db

    # ---------------------------------------------------------------- /sweeps/{id}

    @r.get("/sweeps/{sweep_id}", response_class=HTMLResponse)
    def sweep_page(sweep_id: str, aggregate: str | None = None, x: str | None = None,
                   by: str | None = None):
        with db().read() as conn:
            try:
                s = reads.get_sweep_or_404(conn, sweep_id)
            except HTTPException:
                return not_found("sweep", sweep_id, signed)
            sw = reads.sweep_out(conn, s)
            jobs = reads.jobs(conn, sweep=sweep_id, limit=10**9)
            _lean, tidy_rows = tidy.read(conn, sweep_id, sw["varied"])
        varied, reps = sw["varied"], sw["replicates"]
        labels = Labels((sw["study"] or {}).get("display"))
        rows = table.sweep_rows(jobs, varied)
        notice = ""
        if aggregate and aggregate not in varied:
            notice = (f'<p class="error">Cannot aggregate over <code>{esc(aggregate)}</code>: '
                      f'it is not varied in this sweep.</p>')
            aggregate = None
        elif aggregate and aggregate not in reps:
            notice = (f'<p class="error">The page averages over replicate dimensions only '
                      f'({", ".join(f"<code>{esc(p)}</code>" for p in reps) or "none varied"}'
                      f'); <code>{esc(aggregate)}</code> is a treatment. Its mean is at '
                      f'<a href="/v1/sweeps/{esc(quote(sweep_id))}/summary?aggregate='
                      f'{esc(quote(aggregate))}">the summary route</a>.</p>')
            aggregate = None
        axes_notice, x, by = _axes(x, by, varied)
        if aggregate:
            rows = table.aggregate(rows, aggregate, varied)
        done = sum(sw["counts"].get(k, 0) for k in TERMINAL)
        csv = f"/v1/sweeps/{quote(sweep_id)}/summary?format=csv"
        if aggregate:
            csv += f"&aggregate={quote(aggregate)}"
        views = ['<a href="?">per job</a>' if aggregate else '<strong>per job</strong>']
        for p in reps:   # means over replicates only, never over treatments
            label = f"mean over {esc(labels.name(p))} (95 % CI)"
            views.append(f"<strong>{label}</strong>" if p == aggregate else
                         f'<a href="?aggregate={esc(quote(p))}">{label}</a>')
        table_html = (_aggregate_table(rows, varied, aggregate, labels) if aggregate
                      else _summary_table(rows, varied, job_flags(jobs), labels))
        body = f"""
<div class="title"><h1>{esc(sw['name'])}</h1>{badge(sw['state'])}</div>
<section class="panel" id="status">
{bar(sw['progress'], sw['state'])}
<p class="counts"><span data-f="counts">{esc(counts_text(sw['counts'], sw['n_jobs']))}</span>
<span class="eta" data-f="eta">{esc('about ' + duration(sw['eta_seconds']) + ' left'
                                    if sw.get('eta_seconds') is not None else '')}</span></p>
<dl class="facts">
<dt>ID</dt><dd><code>{esc(sw['id'])}</code></dd>
<dt>Created</dt><dd>{when(sw['created_at'])}</dd>
<dt>Varied</dt><dd>{_varied_text(varied, labels) or 'nothing'}</dd>
<dt>Replicates</dt><dd>{_varied_text(reps, labels) or 'none varied'}</dd>
{_notes(sw["study"])}
</dl>
</section>

<h2>Trends</h2>
{axes_notice}
{_axes_form(varied, labels, x, by)}
{_trend_figures(sweep_id, tidy_rows, varied, sw["study"], x, by)}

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

    return r


# ------------------------------------------------------------------ sweep page parts


def job_flags(jobs):
    """{job_id: [flag text, …]} of the jobs that did not converge or have warnings."""
    out = {}
    for j in jobs:
        if not j.get("summary_json"):
            continue
        wetting, warnings = wetting_of(j["summary_json"])
        flags = [f"not converged at {w['sigma_v_mpa']:g} MPa" for w in wetting
                 if w.get("converged") is False]
        n = len(warnings)
        if n:
            flags.append(f"{n} warning{'s' if n != 1 else ''}")
        if flags:
            out[j["id"]] = flags
    return out


def _flag_cell(flags):
    return ('<td class="flags">' + " ".join(f'<span class="warn">{esc(f)}</span>'
                                            for f in flags) + "</td>")


def Labels(display=None):
    """engine.viz.sweep.common.Labels, imported when a page needs it (matplotlib)."""
    from engine.viz.sweep.common import Labels as labels

    return labels(display)


def _param_header(p, labels, extra=""):
    name, unit = labels.name(p), labels.unit(p)
    return (f'<th{extra} class="param" title="{esc(p)}">{esc(name)}'
            f'{f" [{esc(unit)}]" if unit else ""}</th>')


def _varied_text(paths, labels):
    return ", ".join(f'{esc(labels.name(p))} (<code>{esc(p)}</code>)'
                     if labels.name(p) != p else f"<code>{esc(p)}</code>" for p in paths)


def _notes(study):
    notes = (study or {}).get("notes")
    return f"<dt>Notes</dt><dd>{esc(notes)}</dd>" if notes else ""


def _axes(x, by, varied):
    """(a notice, x, by) of the page's figure axes: a path the sweep does not vary is
    said and dropped."""
    from engine.viz.sweep.common import AxisError, check_axes

    x = x or "sigma_v_mpa"
    by = by or None
    try:
        check_axes(varied, x, by)
    except AxisError as exc:
        return f'<p class="error">{esc(exc)}</p>', "sigma_v_mpa", None
    return "", x, by


def _axes_form(varied, labels, x, by):
    def options(selected, blank):
        opts = [("", "the first that varies")] if blank else []
        opts += [(p, labels.name(p)) for p in ["sigma_v_mpa", *varied]]
        return "".join(f'<option value="{esc(v)}"{" selected" if v == (selected or "") else ""}'
                       f'>{esc(t)}</option>' for v, t in opts)

    return (f'<form class="axes" method="get"><label>x <select name="x">'
            f'{options(x, False)}</select></label> <label>lines by <select name="by">'
            f'{options(by, True)}</select></label> <button>Draw</button></form>')


def _summary_table(rows, varied, flags=None, labels=None):
    labels = labels or Labels()
    if not rows:
        return '<p class="na">This sweep has no jobs.</p>'
    flags = flags or {}
    groups = _split_result_columns(rows)
    has_error = any(r.get("error") for r in rows)
    span = ' rowspan="2"' if groups else ""
    head1 = [f'<th{span} class="stick">Job</th>', f'<th{span}>State</th>']
    head1 += [_param_header(p, labels, span) for p in varied]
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


def _aggregate_table(rows, varied, over, labels=None):
    labels = labels or Labels()
    keep = [p for p in varied if p != over]
    groups = _split_result_columns(rows)
    head1 = [_param_header(p, labels, ' rowspan="2"') for p in keep]
    head1 += ['<th rowspan="2">Jobs</th>', _param_header(over, labels, ' rowspan="2"')]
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


def _trend_figures(sweep_id, rows, varied, study=None, x="sigma_v_mpa", by=None):
    """The sweep's trend (and map) figures, from its tidy rows, each with the caption
    the figure's own numbers call for (engine.viz.sweep_plots.caption)."""
    from urllib.parse import urlencode

    from engine.viz import sweep_plots
    from engine.viz.plots import DPI, FIGSIZES

    reps = replicate_dims(study, varied)
    display = (study or {}).get("display")
    names = [n for n in sweep_plots.plot_names(rows, varied, replicates=reps)
             if n.startswith(("trend_", "map_"))]
    main = set(sweep_plots.main_names(rows, varied, replicates=reps))
    if not names:
        return '<p class="na">The trend figures appear here as the jobs succeed.</p>'
    w, h = (round(v * DPI) for v in FIGSIZES["compression"])
    q = esc(quote(sweep_id))
    query = {k: v for k, v in (("x", x), ("by", by)) if v and (k, v) != ("x", "sigma_v_mpa")}
    tail = esc("?" + urlencode(query)) if query else ""
    cards, more = [], []
    for n in names:
        src = f"/v1/sweeps/{q}/plots/{esc(quote(n))}"
        text = sweep_plots.caption(n, rows, varied, x=x, display=display, replicates=reps)
        if n not in main:
            more.append(f'<li><a href="{src}.png{tail}" title="{esc(text)}">'
                        f'<code>{esc(n)}</code></a> ({esc(text.split(":", 1)[0])}) · '
                        f'<a href="{src}.svg{tail}">SVG</a> · <a href="{src}.pdf{tail}">PDF'
                        f'</a></li>')
            continue
        cards.append(f'<figure class="card"><a href="{src}.png{tail}"><img class="trend" '
                     f'src="{src}.png{tail}" width="{w}" height="{h}" alt="{esc(n)}"></a>'
                     f'<figcaption><code>{esc(n)}</code>: {esc(text)} · '
                     f'<a href="{src}.svg{tail}">SVG</a> · <a href="{src}.pdf{tail}">PDF</a>'
                     f'</figcaption></figure>')
    others = (f'<details class="more"><summary>Every other metric against '
              f'{esc(Labels(display).name(x))} ({len(more)} figures)</summary><ul>'
              f'{"".join(more)}</ul></details>' if more else "")
    return f'<div class="figures" id="trends">{"".join(cards)}</div>{others}'


def _sweep_figures(jobs, varied):
    from engine.viz.plots import DPI, FIGSIZES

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
