"""The engine identity: version + a digest of the code that computes numbers and of the
numpy and numba versions; unchanged by figures, exports and movies; overridable by
WETDEM_ENGINE_IDENTITY; result reuse respects it."""

import os
import re
import shutil
import subprocess
import sys

import pytest
from sqlalchemy import text

import engine
from engine import identity
from service import queue
from service.db import Database


def test_identity_is_the_version_and_a_digest_of_the_engine_source():
    if not os.environ.get(identity.OVERRIDE_ENV, "").strip():
        assert engine.ENGINE_IDENTITY == identity.compute_identity(engine.__version__)
    assert re.fullmatch(r"\d+\.\d+\.\d+\+[0-9a-f]{16}",
                        identity.compute_identity(engine.__version__))


@pytest.fixture
def engine_copy(tmp_path):
    """A copy of the engine's source tree (the test edits the copy, never the repo)."""
    copy = tmp_path / "engine"
    shutil.copytree(identity.ENGINE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert identity.source_digest(copy) == identity.source_digest(identity.ENGINE_DIR)
    return copy


def _append(path, line="\n# a comment is a change too\n"):
    path.write_text(path.read_text() + line)


def test_editing_a_kernel_or_the_spec_defaults_changes_the_identity(engine_copy):
    base = identity.source_digest(engine_copy)
    kernel = engine_copy / "physics" / "kernels" / "contact_law.py"
    _append(kernel)
    changed = identity.source_digest(engine_copy)
    assert changed != base
    kernel.unlink()
    assert identity.source_digest(engine_copy) not in (base, changed)  # a removed file too
    for part in ("protocol/stage_runner.py", "analysis/summary.py", "io/spec.py",
                 "io/state_io.py", "protocol/stage_cache.py"):
        before = identity.source_digest(engine_copy)
        _append(engine_copy / part)
        assert identity.source_digest(engine_copy) != before, part


def test_editing_a_figure_an_export_or_a_movie_leaves_the_identity(engine_copy):
    base = identity.source_digest(engine_copy)
    # a figure's colour, a sweep figure, the exports, the movies, the results file's
    # layout, an old-path re-export and a new viz module
    curves = engine_copy / "viz" / "plots" / "curves.py"
    src = curves.read_text()
    assert 'color="tab:blue"' in src
    curves.write_text(src.replace('color="tab:blue"', 'color="tab:red"'))
    for part in ("viz/sweep_plots.py", "viz/export.py", "viz/movie.py", "io/results.py",
                 "io/snapshots.py", "spec.py"):
        _append(engine_copy / part)
    (engine_copy / "viz" / "new_figure.py").write_text("X = 1\n")
    assert identity.source_digest(engine_copy) == base


def test_a_different_numpy_or_numba_version_changes_the_identity(engine_copy):
    installed = identity.library_versions()
    base = identity.compute_identity("0.1.0", engine_copy, installed)
    assert base == identity.compute_identity("0.1.0", engine_copy)  # the installed ones
    assert identity.compute_identity("0.1.0", engine_copy,
                                     {**installed, "numba": "0.0.1"}) != base
    assert identity.compute_identity("0.1.0", engine_copy,
                                     {**installed, "numpy": "0.0.1"}) != base


def _identity_in_subprocess(value):
    env = {**os.environ, identity.OVERRIDE_ENV: value}
    return subprocess.run([sys.executable, "-c", "import engine; print(engine.ENGINE_IDENTITY)"],
                          env=env, capture_output=True, text=True, check=True).stdout.strip()


def test_the_override_replaces_the_identity_and_a_blank_one_is_ignored():
    assert _identity_in_subprocess("9.9.9+fake") == "9.9.9+fake"
    assert _identity_in_subprocess("   ") == identity.compute_identity(engine.__version__)


def test_a_result_of_another_engine_identity_is_not_reused(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'q.db'}")
    db.upgrade()
    with db.write() as conn:
        (row,) = queue.enqueue(conn, [{"spec_hash": "h", "spec_json": "{}"}], actor="t")
        job = queue.claim(conn, "w", 10)
        queue.finish(conn, row["id"], job["lease_token"], "w", "r.h5", "c", "{}")
        conn.execute(text("UPDATE jobs SET engine_version = '0.0.9+0000000000000000'"))
        (again,) = queue.enqueue(conn, [{"spec_hash": "h", "spec_json": "{}"}], actor="t")
        fresh = queue.get_job(conn, again["id"])
    db.dispose()
    assert fresh["state"] == "queued" and fresh["reused_from"] is None
    assert fresh["engine_version"] == engine.ENGINE_IDENTITY
