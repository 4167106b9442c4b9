"""/v1/sweeps/{id}/results (tidy rows, ?aggregate=, ?format=csv) and the sweep figures
/v1/sweeps/{id}/plots[/{name}.{png|svg|pdf}]."""

import hashlib
import json
import secrets

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse

from .. import queue, tidy
from ..reads import get_sweep_or_404
from .common import db_of, unprocessable

MEDIA = {"png": "image/png", "svg": "image/svg+xml", "pdf": "application/pdf"}


def sweep_tidy(conn, sweep_id, compression=False):
    """(varied paths, lean job rows, tidy rows) of a sweep (404 without it)."""
    s = get_sweep_or_404(conn, sweep_id)
    varied = s.varied if isinstance(s.varied, list) else json.loads(s.varied)
    jobs = queue.sweep_result_rows(conn, sweep_id, compression=compression)
    return varied, jobs, tidy.rows(jobs, varied)


def check_aggregate(aggregate, varied):
    if aggregate not in varied:
        raise unprocessable([(["query", "aggregate"],
                              f"{aggregate} is not varied in this sweep "
                              f"(varied: {', '.join(varied) or 'nothing'})")])


def curves_of(jobs):
    """{job_id: compression curve} of the jobs with results (for compression_overlay)."""
    out = {}
    for j in jobs:
        c = j.get("compression")
        if c:
            out[j["id"]] = json.loads(c) if isinstance(c, str) else c
    return out


def fingerprint(jobs):
    """Changes whenever a job of the sweep gets (other) results: the figure cache key."""
    h = hashlib.sha256()
    for j in jobs:
        h.update(f"{j['id']}:{j['state']}:{j['result_checksum']};".encode())
    return h.hexdigest()[:24]


def router(app, settings):
    r = APIRouter(prefix="/v1/sweeps/{sweep_id}", tags=["sweeps"])

    @r.get("/results")
    def sweep_results(sweep_id: str, format: str = Query("json", pattern="^(json|csv)$"),
                      aggregate: str | None = None):
        with db_of(app).read() as conn:
            varied, _jobs, rows = sweep_tidy(conn, sweep_id)
        if aggregate is not None:
            check_aggregate(aggregate, varied)
            rows = tidy.aggregate(rows, aggregate, varied)
        if format == "csv":
            cols = None if aggregate else (["job_id", "state", *varied, *tidy.COLUMNS[2:]])
            return PlainTextResponse(tidy.to_csv(rows, cols), media_type="text/csv")
        return JSONResponse(rows)

    @r.get("/plots")
    def sweep_plot_names(sweep_id: str):
        from engine import sweep_plots

        with db_of(app).read() as conn:
            varied, jobs, rows = sweep_tidy(conn, sweep_id)
        with_curves = {j["id"]: None for j in jobs if j.get("wetting")}
        return {"plots": sweep_plots.plot_names(rows, varied, with_curves)}

    @r.get("/plots/{filename}")
    def sweep_plot(sweep_id: str, filename: str):
        from engine import sweep_plots

        name, _, fmt = filename.rpartition(".")
        if fmt not in MEDIA or not name:
            raise HTTPException(404, f"no figure {filename!r}: ask for <name>.png, .svg "
                                     f"or .pdf (names at /v1/sweeps/{sweep_id}/plots)")
        overlay = name == "compression_overlay"
        with db_of(app).read() as conn:
            varied, jobs, rows = sweep_tidy(conn, sweep_id, compression=overlay)
        curves = (curves_of(jobs) if overlay else
                  {j["id"]: None for j in jobs if j.get("wetting")})
        if name not in sweep_plots.plot_names(rows, varied, curves):
            raise HTTPException(404, f"no figure {name!r} for sweep {sweep_id}")
        cache = (settings.plots_dir / "sweeps" / sweep_id / fingerprint(jobs)
                 / f"{name}.{fmt}")
        if not cache.exists():
            cache.parent.mkdir(parents=True, exist_ok=True)
            tmp = cache.with_suffix(f".{secrets.token_hex(4)}.tmp")
            tmp.write_bytes(sweep_plots.render(name, rows, varied, fmt, curves))
            tmp.replace(cache)
        return FileResponse(cache, media_type=MEDIA[fmt])

    return r
