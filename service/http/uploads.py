"""Files that workers upload (results, checkpoints, stage states): streamed to a
temporary file beside their place, counted against WETDEM_MAX_UPLOAD_BYTES as they
arrive, their SHA-256 compared with the one the worker sent; never held whole in memory.
Also: at most WETDEM_MAX_CONCURRENT_UPLOADS at once per worker token (`UploadSlots`),
the HDF5 gate on an arrived file (`check_hdf5`), and the removal of the temporary files
a stopped service left (`remove_stale_temps`).
"""

import asyncio
import hashlib
import os
import re
import secrets
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from fastapi import HTTPException

SHA_HEADER = "x-wetdem-sha256"
SHA_RE = re.compile(r"^[0-9a-f]{64}$")
TEMP_RE = re.compile(r"^\..+\.[0-9a-f]{8}\.tmp$")   # temp_beside's names
RETRY_AFTER_S = 1
WRITE_BLOCK = 1 << 20   # bytes gathered per write on the worker thread
STALE_TEMP_S = 60.0   # a temporary file untouched this long belongs to no live upload


def check_sha(value, where=SHA_HEADER):
    if value is None or not SHA_RE.match(value):
        raise HTTPException(422, [{"loc": ["header", where], "type": "value_error",
                                   "msg": "the SHA-256 of the body: 64 lowercase hex "
                                          "digits"}])
    return value


def temp_beside(dest: Path) -> Path:
    return dest.with_name(f".{dest.name}.{secrets.token_hex(4)}.tmp")


def remove_stale_temps(dirs, older_than_s=STALE_TEMP_S, now=None):
    """Remove the temporary upload files (temp_beside's names) not written to for
    `older_than_s` in `dirs` (a stopped service's; a live upload of another service
    process on the same directory keeps writing to its own); returns how many."""
    now = time.time() if now is None else now
    removed = 0
    for d in dirs:
        try:
            entries = list(os.scandir(d))
        except OSError:
            continue
        for e in entries:
            if not TEMP_RE.match(e.name):
                continue
            try:
                if e.is_file(follow_symlinks=False) and \
                        now - e.stat(follow_symlinks=False).st_mtime >= older_than_s:
                    os.unlink(e.path)
                    removed += 1
            except OSError:
                pass
    return removed


class UploadSlots:
    """At most `limit` uploads at once per worker token, in this service process: over
    it a 429 with Retry-After (the workers wait and send again)."""

    def __init__(self, limit, retry_after=RETRY_AFTER_S):
        self.limit, self.retry_after = limit, retry_after
        self.busy, self.lock = {}, threading.Lock()

    @staticmethod
    def key(request):
        """Who uploads: the credential the request carries (hashed), "" without one."""
        cred = request.headers.get("authorization", "")
        return hashlib.sha256(cred.encode("utf-8", "replace")).hexdigest() if cred else ""

    @contextmanager
    def hold(self, request):
        key = self.key(request)
        with self.lock:
            n = self.busy.get(key, 0)
            if n >= self.limit:
                raise HTTPException(429, f"{n} uploads of this worker token are streaming "
                                         f"now, the limit (WETDEM_MAX_CONCURRENT_UPLOADS); "
                                         f"send again in {self.retry_after} s",
                                    headers={"Retry-After": str(self.retry_after),
                                             "Connection": "close"})
            self.busy[key] = n + 1
        try:
            yield
        finally:
            with self.lock:
                self.busy[key] -= 1
                if not self.busy[key]:
                    del self.busy[key]


def check_hdf5(path, what, settings):
    """422 naming the HDF5 object and the reason unless the gate (engine.io.h5gate) passes
    the file at `path`: no external storage, external or soft links, virtual datasets;
    no dataset declared over WETDEM_MAX_DATASET_BYTES, nor all of them over
    WETDEM_MAX_UPLOAD_BYTES (honest files are written uncompressed)."""
    from engine.io.h5gate import UnsafeHDF5, check

    try:
        check(path, max_dataset_bytes=settings.max_dataset_bytes,
              max_total_bytes=settings.max_upload_bytes)
    except UnsafeHDF5 as exc:
        raise HTTPException(422, [{"loc": ["body", what], "type": "value_error",
                                   "msg": f"the {what} file is refused: {exc}"[:500]}])


class Upload:
    """The request body, read as a stream: `head(n)` takes its first n bytes (a small
    JSON part), `save(dest)` writes the rest to a temporary file beside `dest` and
    returns it once its size and SHA-256 are checked."""

    def __init__(self, request, limit):
        self.chunks = request.stream().__aiter__()
        self.limit = limit
        self.buffer = b""
        self.total = 0

    async def _next(self):
        try:
            chunk = await self.chunks.__anext__()
        except StopAsyncIteration:
            return None
        self.total += len(chunk)
        if self.total > self.limit:
            raise HTTPException(413, f"request body is over the limit of {self.limit} "
                                     f"bytes (WETDEM_MAX_UPLOAD_BYTES)")
        return chunk

    async def head(self, n):
        while len(self.buffer) < n:
            chunk = await self._next()
            if chunk is None:
                raise HTTPException(422, f"the body ended after {len(self.buffer)} of the "
                                         f"{n} bytes its header announced")
            self.buffer += chunk
        out, self.buffer = self.buffer[:n], self.buffer[n:]
        return out

    async def save(self, dest: Path, sha256: str, head: bytes = b"") -> Path:
        """`head`: bytes written first, not part of the body (nor of its SHA-256).
        Writing, hashing and the fsync run on a worker thread (the event loop only
        gathers chunks), one block at a time while the next one arrives."""
        tmp = temp_beside(dest)
        writer = _BlockWriter()
        try:
            await asyncio.to_thread(writer.open, tmp, head)
            pending, block = None, [self.buffer] if self.buffer else []
            size = len(self.buffer)
            while True:
                chunk = await self._next()
                if chunk:
                    block.append(chunk)
                    size += len(chunk)
                if size >= WRITE_BLOCK or (chunk is None and block):
                    if pending is not None:
                        await pending
                    pending = asyncio.ensure_future(
                        asyncio.to_thread(writer.write, b"".join(block)))
                    block, size = [], 0
                if chunk is None:
                    break
            if pending is not None:
                await pending
            digest = await asyncio.to_thread(writer.close)
            if digest != sha256:
                raise HTTPException(422, [{"loc": ["header", SHA_HEADER],
                                           "type": "value_error",
                                           "msg": f"the body's SHA-256 is {digest}, "
                                                  f"not the one sent"}])
        except BaseException:
            if pending is not None and not pending.done():
                await asyncio.shield(asyncio.wait([pending]))
            await asyncio.to_thread(writer.discard, tmp)
            raise
        return tmp


class _BlockWriter:
    """A temporary file and the SHA-256 of what is written to it after its head, used
    from one worker thread at a time (Upload.save awaits each call before the next)."""

    def __init__(self):
        self.f, self.h = None, hashlib.sha256()

    def open(self, tmp, head):
        tmp.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(tmp, "wb")
        self.f.write(head)

    def write(self, data):
        self.f.write(data)
        self.h.update(data)

    def close(self):
        self.f.flush()
        os.fsync(self.f.fileno())
        self.f.close()
        self.f = None
        return self.h.hexdigest()

    def discard(self, tmp):
        if self.f is not None:
            self.f.close()
            self.f = None
        tmp.unlink(missing_ok=True)


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
