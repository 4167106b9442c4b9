"""A small httpx client of the wetdem API (service/app.py), used by the command line and
by scripts (docs/scripting.md):

    with Client("http://127.0.0.1:8000") as c:
        s = c.submit_sweep("examples/sweep.toml")      # a TOML/JSON file, or a dict
        c.wait(s["id"])
        df = c.sweep_results(s["id"])                  # pandas, NaN where missing
        r = c.load(df.job_id[0])                       # engine.io.results.Results

Every method returns the decoded answer or raises: `Unreachable` (naming the URL) when no
service answers there, `BadURL` when the URL itself is unusable, `APIError` (with the
status and the service's `detail`) for any 4xx/5xx answer or an answer that is not what a
wetdem service sends. The scripting methods (wait, load, the DataFrames) are in
frames.py.
"""

import hashlib
import json
import os
import time
import uuid
from pathlib import Path
from urllib.parse import quote

import httpx

from .errors import (APIError, BadURL, ClientError, StillRendering,  # noqa: F401
                     Unreachable, loc_text)
from .frames import ScriptingMixin, read_file

TIMEOUT = httpx.Timeout(60.0, connect=5.0)  # plots are rendered on first request
# the connection dropped after the request may have been sent: safe to repeat with the
# same Idempotency-Key (a refused connection is not in this list: nothing was sent)
DROPPED = (httpx.RemoteProtocolError, httpx.ReadError, httpx.WriteError)


def kind_of(id_):
    """IDs carry their kind in the first letter: 'job', 'sweep' or None."""
    return {"j": "job", "s": "sweep"}.get(id_[:1])


class Client(ScriptingMixin):
    """The wetdem API at `url` (close it, or use it in a with block)."""

    def __init__(self, url, timeout=TIMEOUT, transport=None, token=None):
        """token: the service's API token (default WETDEM_API_TOKEN), sent as a bearer."""
        self.url = url.rstrip("/")
        token = token if token is not None else os.environ.get("WETDEM_API_TOKEN")
        headers = {"user-agent": "wetdem-cli"}
        if token:
            headers["authorization"] = f"Bearer {token}"
        try:
            self.http = httpx.Client(base_url=self.url, timeout=timeout,
                                     transport=transport, headers=headers)
        except (httpx.InvalidURL, httpx.UnsupportedProtocol, TypeError) as exc:
            raise BadURL(f"{url!r} is not a usable URL ({exc})") from None

    def __repr__(self):
        return f"Client({self.url!r})"

    def close(self):
        """Close the connections."""
        self.http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------ plumbing

    def _send(self, method, path, retry_dropped=False, **kw):
        try:
            try:
                resp = self.http.request(method, path, **kw)
            except DROPPED:
                if not retry_dropped:
                    raise
                resp = self.http.request(method, path, **kw)
        except (httpx.UnsupportedProtocol, httpx.InvalidURL) as exc:
            raise BadURL(f"{self.url!r} is not a usable URL ({exc})") from None
        except httpx.TransportError as exc:
            raise Unreachable(self.url, _reason(exc)) from None
        _check(resp)
        return resp

    def _json(self, method, path, **kw):
        resp = self._send(method, path, **kw)
        try:
            return resp.json()
        except ValueError:
            raise APIError(resp.status_code, f"the answer to {method} {path} is not JSON "
                                             f"(is {self.url} a wetdem service?)") from None

    # ------------------------------------------------------------ the API

    def health(self):
        """GET /healthz: the service's health and version."""
        return self._json("GET", "/healthz")

    def work_waiting(self, engine):
        """GET /v1/worker/queue (with the worker token): {"engine", "queued", "running",
        "verifications", "other_engines"} of engine identity `engine`."""
        return self._json("GET", "/v1/worker/queue", params={"engine": engine},
                          retry_dropped=True)

    def _submit(self, path, body, key):
        key = key or str(uuid.uuid4())
        return self._json("POST", path, json=body, headers={"Idempotency-Key": key},
                          retry_dropped=True)

    def submit_job(self, spec, priority=0, force=False, idempotency_key=None):
        """Submit one experiment (a spec dict, or a TOML/JSON spec file's path); returns
        the new job (reused_from set when the same spec already has results)."""
        if isinstance(spec, (str, Path)):
            spec = read_file(spec)
        return self._submit("/v1/jobs", {"spec": spec, "priority": priority, "force": force},
                            idempotency_key)

    def submit_sweep(self, body, idempotency_key=None, priority=None, force=None):
        """Submit a sweep: a dict (name, base, grid, zip, overrides, study, …) or the path
        of a TOML/JSON sweep file as `wetdem submit` takes it (name defaults to the file's
        stem). Returns the sweep with its job_ids. Resending with the same
        idempotency_key stores nothing twice."""
        if isinstance(body, (str, Path)):
            path = Path(body)
            body = read_file(path)
            body.setdefault("name", path.stem)
        else:
            body = dict(body)
        if priority is not None:
            body["priority"] = priority
        if force is not None:
            body["force"] = force
        return self._submit("/v1/sweeps", body, idempotency_key)

    def extend_sweep(self, sweep_id, grid=None, zip=None, priority=None, force=False,
                     idempotency_key=None):
        """Add values to a sweep's axes (grid={"specimen.seed": [6, 7]}, or zip tuples);
        the existing jobs stay, only new state points become jobs. Returns the sweep with
        the new job_ids and how many of them reused stored results."""
        body = {"force": force}
        if grid:
            body["grid"] = grid
        if zip:
            body["zip"] = zip
        if priority is not None:
            body["priority"] = priority
        return self._submit(f"/v1/sweeps/{sweep_id}/extend", body, idempotency_key)

    def jobs(self, state=None, sweep=None, limit=1000, where=None):
        """Jobs, newest first (of one state, of one sweep; `where`: "PATH=VALUE" texts
        or a {path: value} dict on the spec, all of which must match)."""
        params = {"limit": limit}
        if where:
            params["where"] = [f"{k}={json.dumps(v)}" for k, v in where.items()] \
                if isinstance(where, dict) else list(where)
        if state:
            params["state"] = state
        if sweep:
            params["sweep"] = sweep
        return self._json("GET", "/v1/jobs", params=params)

    def job(self, job_id):
        """A job with its spec and events."""
        return self._json("GET", f"/v1/jobs/{job_id}")

    def sweeps(self, limit=200):
        """The newest sweeps."""
        return self._json("GET", "/v1/sweeps", params={"limit": limit})

    def sweep(self, sweep_id):
        """A sweep: its counts, varied paths, study table and replicate dimensions."""
        return self._json("GET", f"/v1/sweeps/{sweep_id}")

    def add_schedule(self, body):
        """Add a schedule (name, cron, timezone, sweep)."""
        return self._json("POST", "/v1/schedules", json=body)

    def schedules(self):
        """Every schedule with its recent firings."""
        return self._json("GET", "/v1/schedules")

    def edit_schedule(self, schedule_id, changes):
        """Change a schedule's fields (a dict of the fields to change)."""
        return self._json("PATCH", f"/v1/schedules/{schedule_id}", json=changes)

    def remove_schedule(self, schedule_id):
        """Delete a schedule (its sweeps stay)."""
        self._send("DELETE", f"/v1/schedules/{schedule_id}")

    def get(self, id_):
        """A job or a sweep, by the kind its ID carries."""
        return self.sweep(id_) if kind_of(id_) == "sweep" else self.job(id_)

    def cancel_job(self, job_id):
        """Cancel a queued or running job."""
        return self._json("POST", f"/v1/jobs/{job_id}/cancel")

    def retry_job(self, job_id):
        """Run a failed, cancelled or suspect job again."""
        return self._json("POST", f"/v1/jobs/{job_id}/retry")

    def cancel_sweep(self, sweep_id):
        """Cancel a sweep's queued and running jobs."""
        return self._json("POST", f"/v1/sweeps/{sweep_id}/cancel")

    def results(self, job_id, kind="summary"):
        """A job's summary (a dict), or one part of its results (kind: e.g. "fabric",
        "gsd", "fractal", "wetting"; GET /v1/jobs/{id}/results/{kind})."""
        path = f"/v1/jobs/{job_id}/results"
        return self._json("GET", path if kind == "summary" else f"{path}/{kind}")

    def sweep_summary(self, sweep_id, fmt="json", aggregate=None):
        """The wide table of a sweep (one row per job, key@σv columns; null where a value
        is missing): a dict (json) or the CSV text; aggregate folds a varied path."""
        params = {"format": fmt}
        if aggregate:
            params["aggregate"] = aggregate
        path = f"/v1/sweeps/{sweep_id}/summary"
        if fmt == "csv":
            return self._send("GET", path, params=params).text
        return self._json("GET", path, params=params)

    def sweep_rows(self, sweep_id, aggregate=None):
        """The tidy rows of a sweep (one per job and wetting stress) as dicts; with
        aggregate (a varied path, e.g. "specimen.seed") folded over its replicates."""
        params = {"aggregate": aggregate} if aggregate else {}
        return self._json("GET", f"/v1/sweeps/{sweep_id}/results", params=params)

    def sweep_results_csv(self, sweep_id, aggregate=None):
        """The tidy rows (or their aggregate) as CSV text (empty where missing)."""
        params = {"format": "csv", **({"aggregate": aggregate} if aggregate else {})}
        return self._send("GET", f"/v1/sweeps/{sweep_id}/results", params=params).text

    def sweep_plot_index(self, sweep_id):
        """{"plots": every figure's name, "main": those the sweep page shows at once}."""
        return self._json("GET", f"/v1/sweeps/{sweep_id}/plots")

    def sweep_plot_names(self, sweep_id):
        """The names of a sweep's figures (trend_<metric>, compression_overlay, map_…)."""
        return self._json("GET", f"/v1/sweeps/{sweep_id}/plots")["plots"]

    def sweep_plot(self, sweep_id, name, fmt="png", x=None, by=None, **style):
        """The bytes of one sweep figure (png, svg or pdf); x: its abscissa
        (sigma_v_mpa or a varied path), by: the path whose values colour the lines;
        style: width, height [in], dpi, style (default, paper, talk, grayscale)."""
        params = {k: v for k, v in (("x", x), ("by", by), *style.items()) if v is not None}
        return self._send("GET", f"/v1/sweeps/{sweep_id}/plots/{quote(name)}.{fmt}",
                          params=params).content

    def wetting(self, job_id):
        """Per wetting stress, the series of checks while wetting (GET …/results/wetting)."""
        return self._json("GET", f"/v1/jobs/{job_id}/results/wetting")["wetting"]

    def plot_names(self, job_id):
        """The names of a job's figures."""
        return self._json("GET", f"/v1/jobs/{job_id}/plots")["plots"]

    def plot(self, job_id, name, fmt="png", **style):
        """The bytes of one plot (png, svg or pdf); style: width, height [in], dpi,
        style (default, paper, talk, grayscale)."""
        params = {k: v for k, v in style.items() if v is not None}
        return self._send("GET", f"/v1/jobs/{job_id}/plots/{quote(name)}.{fmt}",
                          params=params).content

    def export(self, job_id, format="vtk", stage=None, sigma=None, timeout=3600.0,
               on_wait=None):
        """The zip (bytes) of a job's states and snapshots for ParaView (vtk) or OVITO
        (lammps-dump), one series with stage (and sigma for wet). The service writes it
        in the background: this asks again after each 202's Retry-After, calling
        on_wait(answer) each time, for up to `timeout` s (then StillRendering)."""
        params = {"format": format}
        if stage is not None:
            params["stage"] = stage
        if sigma is not None:
            params["sigma"] = sigma
        return self._rendered(f"/v1/jobs/{job_id}/export", params, timeout, on_wait)

    def movie(self, job_id, ext="mp4", stage="wet", sigma=None, color_by="size",
              force_chains=False, timeout=3600.0, on_wait=None):
        """The bytes of a movie of one snapshot series (mp4 or gif), waiting for the
        service's render as export does."""
        params = {"stage": stage, "color_by": color_by,
                  "force_chains": str(bool(force_chains)).lower()}
        if sigma is not None:
            params["sigma"] = sigma
        return self._rendered(f"/v1/jobs/{job_id}/movie.{ext}", params, timeout, on_wait)

    def _rendered(self, path, params, timeout, on_wait):
        deadline = time.monotonic() + timeout
        while True:
            # object storage answers a stored output as a 307 to a presigned GET
            resp = self._send("GET", path, params=params, follow_redirects=True)
            if resp.status_code == 200:
                return resp.content
            if resp.status_code != 202:
                raise APIError(resp.status_code, f"unexpected answer to GET {path}")
            try:
                answer = resp.json()
            except ValueError:
                answer = {}
            if time.monotonic() >= deadline:
                raise StillRendering(f"{path} was still {answer.get('state', 'rendering')} "
                                     f"after {timeout:g} s")
            if on_wait is not None:
                on_wait(answer)
            time.sleep(min(_retry_after(resp), max(deadline - time.monotonic(), 0.05)))

    def download(self, job_id, out, on_chunk=None, expect_sha256=None):
        """Stream the job's HDF5 file to `out`: written as out.tmp, checked against
        `expect_sha256` if given, then renamed. Returns (path, sha256 hex, bytes).
        `on_chunk(n, total)` reports progress."""
        out = Path(out)
        tmp = out.with_name(out.name + ".tmp")
        h = hashlib.sha256()
        written = 0
        try:
            # follow_redirects: object storage answers a 307 to a presigned GET (httpx
            # drops the Authorization header for another origin)
            with self.http.stream("GET", f"/v1/jobs/{job_id}/hdf5",
                                  follow_redirects=True) as resp:
                if resp.status_code >= 400:
                    resp.read()
                    _check(resp)
                total = int(resp.headers.get("content-length") or 0) or None
                out.parent.mkdir(parents=True, exist_ok=True)
                with open(tmp, "wb") as f:
                    for block in resp.iter_bytes(1 << 20):
                        f.write(block)
                        h.update(block)
                        written += len(block)
                        if on_chunk:
                            on_chunk(len(block), total)
                    f.flush()
                    os.fsync(f.fileno())
            if total is not None and written != total:
                raise APIError(resp.status_code, f"the download ended after {written} of "
                                                 f"{total} bytes")
            if expect_sha256 and h.hexdigest() != expect_sha256:
                raise APIError(resp.status_code, f"the download's sha256 {h.hexdigest()} "
                                                 f"is not the job's {expect_sha256}")
            os.replace(tmp, out)
        except (httpx.UnsupportedProtocol, httpx.InvalidURL) as exc:
            tmp.unlink(missing_ok=True)
            raise BadURL(f"{self.url!r} is not a usable URL ({exc})") from None
        except httpx.TransportError as exc:
            tmp.unlink(missing_ok=True)
            raise Unreachable(self.url, _reason(exc)) from None
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return out, h.hexdigest(), written


def _check(resp):
    if resp.status_code < 400:
        return
    try:
        detail = resp.json()["detail"]
    except (ValueError, KeyError, TypeError):
        base = f"{resp.request.url.scheme}://{resp.request.url.netloc.decode()}"
        detail = (f"{resp.reason_phrase or 'error'} for {resp.request.url.path} (not an "
                  f"answer of the wetdem API: is {base} a wetdem service?)")
    raise APIError(resp.status_code, detail)


def _retry_after(resp, default=2.0):
    """The seconds of a Retry-After header, within [0.1, 60]."""
    try:
        wait = float(resp.headers.get("retry-after", default))
    except ValueError:
        wait = default
    return min(max(wait, 0.1), 60.0) if wait == wait else default


def _reason(exc):
    text = str(exc) or type(exc).__name__
    if isinstance(exc, httpx.ConnectError):
        return f"connection failed ({text})"
    if isinstance(exc, httpx.TimeoutException):
        return f"timed out ({type(exc).__name__})"
    return text
