"""/v1/sweeps/{id}/results (tidy rows, ?aggregate=, ?format=csv) and the sweep figures
/v1/sweeps/{id}/plots[/{name}.{png|svg|pdf}]."""

import hashlib
import json
import threading

import orjson

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import FileResponse, PlainTextResponse, Response

from .. import queue
from ..sweeps import tidy
from ..reads import get_sweep_or_404, sweep_study
from ..contract.study import replicate_dims
from ..contract.summary_check import stored
from .common import db_of, store_cached, unprocessable
from .results import DPI_Q, HEIGHT, STYLE, WIDTH, figure_style

MEDIA = {"png": "image/png", "svg": "image/svg+xml", "pdf": "application/pdf"}


def sweep_tidy(conn, sweep_id, compression=False):
    """(varied paths, lean job rows, tidy rows) of a sweep (404 without it)."""
    varied, jobs, rows, _study = sweep_tidy_study(conn, sweep_id, compression)
    return varied, jobs, rows


def sweep_tidy_study(conn, sweep_id, compression=False):
    """(varied paths, lean job rows, tidy rows, the sweep's study table or None)."""
    s = get_sweep_or_404(conn, sweep_id)
    varied = s.varied if isinstance(s.varied, list) else json.loads(s.varied)
    jobs, rows = tidy.read(conn, sweep_id, varied, compression=compression)
    return varied, jobs, rows, sweep_study(s)


def figure_options(study, x, by, varied):
    """The sweep figures' keyword options: x, by, the study's display names and
    replicate dimensions; a 422 naming the varied paths for an x or by not among them."""
    from engine.viz.sweep.common import AxisError, check_axes

    try:
        check_axes(varied, x, by)
    except AxisError as exc:
        raise unprocessable([(["query", exc.field], str(exc))])
    return {"x": x, "by": by, "display": (study or {}).get("display"),
            "replicates": replicate_dims(study, varied)}


def check_aggregate(aggregate, varied):
    if aggregate not in varied:
        raise unprocessable([(["query", "aggregate"],
                              f"{aggregate} is not varied in this sweep "
                              f"(varied: {', '.join(varied) or 'nothing'})")])


def curves_of(jobs):
    """{job_id: compression curve} of the jobs with results (for compression_overlay)."""
    out = {}
    for j in jobs:
        c = j.compression
        if c and j.id not in out:
            curve = stored({"compression": _decoded(c)}).get("compression") or {}
            sv, e = curve.get("sigma_v_mpa"), curve.get("e")
            if isinstance(sv, list) and isinstance(e, list) and len(sv) == len(e):
                out[j.id] = curve
    return out


def _decoded(c):
    if not isinstance(c, str):
        return c
    try:
        return json.loads(c)
    except ValueError:
        return None


def with_results(jobs):
    return {j.id: None for j in jobs if j.vals}


class Memo:
    """The last few tidy reads for figures, by (sweep, results mark): the figures of one
    page load share one read."""

    def __init__(self, size=4):
        self.size, self.items, self.lock = size, {}, threading.Lock()

    def get(self, key, make):
        with self.lock:
            if key in self.items:
                return self.items[key]
        value = make()
        with self.lock:
            self.items[key] = value
            while len(self.items) > self.size:
                self.items.pop(next(iter(self.items)))
        return value


def router(app, settings):
    r = APIRouter(prefix="/v1/sweeps/{sweep_id}", tags=["sweeps"])
    memo = Memo()

    def results_mark(sweep_id):
        with db_of(app).read() as conn:
            get_sweep_or_404(conn, sweep_id)
            return queue.sweep_results_mark(conn, sweep_id)

    def for_figures(sweep_id, overlay, mark=None):
        """(varied, lean rows, tidy rows), shared by the figure requests of one state."""
        mark = mark or results_mark(sweep_id)

        def read():
            with db_of(app).read() as conn:
                return sweep_tidy_study(conn, sweep_id, compression=overlay)

        return memo.get((sweep_id, *mark, overlay), read)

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
        # orjson: ~10x json.dumps on a 10,000-job sweep's 30,000 rows (floats in the
        # shortest form that reads back exactly, as json's)
        return Response(orjson.dumps(rows), media_type="application/json")

    @r.get("/plots")
    def sweep_plot_names(sweep_id: str):
        from engine.viz import sweep_plots

        varied, jobs, rows, study = for_figures(sweep_id, overlay=False)
        reps = replicate_dims(study, varied)
        return {"plots": sweep_plots.plot_names(rows, varied, with_results(jobs), reps),
                "main": sweep_plots.main_names(rows, varied, with_results(jobs), reps),
                "varied": varied, "replicates": replicate_dims(study, varied)}

    @r.get("/plots/{filename}")
    def sweep_plot(sweep_id: str, filename: str,
                   x: str = Query("sigma_v_mpa", max_length=200, description=(
                       "the abscissa of a trend figure: sigma_v_mpa or a varied path")),
                   by: str | None = Query(None, max_length=200, description=(
                       "the path (or sigma_v_mpa) whose values colour the lines")),
                   width: float | None = WIDTH, height: float | None = HEIGHT,
                   dpi: int | None = DPI_Q, style: str | None = STYLE):
        from engine.viz import sweep_plots

        name, _, fmt = filename.rpartition(".")
        if fmt not in MEDIA or not name:
            raise HTTPException(404, f"no figure {filename!r}: ask for <name>.png, .svg "
                                     f"or .pdf (names at /v1/sweeps/{sweep_id}/plots)")
        overlay = name == "compression_overlay"
        mark = results_mark(sweep_id)
        varied, jobs, rows, study = for_figures(sweep_id, overlay, mark)
        options = figure_options(study, x, by, varied)
        size, _tail = figure_style(width, height, dpi, style)
        options.update(size=size, style=style)
        variant = hashlib.sha256(json.dumps([x, by, size, dpi, style],
                                            separators=(",", ":")).encode()).hexdigest()[:16]
        cache = (settings.plots_dir / "sweeps" / sweep_id / "{}-{:.6f}".format(*mark)
                 / f"{name}-{variant}.{fmt}")
        if not cache.exists():
            curves = curves_of(jobs) if overlay else with_results(jobs)
            if name not in sweep_plots.plot_names(rows, varied, curves,
                                                  options["replicates"]):
                raise HTTPException(404, f"no figure {name!r} for sweep {sweep_id}")
            store_cached(cache, sweep_plots.render(name, rows, varied, fmt, curves, dpi=dpi,
                                                   **options))
        return FileResponse(cache, media_type=MEDIA[fmt])

    return r
