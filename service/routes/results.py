"""/v1/jobs/{id}/results…, plots and the HDF5 file of a finished job.

Each route reads only what it serves: the stored summary (as the summary contract sees
it: service/contract/summary_check.py), or the results file's datasets it names, through
app.state.results (reads.ResultsReader: the HDF5 gate, a cache bounded in bytes).
"""

from contextlib import contextmanager
from pathlib import Path

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse

from .. import storage
from ..models import JobState
from ..reads import ResultsReader, get_job_or_404, num, result_file
from ..contract.summary_check import stored
from .common import db_of, store_cached, unprocessable

INTEGER = ("step", "round", "n_particles")
MEDIA = {"png": "image/png", "svg": "image/svg+xml", "pdf": "application/pdf"}


WIDTH = Query(None, ge=1.0, le=20.0, description="figure width [in] (with height)")
HEIGHT = Query(None, ge=1.0, le=20.0, description="figure height [in] (with width)")
DPI_Q = Query(None, ge=30, le=600, description="PNG resolution [dots per inch]; default 110")
STYLE = Query(None, pattern="^(default|paper|talk|grayscale)$",
              description="a figure style: default, paper, talk or grayscale")


def figure_style(width, height, dpi, style):
    """((w, h) or None, the cache name's suffix) of a figure request's style options; a
    422 for a width without a height (or the other way round)."""
    if (width is None) != (height is None):
        raise unprocessable([(["query", "width" if width is None else "height"],
                              "give the figure's width and height together [in]")])
    size = None if width is None else (float(width), float(height))
    if size is None and dpi is None and style is None:
        return None, ""
    return size, "-" + "-".join(str(v) for v in (*(size or ("auto",)), dpi, style))


def router(app, settings):
    r = APIRouter(prefix="/v1/jobs/{job_id}", tags=["results"])
    reader = app.state.results = ResultsReader(settings)

    def succeeded(job_id):
        with db_of(app).read() as conn:
            job = get_job_or_404(conn, job_id)
        if job["state"] != JobState.succeeded.value or not job["result_path"]:
            when = "yet" if job["state"] in ("queued", "running") else "(it did not succeed)"
            raise HTTPException(409, f"job {job_id} is {job['state']}: no results {when}")
        return job

    def finished(job_id):
        job = succeeded(job_id)
        job["result_path"] = result_file(settings, job["result_path"])
        return job

    @contextmanager
    def loaded(job_id):
        job = finished(job_id)
        if not Path(job["result_path"]).exists():
            raise HTTPException(410, f"the results file of job {job_id} is gone")
        with reader.open(job["result_path"], job["result_checksum"], job_id) as res:
            yield job, res

    @r.get("/results")
    def summary(job_id: str):
        return JSONResponse(stored(finished(job_id)["summary_json"]))

    def curves(job_id, curve_keys, wetting_keys):
        """The named columns of the compression (and reference) curves and of every
        wetting entry of a job's summary (null where the summary has none)."""
        s = stored(finished(job_id)["summary_json"])
        comp = s.get("compression") or {}
        out = {"compression": {k: comp.get(k) for k in curve_keys},
               "wetting": [{k: w.get(k) for k in wetting_keys}
                           for w in s.get("wetting") or []]}
        if s.get("reference_compression"):
            out["reference_compression"] = {k: s["reference_compression"].get(k)
                                            for k in curve_keys}
        return out

    @r.get("/results/void-ratio")
    def void_ratio(job_id: str):
        return curves(job_id, ("sigma_v_mpa", "e"),
                      ("sigma_v_mpa", "kind", "e_before", "e_after", "delta_e",
                       "vertical_strain"))

    @r.get("/results/stress-path")
    def stress_path(job_id: str):
        return curves(job_id, ("sigma_v_mpa", "sigma_h_mpa"),
                      ("sigma_v_mpa", "sigma_h_before_mpa", "sigma_h_after_mpa"))

    @r.get("/results/k0")
    def k0(job_id: str):
        return curves(job_id, ("sigma_v_mpa", "k0"),
                      ("sigma_v_mpa", "k0_before", "k0_after", "k0_eq10_before",
                       "k0_eq10_after"))

    @r.get("/results/wetting")
    def wetting(job_id: str):
        """Per wetting stress, the series of equilibrium checks while wetting."""
        from engine.io.results import WETTING_COLUMNS

        with loaded(job_id) as (job, res):
            series = res.curves.get("wetting") or {}
            out = []
            for w in stored(job["summary_json"]).get("wetting") or []:
                label = f"{float(w['sigma_v_mpa']):.3f}MPa"
                curve = series.get(label) or {}
                out.append({"sigma_v_mpa": w["sigma_v_mpa"], "label": label,
                            "kind": w.get("kind"), "converged": w.get("converged"),
                            "breakage_rounds": w.get("breakage_rounds"),
                            "series": {k: [int(v) if k in INTEGER else num(v)
                                           for v in curve[k].tolist()] if k in curve
                                       else [] for k in WETTING_COLUMNS}})
        return {"wetting": out}

    @r.get("/results/gsd")
    def gsd(job_id: str):
        with loaded(job_id) as (_, res):
            return {label: {k: an["gsd"][k].tolist() for k in
                            ("diameter_mm", "count", "percent_finer_by_mass",
                             "percent_finer_by_number")}
                    for label, an in res.analysis.items()}

    @r.get("/results/fractal")
    def fractal(job_id: str):
        out = {}
        with loaded(job_id) as (_, res):
            for label, an in res.analysis.items():
                f = an["fractal"]
                out[label] = {"A": num(f["A"]), "B": num(f["B"]), "r2": num(f["r2"]),
                              "cutoff_mm": num(f["cutoff_mm"]),
                              "points": f["points"].tolist()}
        return out

    @r.get("/results/fabric")
    def fabric(job_id: str):
        out = {}
        with loaded(job_id) as (_, res):
            for label, an in res.analysis.items():
                fab = an["fabric"]
                out[label] = {**{k: [num(v) for v in fab[k].tolist()] for k in
                                 ("theta_deg", "count", "density", "mean_fn", "mean_ft")},
                              "a_kn": num(an["a"] / 1e3), "b_kn": num(an["b"] / 1e3),
                              "c_kn": num(an["c"] / 1e3), "k0_eq10": num(an["k0_eq10"])}
        return out

    @r.get("/plots")
    def plot_names(job_id: str):
        from engine.viz import plots

        with loaded(job_id) as (_, res):
            return {"plots": plots.plot_names(res)}

    @r.get("/plots/{filename}")
    def plot(job_id: str, filename: str, width: float | None = WIDTH,
             height: float | None = HEIGHT, dpi: int | None = DPI_Q,
             style: str | None = STYLE):
        from engine.viz import plots

        name, _, fmt = filename.rpartition(".")
        if fmt not in MEDIA or not name:
            raise HTTPException(404, f"no plot {filename!r}: ask for <name>.png, .svg or "
                                     f".pdf (names at /v1/jobs/{job_id}/plots)")
        size, tail = figure_style(width, height, dpi, style)
        with loaded(job_id) as (job, res):
            if name not in plots.plot_names(res):
                raise HTTPException(404, f"no plot {name!r} for job {job_id}")
            cache = settings.plots_dir / job["result_checksum"] / f"{name}{tail}.{fmt}"
            if not cache.exists():
                store_cached(cache, plots.render(res, name, fmt, size, dpi, style))
        return FileResponse(cache, media_type=MEDIA[fmt])

    @r.get("/hdf5")
    def hdf5(job_id: str):
        """The results file; with object storage a 307 to a presigned GET of it."""
        store = storage.of(settings)
        if store.presigned:
            job = succeeded(job_id)
            if not store.exists(job["result_path"]):
                raise HTTPException(410, f"the results file of job {job_id} is gone")
            return RedirectResponse(store.presign_get(job["result_path"], f"{job_id}.h5"),
                                    status_code=307,
                                    headers={"ETag": f'"{job["result_checksum"]}"'})
        job = finished(job_id)
        if not Path(job["result_path"]).exists():
            raise HTTPException(410, f"the results file of job {job_id} is gone")
        return FileResponse(job["result_path"], media_type="application/x-hdf5",
                            filename=f"{job_id}.h5",
                            headers={"ETag": f'"{job["result_checksum"]}"'})

    return r
