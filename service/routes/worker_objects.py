"""The worker routes' side of object storage (service/storage/s3.py): the upload grant
(`POST /v1/worker/jobs/{id}/upload-url`, only to the lease holder: a presigned POST with
a content-length-range policy up to WETDEM_MAX_UPLOAD_BYTES, or {"method": "stream"}
when the service keeps files in its data directory and the worker streams them through
the upload routes as before), the check of an uploaded object (a streamed read: its size,
its SHA-256 against the one the worker declared; refused objects are deleted) and its
placement under its recorded key once the lease still holds.

An upload lives at `uploads/<job>/<what>-<nonce>` until the service has checked it and
copied it to `results/<job>.h5` or `checkpoints/<job>.ckpt`; it is deleted then, or when
refused.
"""

import os
import re
import secrets

from fastapi import APIRouter, Header, HTTPException
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from .. import storage
from ..http.uploads import SHA_HEADER, check_sha, temp_beside

OBJECT_HEADER = "x-wetdem-object"
LEASE_HEADER = "x-wetdem-lease"     # as service/routes/worker.py
NONCE_RE = re.compile(r"^[0-9a-f]{32}$")


class UploadUrlIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    what: str = Field(..., pattern="^(results|checkpoint)$")
    sha256: str = Field(..., pattern="^[0-9a-f]{64}$")
    bytes: int = Field(..., ge=1)


def upload_key(job_id, what, nonce):
    return f"uploads/{job_id}/{what}-{nonce}"


def refused(status, what, msg):
    return HTTPException(status, [{"loc": ["header", OBJECT_HEADER], "type": "value_error",
                                   "msg": f"the uploaded {what} object is refused: {msg}"}])


class Objects:
    """The uploaded objects of the worker routes (one per service process)."""

    def __init__(self, settings):
        self.settings = settings
        self.store = storage.of(settings)

    @property
    def presigned(self):
        return self.store.presigned

    def grant(self, job_id, body):
        if body.bytes > self.settings.max_upload_bytes:
            raise HTTPException(413, f"{body.bytes} bytes are over the limit of "
                                     f"{self.settings.max_upload_bytes} bytes "
                                     f"(WETDEM_MAX_UPLOAD_BYTES)")
        if not self.presigned:
            return {"method": "stream"}
        nonce = secrets.token_hex(16)
        post = self.store.presign_post(upload_key(job_id, body.what, nonce),
                                       self.settings.max_upload_bytes)
        return {"method": "post", "url": post["url"], "fields": post["fields"],
                "object": nonce, "max_bytes": self.settings.max_upload_bytes}

    def key_of(self, job_id, what, nonce):
        if not NONCE_RE.match(nonce or ""):
            raise refused(422, what, "X-Wetdem-Object is the 32 hex digits of the grant's "
                                     "\"object\"")
        return upload_key(job_id, what, nonce)

    async def arrived(self, key, what, sha256, dest):
        """The checked local copy (a temporary file beside `dest`) of the uploaded object
        `key`: a 413 past WETDEM_MAX_UPLOAD_BYTES, a 422 without the object or when its
        SHA-256 is not `sha256`; a refused object is deleted."""
        from ..storage.s3 import TooLarge

        tmp = temp_beside(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        try:
            got, _ = await run_in_threadpool(self.store.read_to, key, tmp,
                                             self.settings.max_upload_bytes)
        except FileNotFoundError:
            raise refused(422, what, "nothing was uploaded under this grant") from None
        except TooLarge as exc:
            await self.drop(key)
            raise refused(413, what, str(exc)) from None
        if got != sha256:
            tmp.unlink(missing_ok=True)
            await self.drop(key)
            raise HTTPException(422, [{"loc": ["header", SHA_HEADER], "type": "value_error",
                                       "msg": f"the uploaded {what} object's SHA-256 is "
                                              f"{got}, not the one sent; it is deleted"}])
        return tmp

    async def drop(self, key):
        if key is not None:
            await run_in_threadpool(self.store.delete, key)

    def place(self, tmp, rel, sha256, key=None):
        """The checked file `tmp` becomes the file of `rel` (call under the job row's
        lock, as the local os.replace): in the data directory, or in object storage (the
        upload copied, or the streamed file put) with the local copy kept."""
        if self.presigned:
            if key is not None:
                self.store.copy(key, rel, sha256)
            else:
                self.store.put_file(tmp, rel, sha256)
        os.replace(tmp, self.store.local_path(rel))


def router(objects, before_body):
    r = APIRouter(prefix="/v1/worker", tags=["worker"])

    @r.post("/jobs/{job_id}/upload-url")
    async def upload_url(job_id: str, body: UploadUrlIn,
                         lease: str = Header(..., alias=LEASE_HEADER)):
        """Where the lease holder uploads a results file or a checkpoint: a presigned POST
        (then finish, or PUT the checkpoint, with X-Wetdem-Object and no file), or
        {"method": "stream"}: stream it to the upload routes."""
        check_sha(body.sha256, "sha256")
        await run_in_threadpool(before_body, job_id, lease)
        return objects.grant(job_id, body)

    return r
