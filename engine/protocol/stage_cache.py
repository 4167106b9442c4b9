"""The stage cache: stage states by key (engine/protocol/stage_keys.py), behind one small
interface.

`StageStore` is all a run needs: `get(key) -> bytes | None` and `put(key, data)`. A store
may lose entries at any time (eviction, corruption); the run then recomputes them.
`DirStageStore` keeps one file per key in a directory (the service's `<data_dir>/stages/`
or `wetdem run --cache DIR`): written atomically (tmp file + rename), framed with the
SHA-256 of its payload and verified on every read (a corrupt or truncated entry is
deleted and reported missing), least-recently-used eviction by access time once the
directory exceeds `max_bytes`. A store over HTTP (the worker routes
`GET`/`PUT /v1/worker/stages/{key}`) implements the same two methods.

`encode`/`decode` turn a stage state (nested dicts of numpy arrays and JSON values) into
bytes and back exactly, through state_io's HDF5 tree writer. A blob carries its own key
and engine identity (the root attribute `wetdem_stage`); `decode(data, key, identity)`
passes the bytes through the HDF5 gate (engine/io/h5gate.py: no external storage, links or
virtual datasets, no inflated sizes) and refuses (`StageRefused`) a blob that is not
safe or whose embedded key or identity is not the one asked for: the caller treats it
as a miss. `differences(a, b)` compares two decoded states exactly (every array's dtype,
shape and bytes, every JSON value), for verification by recomputation.
"""

import hashlib
import io
import json
import os
import re
import secrets
import time
from pathlib import Path
from typing import Protocol, runtime_checkable

import h5py
import numpy as np

from ..io.h5gate import UnsafeHDF5, open_checked
from ..io.state_io import read_tree, write_tree

MAGIC = b"WDSTAGE1"
DIGEST_BYTES = 32
KEY_RE = re.compile(r"\A[0-9a-f]{64}\Z")   # \Z: a trailing newline does not pass
HEADER = "wetdem_stage"


class StageRefused(ValueError):
    """A stage blob that is not safe to read, not readable, or not the stage asked for."""


@runtime_checkable
class StageStore(Protocol):
    def get(self, key: str) -> bytes | None: ...

    def put(self, key: str, data: bytes) -> None: ...


def check_key(key):
    if not isinstance(key, str) or not KEY_RE.fullmatch(key):
        raise ValueError(f"a stage key is 64 lowercase hex digits, got {key!r}")
    return key


def encode(tree, key=None, identity=None):
    """A stage state as bytes (an in-memory HDF5 file; exact for arrays and floats),
    labelled with its stage key and the engine identity that computed it."""
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        write_tree(f, tree)
        f.attrs[HEADER] = json.dumps({"key": key, "engine": identity})
    return buf.getvalue()


def _header(f, key, identity):
    try:
        head = json.loads(f.attrs[HEADER])
    except (KeyError, TypeError, ValueError) as exc:
        raise StageRefused(f"no stage header ({type(exc).__name__})") from None
    if not isinstance(head, dict):
        raise StageRefused("the stage header is not an object")
    for field, want in (("key", key), ("engine", identity)):
        if want is not None and head.get(field) != want:
            raise StageRefused(f"the blob says {field} {head.get(field)!r}, not {want!r}")
    return head


def header(data, key=None, identity=None):
    """The embedded {"key", "engine"} of a blob, read once the HDF5 gate passed it;
    StageRefused if the gate refuses it or (when given) the key or identity differ."""
    return decode(data, key, identity, tree=False)


def decode(data, key=None, identity=None, tree=True):
    """The stage state in `data`, read only once the HDF5 gate passed it and (when given)
    its embedded key and identity are `key` and `identity`; else StageRefused."""
    try:
        with open_checked(bytes(data)) as f:
            head = _header(f, key, identity)
            return read_tree(f) if tree else head
    except UnsafeHDF5 as exc:
        raise StageRefused(str(exc)) from None
    except (OSError, KeyError, TypeError, RuntimeError) as exc:
        raise StageRefused(f"unreadable: {type(exc).__name__}: {exc}") from None


def differences(a, b, path=""):
    """The first place (a slash path) where two decoded stage states differ, or None:
    arrays by dtype, shape and bytes; everything else by its JSON (NaN equals NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if sorted(a) != sorted(b):
            return f"{path or '/'}: keys {sorted(set(a) ^ set(b))} in only one"
        for k in sorted(a):
            where = differences(a[k], b[k], f"{path}/{k}")
            if where is not None:
                return where
        return None
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype != b.dtype or a.shape != b.shape or a.tobytes() != b.tobytes():
            return (f"{path}: the arrays differ ({a.dtype}{list(a.shape)} and "
                    f"{b.dtype}{list(b.shape)})")
        return None
    if json.dumps(a, sort_keys=True, allow_nan=True) != json.dumps(b, sort_keys=True,
                                                                      allow_nan=True):
        return f"{path}: {str(a)[:80]!r} and {str(b)[:80]!r}"
    return None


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
