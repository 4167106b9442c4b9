"""The engine identity: what a cached stage, a reused result or a worker must agree on.

`engine.__version__` is set by hand and does not change when the code does, so the
identity is the version plus a digest of the engine's own source files (every `*.py`
under `engine/`, by relative path and bytes, in sorted order), computed once at import:
`"0.1.0+3f9c…"` (the first 16 hex digits of the SHA-256). The environment variable
`WETDEM_ENGINE_IDENTITY`, when set and not blank, replaces it — for tests that need a
second engine version, and for deployments that pin one by hand.
"""

import hashlib
import os
from pathlib import Path

ENGINE_DIR = Path(__file__).resolve().parent
DIGEST_HEX = 16
OVERRIDE_ENV = "WETDEM_ENGINE_IDENTITY"


def source_digest(root: Path = ENGINE_DIR) -> str:
    """SHA-256 over the engine's source files: relative path, NUL, bytes, NUL, each."""
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def compute_identity(version: str, root: Path = ENGINE_DIR) -> str:
    return f"{version}+{source_digest(root)[:DIGEST_HEX]}"


def _identity() -> str:
    override = os.environ.get(OVERRIDE_ENV, "").strip()
    if override:
        return override
    from . import __version__

    return compute_identity(__version__)


ENGINE_IDENTITY = _identity()
