"""Files that workers upload (results, checkpoints, stage states): streamed to a
temporary file beside their place, counted against WETDEM_MAX_UPLOAD_BYTES as they
arrive, their SHA-256 compared with the one the worker sent; never held whole in memory.
"""

import hashlib
import os
import re
import secrets
from pathlib import Path

from fastapi import HTTPException

SHA_HEADER = "x-wetdem-sha256"
SHA_RE = re.compile(r"^[0-9a-f]{64}$")


def check_sha(value, where=SHA_HEADER):
    if value is None or not SHA_RE.match(value):
        raise HTTPException(422, [{"loc": ["header", where], "type": "value_error",
                                   "msg": "the SHA-256 of the body: 64 lowercase hex "
                                          "digits"}])
    return value


def temp_beside(dest: Path) -> Path:
    return dest.with_name(f".{dest.name}.{secrets.token_hex(4)}.tmp")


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
        """`head`: bytes written first, not part of the body (nor of its SHA-256)."""
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = temp_beside(dest)
        h = hashlib.sha256()
        try:
            with open(tmp, "wb") as f:
                f.write(head)
                chunk = self.buffer
                while chunk is not None:
                    if chunk:
                        f.write(chunk)
                        h.update(chunk)
                    chunk = await self._next()
                f.flush()
                os.fsync(f.fileno())
            if h.hexdigest() != sha256:
                raise HTTPException(422, [{"loc": ["header", SHA_HEADER],
                                           "type": "value_error",
                                           "msg": f"the body's SHA-256 is {h.hexdigest()}, "
                                                  f"not the one sent"}])
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return tmp


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
