"""The bound on the local copies of objects (<data_dir>/objects/, service/storage/s3.py):
WETDEM_OBJECT_CACHE_BYTES. Each use of a copy sets its mtime (the recency); after a new
copy is written, the least recently used whole files go until the rest fit.

A copy in use stays: one held by `pinned` (a shared flock, taken by any process of the
data directory) is skipped, and so is one used in the last GRACE_S seconds (the path
handed out just now, not opened yet). Eviction unlinks under an exclusive flock, so a
reader that opened the file before keeps reading it (POSIX keeps an unlinked open file);
so the cap may be passed, for a while, by copies in use.
"""

import contextlib
import fcntl
import os
import time
from pathlib import Path

GRACE_S = 30.0


def touch(path):
    """Mark the copy used now."""
    try:
        os.utime(path)
    except OSError:
        pass


def _copies(root):
    """(mtime, bytes, path) of every finished copy under root (no temporaries)."""
    out = []
    for folder, _, names in os.walk(root):
        for name in names:
            if name.startswith("."):
                continue
            p = os.path.join(folder, name)
            try:
                st = os.stat(p)
            except OSError:
                continue
            out.append((st.st_mtime, st.st_size, p))
    return out


def _unlink_unless_held(path, grace):
    """Unlink `path` if no reader pins it and it was not used meanwhile (within
    `grace` seconds, looked at again under the lock); whether it did."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return False
    try:
        if time.time() - os.fstat(fd).st_mtime < grace:
            return False
        os.unlink(path)
        return True
    except OSError:
        return False
    finally:
        os.close(fd)        # closing releases the lock


def evict(root, cap, keep=(), grace=GRACE_S):
    """Unlink least recently used copies under root until they total at most `cap`
    bytes, never one in `keep`, used within `grace` seconds, or pinned. The paths
    removed, oldest first."""
    copies = sorted(_copies(root))
    total = sum(c[1] for c in copies)
    keep = {os.path.abspath(k) for k in keep}
    now, gone = time.time(), []
    for mtime, size, path in copies:
        if total <= cap:
            break
        if os.path.abspath(path) in keep or now - mtime < grace:
            continue
        if _unlink_unless_held(path, grace):
            total -= size
            gone.append(path)
    return gone


@contextlib.contextmanager
def pinned(fetch):
    """Hold the copy `fetch()` returns (its path) against eviction for the block; yields
    the path. Fetches again if the copy was evicted between the fetch and the lock."""
    for _ in range(5):
        path = fetch()
        try:
            fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_SH)
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                touch(path)
                yield path
                return
        finally:
            os.close(fd)
    raise OSError(f"the local copy {Path(path).name} kept being evicted")
