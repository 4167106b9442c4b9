"""The stage cache: stage states by key (engine/stage_keys.py), behind one small interface.

`StageStore` is all a run needs: `get(key) -> bytes | None` and `put(key, data)`. A store
may lose entries at any time (eviction, corruption); the run then recomputes them.
`DirStageStore` keeps one file per key in a directory (the service's `<data_dir>/stages/`
or `wetdem run --cache DIR`): written atomically (tmp file + rename), framed with the
SHA-256 of its payload and verified on every read (a corrupt or truncated entry is
deleted and reported missing), least-recently-used eviction by access time once the
directory exceeds `max_bytes`. A store over HTTP (the worker routes
`GET`/`PUT /v1/worker/stages/{key}`) implements the same two methods.

`encode`/`decode` turn a stage state (nested dicts of numpy arrays and JSON values) into
bytes and back exactly, through state_io's HDF5 tree writer.
"""

import hashlib
import io
import os
import re
import secrets
import time
from pathlib import Path
from typing import Protocol, runtime_checkable

import h5py

from .state_io import read_tree, write_tree

MAGIC = b"WDSTAGE1"
DIGEST_BYTES = 32
KEY_RE = re.compile(r"^[0-9a-f]{64}$")


@runtime_checkable
class StageStore(Protocol):
    def get(self, key: str) -> bytes | None: ...

    def put(self, key: str, data: bytes) -> None: ...


def check_key(key):
    if not isinstance(key, str) or not KEY_RE.match(key):
        raise ValueError(f"a stage key is 64 lowercase hex digits, got {key!r}")
    return key


def encode(tree):
    """A stage state as bytes (an in-memory HDF5 file; exact for arrays and floats)."""
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        write_tree(f, tree)
    return buf.getvalue()


def decode(data):
    with h5py.File(io.BytesIO(data), "r") as f:
        return read_tree(f)


def frame(data):
    return MAGIC + hashlib.sha256(data).digest() + data


def unframe(blob):
    """The payload of a framed entry, or None if it is corrupt or truncated."""
    head = len(MAGIC) + DIGEST_BYTES
    if blob is None or len(blob) < head or not blob.startswith(MAGIC):
        return None
    data = blob[head:]
    if hashlib.sha256(data).digest() != blob[len(MAGIC):head]:
        return None
    return data


class DirStageStore:
    """One file per key under `path`; see the module docstring."""

    def __init__(self, path, max_bytes=10 * 1024 ** 3):
        self.path = Path(path)
        self.max_bytes = int(max_bytes)
        self.path.mkdir(parents=True, exist_ok=True)

    def _file(self, key):
        return self.path / check_key(key)

    def get(self, key):
        f = self._file(key)
        try:
            blob = f.read_bytes()
        except FileNotFoundError:
            return None
        data = unframe(blob)
        if data is None:   # corrupt or truncated: drop it, the caller recomputes
            f.unlink(missing_ok=True)
            return None
        try:
            os.utime(f)    # the access time that LRU eviction goes by
        except FileNotFoundError:
            pass
        return data

    def put(self, key, data):
        f = self._file(key)
        tmp = self.path / f".{key}.{secrets.token_hex(4)}.tmp"
        with open(tmp, "wb") as fh:
            fh.write(frame(bytes(data)))
        os.replace(tmp, f)
        self.evict(keep=key)

    def entries(self):
        """(access time, size, path) of every entry, oldest first."""
        out = []
        for p in self.path.iterdir():
            if not KEY_RE.match(p.name):
                continue
            try:
                st = p.stat()
            except FileNotFoundError:
                continue
            out.append((st.st_mtime, st.st_size, p))
        return sorted(out)

    def size(self):
        return sum(s for _, s, _ in self.entries())

    def evict(self, keep=None):
        """Delete least recently used entries until the store fits max_bytes (the entry
        `keep`, just written, goes last). Stale tmp files of dead writers go too."""
        now = time.time()
        for p in self.path.glob(".*.tmp"):
            try:
                if now - p.stat().st_mtime > 3600:
                    p.unlink()
            except FileNotFoundError:
                pass
        entries = self.entries()
        total = sum(s for _, s, _ in entries)
        entries.sort(key=lambda e: (e[2].name == keep, e[0]))
        for _, size, p in entries:
            if total <= self.max_bytes:
                break
            p.unlink(missing_ok=True)
            total -= size


class MemoryStageStore:
    """A dict-backed store (tests, and a run that shares stages between its branches)."""

    def __init__(self):
        self.data = {}

    def get(self, key):
        return self.data.get(check_key(key))

    def put(self, key, data):
        self.data[check_key(key)] = bytes(data)
