"""The worker's side of the /v1/worker/ routes (service/routes/worker.py), over httpx.

A worker needs only the service's URL and WETDEM_WORKER_TOKEN. Every call returns the
decoded answer or raises `LeaseLost` (409, or 404: the job is not this lease's any more;
stop working on it), `Refused` (413 or 422: the request itself is refused, sending it
again cannot help) or `ServiceDown` (no answer, a 5xx, any other refusal: log it and
try again later). A 429 (too many uploads at once) is waited out as its Retry-After
says, for up to `busy_wait_s` in all, then raised as `Busy` (a ServiceDown that says
when to send again). Files are streamed from and to disk with their SHA-256; a
downloaded checkpoint passes the HDF5 gate (engine.io.h5gate) before it is used. When
the service keeps files in object storage, uploads and downloads go there by the
presigned POSTs and GETs it grants (service/client/objects.py); the service reads and
checks an upload before it records it.
"""

import hashlib
import json
import os
import secrets
import time
from pathlib import Path

import httpx

from .objects import post_file, stream_get, tls_context

LEASE_HEADER = "x-wetdem-lease"
SHA_HEADER = "x-wetdem-sha256"
SUMMARY_HEADER = "x-wetdem-summary-bytes"
JOB_HEADER = "x-wetdem-job"
OBJECT_HEADER = "x-wetdem-object"
TIMEOUT = httpx.Timeout(30.0, connect=5.0)
CLAIM_WAIT_S = 10.0   # a long-running worker's long-poll (the service may cap it lower)
BLOCK = 1 << 20


class LeaseLost(Exception):
    """The service says this lease is not the job's any more."""


class ServiceDown(Exception):
    """No usable answer now; try again later."""


class Refused(ServiceDown):
    """413 or 422: the service refuses the request itself (too large, or its body or
    file breaks the contract); the same request will be refused again."""

    def __init__(self, message, status):
        super().__init__(message)
        self.status = status


class Busy(ServiceDown):
    """429: the service takes no more uploads of this token now; send again after
    `retry_after` seconds (not a failure)."""

    def __init__(self, message, retry_after):
        super().__init__(message)
        self.retry_after = retry_after


class UnsafeCheckpoint(ValueError):
    """The service's checkpoint is refused by the HDF5 gate; it was set aside."""


def retry_after(resp, default=1.0, cap=60.0):
    try:
        return min(cap, max(0.0, float(resp.headers.get("retry-after", default))))
    except ValueError:
        return default


def sha256_of(f):
    """SHA-256 of an open binary file from its start; leaves it at its start."""
    h = hashlib.sha256()
    f.seek(0)
    for block in iter(lambda: f.read(BLOCK), b""):
        h.update(block)
    f.seek(0)
    return h.hexdigest()


def _rewound(f):
    f.seek(0)
    return f


def _gate(tmp, dest, max_dataset_bytes, max_total_bytes):
    """The HDF5 gate on a downloaded file; a refused one is set aside as <dest>.unsafe.
    A file HDF5 cannot open at all (garbage, empty, truncated) goes on: the engine sets
    it aside as unreadable (`checkpoint_corrupt`) and starts over."""
    import h5py

    from engine.io.h5gate import UnsafeHDF5, check

    try:
        h5py.File(tmp, "r").close()
    except OSError:
        return
    try:
        check(tmp, max_dataset_bytes=max_dataset_bytes, max_total_bytes=max_total_bytes)
    except UnsafeHDF5 as exc:
        aside = Path(f"{dest}.unsafe")
        os.replace(tmp, aside)
        raise UnsafeCheckpoint(f"the service's checkpoint is refused by the HDF5 gate "
                               f"({exc}); set aside as {aside}") from None


def _save(resp, tmp):
    h = hashlib.sha256()
    with open(tmp, "wb") as f:
        for block in resp.iter_bytes(BLOCK):
            f.write(block)
            h.update(block)
    return h


def _blocks(f, head=b""):
    if head:
        yield head
    for block in iter(lambda: f.read(BLOCK), b""):
        yield block


class WorkerClient:
    def __init__(self, url, token=None, worker="worker", engine=None, transport=None,
                 timeout=TIMEOUT, busy_wait_s=30.0):
        """busy_wait_s: how long in all a call waits out 429s before it raises Busy (0
        for a caller that must not block, as the supervisor, which heartbeats)."""
        headers = {"user-agent": "wetdem-worker"}
        if token:
            headers["authorization"] = f"Bearer {token}"
        self.worker, self.engine = worker, engine
        self.busy_wait_s = busy_wait_s
        self.claim_key = None    # the key of a claim not answered yet: sent again
        self.streams = False     # the service said: stream uploads to it (no grants)
        self.http = httpx.Client(base_url=url.rstrip("/"), headers=headers,
                                 timeout=timeout, transport=transport, verify=tls_context())

    def close(self):
        self.http.close()

    # -- plumbing
    def _send(self, method, path, token=None, headers=None, body=None, **kw):
        """body: a function giving the request's content anew for each attempt."""
        h = dict(headers or {})
        if token is not None:
            h[LEASE_HEADER] = token
        waited = 0.0
        while True:
            if body is not None:
                kw["content"] = body()
            try:
                resp = self.http.request(method, path, headers=h, **kw)
            except httpx.TransportError as exc:
                raise ServiceDown(f"{type(exc).__name__}: {exc}") from None
            try:
                return self._check(resp, token is not None)
            except Busy as exc:
                if waited + exc.retry_after > self.busy_wait_s:
                    raise
                time.sleep(exc.retry_after)
                waited += exc.retry_after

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
        if resp.status_code in (413, 422):
            raise Refused(f"HTTP {resp.status_code}: {detail}", resp.status_code)
        if resp.status_code == 429:
            raise Busy(f"HTTP 429: {detail}", retry_after(resp))
        raise ServiceDown(f"HTTP {resp.status_code}: {detail}")

    def _json(self, method, path, token=None, **kw):
        resp = self._send(method, path, token, **kw)
        try:
            return resp.json()
        except ValueError:
            raise ServiceDown(f"the answer to {method} {path} is not JSON") from None

    # -- the protocol
    def claim(self, wait_s=0.0, long_poll=False):
        """{"job": {...} | None, "idle": why, "lease_seconds", "heartbeat_seconds"}.
        wait_s: a long-poll, the service answers when a job came or after that long
        (long_poll: CLAIM_WAIT_S). A claim that got no answer is sent again with the
        same Idempotency-Key by the next call, which then gets the same job."""
        wait_s = CLAIM_WAIT_S if long_poll else float(wait_s)
        body = {"worker": self.worker, "engine": self.engine}
        if wait_s > 0:
            body["wait_s"] = wait_s
        self.claim_key = self.claim_key or secrets.token_hex(16)
        answer = self._json("POST", "/v1/worker/claim", json=body,
                            headers={"Idempotency-Key": self.claim_key},
                            timeout=httpx.Timeout(TIMEOUT.read + wait_s, connect=5.0))
        self.claim_key = None
        return answer

    def heartbeat(self, job_id, token, progress=None, phase=None, message=None,
                  events=()):
        body = {"worker": self.worker, "engine": self.engine, "progress": progress,
                "phase": phase, "message": message,
                "events": [{"event": e, "detail": d} for e, d in events]}
        return self._json("POST", f"/v1/worker/jobs/{job_id}/heartbeat", token, json=body)

    def _object(self, job_id, token, what, f, digest, size):
        """The grant's object name once `f` is uploaded by a presigned POST, or None when
        the service takes uploads streamed to it (remembered)."""
        if self.streams:
            return None
        try:
            grant = self._json("POST", f"/v1/worker/jobs/{job_id}/upload-url", token,
                               json={"what": what, "sha256": digest, "bytes": size})
        except LeaseLost as exc:
            if str(exc) != "Not Found":     # a service without the route: it streams
                raise
            grant = {"method": "stream"}
        if grant.get("method") != "post":
            self.streams = True
            return None
        try:
            bad = post_file(grant, _rewound(f), f"{what}-{job_id}")
        except httpx.TransportError as exc:
            raise ServiceDown(f"object storage: {type(exc).__name__}: {exc}") from None
        if bad is not None and bad[0] == 400:     # the policy (too large, say)
            raise Refused(f"object storage refused the {what} upload: HTTP 400: "
                          f"{bad[1]}", 400)
        if bad is not None:     # an expired grant, storage down: again later
            raise ServiceDown(f"object storage: HTTP {bad[0]}: {bad[1]}")
        return grant["object"]

    def put_checkpoint(self, job_id, token, path):
        """Upload the checkpoint file as it is now (the engine replaces it by rename, so
        the open file stays whole). Returns its SHA-256."""
        with open(path, "rb") as f:
            digest = sha256_of(f)
            size = os.fstat(f.fileno()).st_size
            obj = self._object(job_id, token, "checkpoint", f, digest, size)
            if obj is not None:
                self._send("PUT", f"/v1/worker/jobs/{job_id}/checkpoint", token,
                           headers={SHA_HEADER: digest, OBJECT_HEADER: obj},
                           content=b"")
                return digest
            self._send("PUT", f"/v1/worker/jobs/{job_id}/checkpoint", token,
                       headers={SHA_HEADER: digest, "content-length": str(size),
                                "content-type": "application/octet-stream"},
                       body=lambda: _blocks(_rewound(f)))
        return digest

    def get_checkpoint(self, job_id, token, dest, max_dataset_bytes=None,
                       max_total_bytes=None):
        """Download the job's checkpoint to dest (via dest.tmp, its SHA-256 checked, then
        the HDF5 gate with these limits); returns the SHA-256, or None if the service has
        none. UnsafeCheckpoint if the gate refuses it: it is moved to `<dest>.unsafe`
        and dest is not written."""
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
                if resp.status_code == 307:    # a presigned GET of object storage
                    with stream_get(resp.headers["location"]) as got:
                        if got.status_code != 200:
                            raise ServiceDown(f"object storage: HTTP {got.status_code} "
                                              f"on the checkpoint download")
                        h = _save(got, tmp)
                else:
                    h = _save(resp, tmp)
            if h.hexdigest() != want:
                raise ServiceDown(f"the checkpoint download's SHA-256 {h.hexdigest()} is "
                                  f"not the service's {want}")
            _gate(tmp, dest, max_dataset_bytes, max_total_bytes)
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
            obj = self._object(job_id, token, "results", f, digest, size)
            if obj is not None:
                return self._json(
                    "POST", f"/v1/worker/jobs/{job_id}/finish", token,
                    headers={SHA_HEADER: digest, SUMMARY_HEADER: str(len(head)),
                             OBJECT_HEADER: obj, "x-wetdem-worker": self.worker,
                             "content-type": "application/octet-stream"},
                    content=head)
            return self._json(
                "POST", f"/v1/worker/jobs/{job_id}/finish", token,
                headers={SHA_HEADER: digest, SUMMARY_HEADER: str(len(head)),
                         "x-wetdem-worker": self.worker,
                         "content-length": str(len(head) + size),
                         "content-type": "application/octet-stream"},
                body=lambda: _blocks(_rewound(f), head))

    def fail(self, job_id, token, error, retry=False):
        """retry: the failure is not the job's (its process was killed): queue it again,
        the attempt counted, while attempts remain. Answers {"state": "failed" |
        "queued"}."""
        body = {"worker": self.worker, "error": error[-100_000:]}
        if retry:
            body["retry"] = True
        return self._json("POST", f"/v1/worker/jobs/{job_id}/fail", token, json=body)

    def release(self, job_id, token, reason, wait_for_stage=None):
        """Give the job back; with wait_for_stage (a key another job computes), it waits
        queued for that stage."""
        body = {"worker": self.worker, "reason": reason[:2000]}
        if wait_for_stage is not None:
            body["wait_for_stage"] = wait_for_stage
        return self._json("POST", f"/v1/worker/jobs/{job_id}/release", token, json=body)

    # -- the stage cache (worker/stages.py)
    def get_stage(self, key, job_id, token):
        """A stage state's bytes (SHA-256 checked), or None if the service has none."""
        try:
            resp = self._send("GET", f"/v1/worker/stages/{key}", token,
                              headers={JOB_HEADER: job_id})
        except LeaseLost as exc:
            if "no stage" in str(exc):
                return None
            raise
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
