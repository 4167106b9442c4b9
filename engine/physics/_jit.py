"""The numba decorators used by every kernel: compiled once, cached on disk.

No fastmath: results are bitwise reproducible. `pjit` kernels run numba's parallel
loops over fixed ranges; they take no parallel reductions of floating-point sums, so
their numbers do not depend on the thread count.
"""

import hashlib
import os
from functools import partial
from pathlib import Path

import numba
from numba import njit

PHYSICS = Path(__file__).resolve().parent


def sources_digest(root=PHYSICS):
    """A digest of every physics source file: numba's disk cache checks only the file
    that defines a kernel, so a changed law inlined from another file (contact_law.py
    into forces.py and ranges.py) would otherwise be run from its stale compiled code."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir(base=None):
    """Where the kernels are cached: a folder per digest of the physics sources, under
    NUMBA_CACHE_DIR when it is set, else under this package's __pycache__."""
    base = base or os.environ.get("NUMBA_CACHE_DIR") or str(PHYSICS / "__pycache__")
    return os.path.join(base, f"wetdem-physics-{sources_digest()}")


# before any kernel is decorated (numba picks a kernel's cache folder then); numba falls
# back to its own locations if this one is not writable
numba.config.CACHE_DIR = cache_dir()

jit = partial(njit, cache=True, nogil=True)
pjit = partial(njit, cache=True, nogil=True, parallel=True)
