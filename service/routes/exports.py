"""/v1/jobs/{id}/export (ParaView/OVITO files as a zip) and /v1/jobs/{id}/movie.{mp4|gif}.

Both are objects of the storage backend (service/storage/) under a key derived from the
result's checksum and what was asked (`exports/<checksum>/<format>_<group>.v2.zip`,
`movies/<checksum>/<group>_<color>[_chains].<ext>`), so a result is exported or rendered
once for every replica: from the data directory they are served as files (200), from
object storage as 307 redirects to presigned GETs. Both are written outside the
request-serving process: the first request starts `python -m engine.viz.export …` (then
zips its files) or `python -m engine.viz.movie …` in the background
(service/routes/renders.py) and answers 202 with Retry-After; later requests answer 202
while it works and the stored output once it is there. Exports and movies share one
limit, WETDEM_MAX_RENDERS, over every service process of the database, and one output is
written once however many ask for it at once: a render lock per output, in the database
(service/queue/render_locks.py). Past the limit a request answers 202 `queued` and
starts nothing. A failed render is reported once (500, its record `<key>.error` taken
from the store) and tried again on the next request.
"""

import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Literal

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse

from .. import storage

from ..models import JobState
from ..reads import get_job_or_404, result_file
from .renders import QUEUED
from .common import db_of, unprocessable

RETRY_AFTER_S = 2


def _group(stage, sigma):
    from engine.io import snapshots

    if stage is None:
        if sigma is not None:
            raise unprocessable([(["query", "stage"], "sigma needs a stage (wet)")])
        return None
    try:
        return snapshots.resolve(stage, sigma)
    except ValueError as exc:
        field = "sigma" if "sigma" in str(exc) else "stage"
        raise unprocessable([(["query", field], str(exc))]) from None


def _failed_before(store, key, what):
    """A failure recorded by the last render of `key`: reported once (the next request
    tries again)."""
    msg = store.take_text(f"{key}.error")
    if msg is not None:
        raise HTTPException(500, f"{what} failed: {msg}")


def _stored(store, key, media_type, filename=None, etag=None):
    """The stored output `key` as an answer (a file, or a 307 to a presigned GET of
    it), None if it is not stored yet."""
    headers = {"ETag": etag} if etag else {}
    if store.presigned:
        if not store.exists(key):
            return None
        return RedirectResponse(store.presign_get(key, filename, media_type=media_type),
                                status_code=307, headers=headers)
    path = store.local_path(key)
    if not path.exists():
        return None
    return FileResponse(path, media_type=media_type, filename=filename, headers=headers)


def router(app, settings):
    r = APIRouter(prefix="/v1/jobs/{job_id}", tags=["exports"])
    store = storage.of(settings)

    def result_of(job_id, group):
        with db_of(app).read() as conn:
            job = get_job_or_404(conn, job_id)
        if job["state"] != JobState.succeeded.value or not job["result_path"]:
            when = "yet" if job["state"] in ("queued", "running") else "(it did not succeed)"
            raise HTTPException(409, f"job {job_id} is {job['state']}: no results {when}")
        path = Path(result_file(settings, job["result_path"]))
        if not path.exists():
            raise HTTPException(410, f"the results file of job {job_id} is gone")
        if group is not None:
            from engine.io import snapshots

            have = snapshots.groups(path)
            if group not in have:
                listed = ", ".join(have) or "none: run it with [output] snapshot_every_checks"
                raise HTTPException(404, f"job {job_id} has no snapshots {group!r} "
                                         f"(it has: {listed})")
        return job, path, job["result_path"]

    def renders():
        return app.state.renders

    @r.get("/export")
    def export_zip(job_id: str, format: Literal["vtk", "lammps-dump", "vtkhdf"] = "vtk",
                   stage: Literal["compress", "wet", "reference"] | None = None,
                   sigma: float | None = Query(None, gt=0, le=1000,
                                               description="wetting stress [MPa]")):
        """The job's states and snapshots as ParaView (.vtp + .pvd, or .vtkhdf: three
        files a series) or LAMMPS dump files, zipped; `stage` (and `sigma` for wet)
        limits it to one snapshot series. 200 with the zip once written (with object
        storage a 307 to a presigned GET of it), 202 with Retry-After while it is
        written (the first request starts it)."""
        group = _group(stage, sigma)
        job, _, source = result_of(job_id, group)
        # v2: the exports carry walls, field data, forces and stresses (older cached
        # zips, without them, are not served)
        name = f"{format}_{group or 'all'}.v2.zip"
        key = f"exports/{job['result_checksum']}/{name}"
        done = _stored(store, key, "application/zip",
                       f"{job_id}_{format}{'_' + group if group else ''}.zip")
        if done is not None:
            return done
        _failed_before(store, key, "the export")
        folder = settings.data_dir / "exports" / job["result_checksum"]   # the work

        def work(run_child):
            if store.exists(key):        # stored meanwhile (by another replica)
                return
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder, prefix=f".{name}.") as tmp, \
                    store.pinned(source) as path:
                tmp = Path(tmp)
                cmd = [sys.executable, "-m", "engine.viz.export", path, "--format", format,
                       "--out", str(tmp / "files")]
                if group is not None:
                    cmd += ["--only", group]
                with open(tmp / "out", "wb") as out, open(tmp / "err", "wb") as err:
                    code = run_child(cmd, stdout=out, stderr=err)
                if code != 0:
                    if code > 0:
                        msg = (tmp / "err").read_text(errors="replace").strip()[-2000:]
                        store.put_text(f"{key}.error",
                                       msg or f"engine.viz.export exited with {code}")
                    return
                part = tmp / name
                with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
                    for f in (tmp / "out").read_text().split():
                        z.write(tmp / "files" / f, f"{job_id}/{f}")
                store.store_output(part, key)

        state = renders().start(f"export:{job['result_checksum']}/{name}", "export", work)
        return _pending("export", job_id, group, state)

    @r.get("/movie.{ext}")
    def movie(job_id: str, ext: Literal["mp4", "gif"],
              stage: Literal["compress", "wet", "reference"] = "wet",
              sigma: float | None = Query(None, gt=0, le=1000,
                                          description="wetting stress [MPa]"),
              color_by: Literal["size", "speed", "omega"] = "size",
              force_chains: bool = False):
        """A movie of one snapshot series: 200 with the file once rendered (with object
        storage a 307 to a presigned GET of it), 202 with Retry-After while it renders
        (the first request starts the render)."""
        group = _group(stage, sigma)
        job, _, source = result_of(job_id, group)
        stem = f"{group}_{color_by}{'_chains' if force_chains else ''}"
        key = f"movies/{job['result_checksum']}/{stem}.{ext}"
        done = _stored(store, key, "video/mp4" if ext == "mp4" else "image/gif",
                       etag=f'"{job["result_checksum"]}-{stem}"')
        if done is not None:
            return done
        _failed_before(store, key, "rendering the movie")
        folder = settings.data_dir / "movies" / job["result_checksum"]    # the work
        out, error = folder / f"{stem}.{ext}", folder / f".{stem}.{ext}.error"

        def work(run_child):
            if store.exists(key):        # stored meanwhile (by another replica)
                return
            folder.mkdir(parents=True, exist_ok=True)
            with store.pinned(source) as path:
                cmd = [sys.executable, "-m", "engine.viz.movie", path, "--stage", stage,
                       "--out", str(out), "--color-by", color_by, "--error-file",
                       str(error)]
                if sigma is not None:
                    cmd += ["--sigma", repr(sigma)]
                if force_chains:
                    cmd.append("--force-chains")
                with open(folder / f"{stem}.{ext}.log", "ab") as log:
                    code = run_child(cmd, stdout=log, stderr=subprocess.STDOUT)
            if code == 0 and out.exists():
                store.store_output(out, key)
            elif code > 0:
                msg = (error.read_text() if error.exists() else
                       f"engine.viz.movie exited with {code} (see {stem}.{ext}.log)")
                error.unlink(missing_ok=True)
                store.put_text(f"{key}.error", msg)

        state = renders().start(f"movie:{job['result_checksum']}/{stem}.{ext}", "movie",
                                work)
        return _pending("movie", job_id, group, state)

    # HEAD answers as GET does; only GET is in the schema (one stable operation id)
    r.add_api_route("/movie.{ext}", movie, methods=["HEAD"], include_in_schema=False)
    r.add_api_route("/export", export_zip, methods=["HEAD"], include_in_schema=False)
    return r


def _pending(what, job_id, group, state):
    """202 with Retry-After: `state` rendering (started, by this request or another) or
    queued (waits for a free renderer: ask again)."""
    queued = state == QUEUED
    doing = ("waits for a free renderer" if queued else
             "is being rendered" if what == "movie" else "is being written")
    return JSONResponse(status_code=202, headers={"Retry-After": str(RETRY_AFTER_S)},
                        content={"state": "queued" if queued else "rendering", "job": job_id,
                                 "group": group, "detail": f"the {what} {doing}; ask again "
                                                           f"in {RETRY_AFTER_S} s"})
