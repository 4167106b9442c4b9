"""The engine identity: what a cached stage, a reused result or a worker must agree on.

It follows the code that computes numbers, and nothing else: a SHA-256 over the files of
`COMPUTE` — the physics (engine/physics/), the protocol and its stage machinery
(engine/protocol/), the analysis with the summary building (engine/analysis/), and of the
files and specs the spec's defaults and canonical form (engine/io/spec.py, output_spec.py)
and the encoding of run states and stage blobs (engine/io/state_io.py) — by relative path
and bytes in sorted order, then the versions of numpy and numba, which can change the last
digit of a fit. Figures, exports, movies (engine/viz/), the results file's layout and the
old-path re-exports are not in it: changing them leaves every cached stage and queued job
valid. `engine.__version__` is set by hand, so the identity is the version plus the first
16 hex digits of the digest, computed once at import: `"0.1.0+3f9c…"`.

The environment variable `WETDEM_ENGINE_IDENTITY`, when set and not blank, replaces it —
for tests that need a second engine version, and for deployments that pin one by hand.
Two installations agree when they run the same engine code with the same numpy and numba:
install both from the repository's constraints.txt.
"""

import hashlib
import os
from pathlib import Path

ENGINE_DIR = Path(__file__).resolve().parent
DIGEST_HEX = 16
OVERRIDE_ENV = "WETDEM_ENGINE_IDENTITY"
COMPUTE = ("physics", "protocol", "analysis", "io/spec.py", "io/output_spec.py",
           "io/state_io.py")
LIBRARIES = ("numba", "numpy")


def compute_files(root: Path = ENGINE_DIR) -> list[Path]:
    """The engine's files that compute numbers, in digest order."""
    files = []
    for part in COMPUTE:
        p = root / part
        if p.is_dir():
            files += [f for f in p.rglob("*.py") if "__pycache__" not in f.parts]
        elif p.is_file():
            files.append(p)
    return sorted(files, key=lambda f: f.relative_to(root).as_posix())


def library_versions() -> dict:
    """{"numba": …, "numpy": …} as installed."""
    import numba
    import numpy

    return {"numba": numba.__version__, "numpy": numpy.__version__}


def source_digest(root: Path = ENGINE_DIR, versions: dict | None = None) -> str:
    """SHA-256 over the compute files (relative path, NUL, bytes, NUL, each) and the
    library versions (`name==version`, NUL, each); `versions` defaults to the installed."""
    versions = library_versions() if versions is None else versions
    h = hashlib.sha256()
    for path in compute_files(root):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    for name in LIBRARIES:
        h.update(f"{name}=={versions[name]}".encode())
        h.update(b"\0")
    return h.hexdigest()


def compute_identity(version: str, root: Path = ENGINE_DIR,
                     versions: dict | None = None) -> str:
    return f"{version}+{source_digest(root, versions)[:DIGEST_HEX]}"


def _identity() -> str:
    override = os.environ.get(OVERRIDE_ENV, "").strip()
    if override:
        return override
    from . import __version__

    return compute_identity(__version__)


ENGINE_IDENTITY = _identity()
