"""A job's page (/jobs/{job_id}): status and facts, its results per wetting stress,
the quasi-static measures, its figures and movies, the spec and the event log."""

import json
import re
import time
from pathlib import Path
from urllib.parse import quote

from fastapi import APIRouter, HTTPException
from fastapi.responses import HTMLResponse

from .. import reads
from .movies_page import movies_section
from engine.protocol.progress import split_eta

from ..contract.schemas import job_out
from ..contract.summary_check import stored
from .layout import (_mpa, _version, badge, bar, duration, esc, fmt, not_found, page,
                     params_text, when)


def router(app, settings) -> APIRouter:
    """A job's page: /jobs/{job_id}."""
    r = APIRouter(include_in_schema=False)
    signed = bool(settings.api_token)   # every page but the login form needs the token

    def db():
        return app.state.db

    # ---------------------------------------------------------------- /jobs/{id}

    @r.get("/jobs/{job_id}", response_class=HTMLResponse)
    def job_page(job_id: str):
        with db().read() as conn:
            detail = reads.job_detail(conn, job_id)
            if detail is None:
                return not_found("job", job_id, signed)
            job, spec, events, dropped = detail
            sweep_name = None
            if job["sweep_id"]:
                try:
                    sweep_name = reads.get_sweep_or_404(conn, job["sweep_id"]).name
                except HTTPException:
                    pass
        out = job_out(job, time.time())
        summary = stored(job["summary_json"])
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
                    with app.state.results.open(path, job["result_checksum"],
                                                job_id) as res:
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
        suspect = ('<span class="badge s-failed" data-f="suspect" title="a stage state this '
                   'job used was found different when another worker recomputed it; retry '
                   'reruns the job">suspect</span>' if job.get("suspect") else "")
        suspect_note = ('<p class="error" id="suspect">Suspect: a stage state this job used '
                        'or stored was found different when another worker recomputed it '
                        f'(see the events and <a href="/v1/jobs/{esc(q)}/stages">its stages'
                        '</a>); its results are in doubt. Retry reruns it.</p>'
                        if job.get("suspect") else "")
        eta = duration(out["eta_seconds"])
        message = out["message"] if out["message"] != job["phase"] else ""
        message = split_eta(message)[0] or ""   # its ETA is shown once, beside it
        body = f"""
<div class="title"><h1>Job {esc(job_id)}</h1>{badge(job['state'])}{suspect}</div>
<section class="panel" id="status">
{suspect_note}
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
{_job_details(spec, events, dropped)}
"""
        return page(f"Job {job_id}", body, kind="job",
                    data={"id": job_id, "state": job["state"]}, crumbs=crumbs,
                    signed_in=signed)

    return r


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
        wall = timing["wall_seconds"]
        human = (esc(duration(wall)) if isinstance(wall, (int, float)) and wall >= 60
                 else f"{fmt(wall, 3)} s")    # 44 min 30 s, not 2.67×10³ s
        facts.append(f"<dt>Wall time</dt><dd>{human}, "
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
            "specimen": "Specimen",
            "forcechains": "Force chains (one force scale for every state of the job)",
            "wetting": "The collapse while wetting: e (and the particles, where they "
                       "change) against the step, breakage rounds marked"}.get(kind)
    if what is None:
        return name
    return f"{what}, {_state_label(label)}"


def _job_figures(job_id, res):
    from engine.viz import plots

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


DETAIL_CHARS = 4096   # of an event's detail on the page (stored ones are cut there too)


def _job_details(spec_json, events, dropped=0):
    parts = []
    if spec_json:
        pretty = json.dumps(json.loads(spec_json), indent=2, sort_keys=True)
        parts.append(f'<details><summary>Spec</summary><pre class="spec">{esc(pretty)}'
                     f'</pre></details>')
    if events:
        def detail(d):
            raw = json.dumps(d, sort_keys=True) if d else ""
            return esc(raw if len(raw) <= DETAIL_CHARS else raw[:DETAIL_CHARS] + " …")

        rows = "".join(
            f'<tr><td>{when(e["at"])}</td><td>{esc(e["event"])}</td><td>{esc(e["actor"])}</td>'
            f'<td class="detail">{detail(e["detail"])}</td></tr>' for e in events)
        more = f", {dropped} more not kept" if dropped else ""
        parts.append(f'<details><summary>Event log ({len(events)}{more})</summary>'
                     f'<div class="scroll"><table class="data events"><thead><tr><th>At</th>'
                     f'<th>Event</th><th>By</th><th>Detail</th></tr></thead><tbody>{rows}'
                     f'</tbody></table></div></details>')
    return "\n".join(parts)
