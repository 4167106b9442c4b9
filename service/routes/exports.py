"""/v1/jobs/{id}/export (ParaView/OVITO files as a zip) and /v1/jobs/{id}/movie.{mp4|gif}.

Both are cached by the result's checksum under the data directory (`exports/`,
`movies/`), so a result is exported or rendered once, and both run in child processes:
an export is `python -m engine.export …`, which the request waits for (the serving
process only zips its files). A movie is rendered outside the
request-serving process: the first request starts `python -m engine.movie …` in the
background and answers 202 with Retry-After; later requests answer 202 while it renders
and 200 with the file once it is there (at most WETDEM_MAX_RENDERS renders run at once;
further movies wait, 202 too). A `.rendering` marker (created exclusively, with
the renderer's pid) keeps several requests, or several service processes, from starting
the same render twice; a renderer that died without a movie is started again.
"""

import json
import os
import subprocess
import sys
import tempfile
import threading
import zipfile
from pathlib import Path
from typing import Literal

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import FileResponse, JSONResponse

from ..models import JobState
from ..reads import get_job_or_404, result_file
from .common import db_of, unprocessable

RETRY_AFTER_S = 2
EXPORT_TIMEOUT_S = 3600


def _group(stage, sigma):
    from engine import snapshots

    if stage is None:
        if sigma is not None:
            raise unprocessable([(["query", "stage"], "sigma needs a stage (wet)")])
        return None
    try:
        return snapshots.resolve(stage, sigma)
    except ValueError as exc:
        field = "sigma" if "sigma" in str(exc) else "stage"
        raise unprocessable([(["query", field], str(exc))]) from None


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie has finished
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


def router(app, settings):
    r = APIRouter(prefix="/v1/jobs/{job_id}", tags=["exports"])
    exports_dir = settings.data_dir / "exports"
    movies_dir = settings.data_dir / "movies"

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
            from engine import snapshots

            have = snapshots.groups(path)
            if group not in have:
                listed = ", ".join(have) or "none: run it with [output] snapshot_every_checks"
                raise HTTPException(404, f"job {job_id} has no snapshots {group!r} "
                                         f"(it has: {listed})")
        return job, path

    @r.get("/export")
    def export_zip(job_id: str, format: Literal["vtk", "lammps-dump"] = "vtk",
                   stage: Literal["compress", "wet", "reference"] | None = None,
                   sigma: float | None = Query(None, gt=0, le=1000,
                                               description="wetting stress [MPa]")):
        """The job's states and snapshots as ParaView (.vtp + .pvd) or LAMMPS dump files,
        zipped; `stage` (and `sigma` for wet) limits it to one snapshot series."""
        group = _group(stage, sigma)
        job, path = result_of(job_id, group)
        name = f"{format}_{group or 'all'}.zip"
        cache = exports_dir / job["result_checksum"] / name
        if not cache.exists():
            cache.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=cache.parent) as tmp:
                # in a child process: this one only waits (and zips), so it keeps serving
                cmd = [sys.executable, "-m", "engine.export", str(path), "--format", format,
                       "--out", str(Path(tmp) / "files")]
                if group is not None:
                    cmd += ["--only", group]
                done = subprocess.run(cmd, capture_output=True, text=True,
                                      stdin=subprocess.DEVNULL, timeout=EXPORT_TIMEOUT_S)
                if done.returncode != 0:
                    raise HTTPException(500, f"the export failed: {done.stderr.strip()}")
                files = done.stdout.split()
                part = Path(tmp) / name
                with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
                    for f in files:
                        z.write(Path(tmp) / "files" / f, f"{job_id}/{f}")
                os.replace(part, cache)
        return FileResponse(cache, media_type="application/zip",
                            filename=f"{job_id}_{format}{'_' + group if group else ''}.zip")

    @r.get("/movie.{ext}")
    def movie(job_id: str, ext: Literal["mp4", "gif"],
              stage: Literal["compress", "wet", "reference"] = "wet",
              sigma: float | None = Query(None, gt=0, le=1000,
                                          description="wetting stress [MPa]"),
              color_by: Literal["size", "speed", "omega"] = "size",
              force_chains: bool = False):
        """A movie of one snapshot series: 200 with the file once rendered, 202 with
        Retry-After while it renders (the first request starts the render)."""
        group = _group(stage, sigma)
        job, path = result_of(job_id, group)
        stem = f"{group}_{color_by}{'_chains' if force_chains else ''}"
        folder = movies_dir / job["result_checksum"]
        out = folder / f"{stem}.{ext}"

        def done():
            return FileResponse(out, media_type="video/mp4" if ext == "mp4" else "image/gif",
                                headers={"ETag": f'"{job["result_checksum"]}-{stem}"'})

        if out.exists():
            return done()
        folder.mkdir(parents=True, exist_ok=True)
        marker, error = folder / f"{stem}.{ext}.rendering", folder / f"{stem}.{ext}.error"
        if error.exists():
            msg = error.read_text()
            error.unlink(missing_ok=True)   # the next request tries again
            marker.unlink(missing_ok=True)
            raise HTTPException(500, f"rendering the movie failed: {msg}")
        if marker.exists():
            try:
                pid = int(json.loads(marker.read_text())["pid"])
            except (ValueError, KeyError, OSError):
                pid = None
            if pid is not None and _alive(pid):
                return _rendering(job_id, group)
            if out.exists():
                return done()
            marker.unlink(missing_ok=True)  # the renderer died without a movie
        if _renders(movies_dir) >= settings.max_renders:
            return _rendering(job_id, group, queued=True)
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:           # another request started it just now
            return _rendering(job_id, group)
        cmd = [sys.executable, "-m", "engine.movie", str(path), "--stage", stage,
               "--out", str(out), "--color-by", color_by, "--error-file", str(error)]
        if sigma is not None:
            cmd += ["--sigma", repr(sigma)]
        if force_chains:
            cmd.append("--force-chains")
        log = open(folder / f"{stem}.{ext}.log", "ab")
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
        log.close()
        with os.fdopen(fd, "w") as f:
            json.dump({"pid": proc.pid}, f)
        threading.Thread(target=proc.wait, name=f"movie-{proc.pid}", daemon=True).start()
        return _rendering(job_id, group)

    # HEAD answers as GET does; only GET is in the schema (one stable operation id)
    r.add_api_route("/movie.{ext}", movie, methods=["HEAD"], include_in_schema=False)
    return r


def _renders(movies_dir):
    """Movie renders running now (live .rendering markers of movies not yet written)."""
    n = 0
    for m in movies_dir.glob("*/*.rendering"):
        if m.with_suffix("").exists():   # written: the renderer is only exiting
            m.unlink(missing_ok=True)
            continue
        try:
            n += _alive(int(json.loads(m.read_text())["pid"]))
        except (ValueError, KeyError, OSError):
            continue
    return n


def _rendering(job_id, group, queued=False):
    what = "waits for a free renderer" if queued else "is being rendered"
    return JSONResponse(status_code=202, headers={"Retry-After": str(RETRY_AFTER_S)},
                        content={"state": "queued" if queued else "rendering", "job": job_id,
                                 "group": group, "detail": f"the movie {what}; ask again "
                                                           f"in {RETRY_AFTER_S} s"})

