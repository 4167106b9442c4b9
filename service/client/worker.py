"""The worker's side of the /v1/worker/ routes (service/routes/worker.py), over httpx.

A worker needs only the service's URL and WETDEM_WORKER_TOKEN. Every call returns the
decoded answer or raises `LeaseLost` (409, or 404: the job is not this lease's any more;
stop working on it) or `ServiceDown` (no answer, a 5xx or 429, any other refusal: log it
and try again later). Files are streamed from and to disk with their SHA-256.
"""

import hashlib
import json
import os
from pathlib import Path

import httpx

LEASE_HEADER = "x-wetdem-lease"
SHA_HEADER = "x-wetdem-sha256"
SUMMARY_HEADER = "x-wetdem-summary-bytes"
JOB_HEADER = "x-wetdem-job"
TIMEOUT = httpx.Timeout(30.0, connect=5.0)
BLOCK = 1 << 20


class LeaseLost(Exception):
    """The service says this lease is not the job's any more."""


class ServiceDown(Exception):
    """No usable answer now; try again later."""


def sha256_of(f):
    """SHA-256 of an open binary file from its start; leaves it at its start."""
    h = hashlib.sha256()
    f.seek(0)
    for block in iter(lambda: f.read(BLOCK), b""):
        h.update(block)
    f.seek(0)
    return h.hexdigest()


def _blocks(f, head=b""):
    if head:
        yield head
    for block in iter(lambda: f.read(BLOCK), b""):
        yield block


class WorkerClient:
    def __init__(self, url, token=None, worker="worker", engine=None, transport=None,
                 timeout=TIMEOUT):
        headers = {"user-agent": "wetdem-worker"}
        if token:
            headers["authorization"] = f"Bearer {token}"
        self.worker, self.engine = worker, engine
        self.http = httpx.Client(base_url=url.rstrip("/"), headers=headers,
                                 timeout=timeout, transport=transport)

    def close(self):
        self.http.close()

    # -- plumbing
    def _send(self, method, path, token=None, headers=None, **kw):
        h = dict(headers or {})
        if token is not None:
            h[LEASE_HEADER] = token
        try:
            resp = self.http.request(method, path, headers=h, **kw)
        except httpx.TransportError as exc:
            raise ServiceDown(f"{type(exc).__name__}: {exc}") from None
        return self._check(resp, token is not None)

    @staticmethod
    def _check(resp, fenced):
        if resp.status_code < 400:
            return resp
        try:
            detail = resp.json().get("detail")
        except (ValueError, AttributeError):
            detail = resp.text[:300]
        if fenced and resp.status_code in (404, 409):
            raise LeaseLost(str(detail))
        raise ServiceDown(f"HTTP {resp.status_code}: {detail}")

    def _json(self, method, path, token=None, **kw):
        resp = self._send(method, path, token, **kw)
        try:
            return resp.json()
        except ValueError:
            raise ServiceDown(f"the answer to {method} {path} is not JSON") from None

    # -- the protocol
    def claim(self):
        """{"job": {...} | None, "idle": why, "lease_seconds", "heartbeat_seconds"}."""
        return self._json("POST", "/v1/worker/claim",
                          json={"worker": self.worker, "engine": self.engine})

    def heartbeat(self, job_id, token, progress=None, phase=None, message=None,
                  events=()):
        body = {"worker": self.worker, "engine": self.engine, "progress": progress,
                "phase": phase, "message": message,
                "events": [{"event": e, "detail": d} for e, d in events]}
        return self._json("POST", f"/v1/worker/jobs/{job_id}/heartbeat", token, json=body)

    def put_checkpoint(self, job_id, token, path):
        """Upload the checkpoint file as it is now (the engine replaces it by rename, so
        the open file stays whole). Returns its SHA-256."""
        with open(path, "rb") as f:
            digest = sha256_of(f)
            size = os.fstat(f.fileno()).st_size
            self._send("PUT", f"/v1/worker/jobs/{job_id}/checkpoint", token,
                       headers={SHA_HEADER: digest, "content-length": str(size),
                                "content-type": "application/octet-stream"},
                       content=_blocks(f))
        return digest

    def get_checkpoint(self, job_id, token, dest):
        """Download the job's checkpoint to dest (via dest.tmp, its SHA-256 checked);
        returns the SHA-256, or None if the service has none."""
        dest = Path(dest)
        tmp = dest.with_name(dest.name + ".download")
        try:
            with self.http.stream("GET", f"/v1/worker/jobs/{job_id}/checkpoint",
                                  headers={LEASE_HEADER: token}) as resp:
                if resp.status_code == 404 and "no checkpoint" in resp.read().decode(
                        "utf-8", "replace"):
                    return None
                if resp.status_code >= 400:
                    resp.read()
                    self._check(resp, True)
                want = resp.headers.get(SHA_HEADER)
                h = hashlib.sha256()
                with open(tmp, "wb") as f:
                    for block in resp.iter_bytes(BLOCK):
                        f.write(block)
                        h.update(block)
            if h.hexdigest() != want:
                raise ServiceDown(f"the checkpoint download's SHA-256 {h.hexdigest()} is "
                                  f"not the service's {want}")
            os.replace(tmp, dest)
            return want
        except httpx.TransportError as exc:
            raise ServiceDown(f"{type(exc).__name__}: {exc}") from None
        finally:
            tmp.unlink(missing_ok=True)

    def finish(self, job_id, token, summary_json, path):
        """Upload the summary and the results file; returns the service's answer."""
        head = json.dumps(json.loads(summary_json)).encode()
        with open(path, "rb") as f:
            digest = sha256_of(f)
            size = os.fstat(f.fileno()).st_size
            return self._json(
                "POST", f"/v1/worker/jobs/{job_id}/finish", token,
                headers={SHA_HEADER: digest, SUMMARY_HEADER: str(len(head)),
                         "x-wetdem-worker": self.worker,
                         "content-length": str(len(head) + size),
                         "content-type": "application/octet-stream"},
                content=_blocks(f, head))

    def fail(self, job_id, token, error):
        return self._json("POST", f"/v1/worker/jobs/{job_id}/fail", token,
                          json={"worker": self.worker, "error": error[-100_000:]})

    def release(self, job_id, token, reason):
        return self._json("POST", f"/v1/worker/jobs/{job_id}/release", token,
                          json={"worker": self.worker, "reason": reason[:2000]})

    # -- the stage cache (worker/stages.py)
    def get_stage(self, key, job_id, token):
        """A stage state's bytes (SHA-256 checked), or None if the service has none."""
        try:
            resp = self.http.get(f"/v1/worker/stages/{key}",
                                 headers={LEASE_HEADER: token, JOB_HEADER: job_id})
        except httpx.TransportError as exc:
            raise ServiceDown(f"{type(exc).__name__}: {exc}") from None
        if resp.status_code == 404 and "no stage" in resp.text:
            return None
        self._check(resp, True)
        data = resp.content
        if hashlib.sha256(data).hexdigest() != resp.headers.get(SHA_HEADER):
            raise ServiceDown(f"stage {key}: the download's SHA-256 is not the service's")
        return data

    def put_stage(self, key, data, job_id, token):
        self._send("PUT", f"/v1/worker/stages/{key}", token,
                   headers={JOB_HEADER: job_id, SHA_HEADER: hashlib.sha256(data).hexdigest(),
                            "content-type": "application/octet-stream"},
                   content=bytes(data))

    def lease_stages(self, job_id, token, keys):
        """key → id of the job that computes it now, for the keys another job holds."""
        return self._json("POST", f"/v1/worker/jobs/{job_id}/stage-leases", token,
                          json={"keys": keys})["held"]
