"""The engine identity: version + source digest, changed by any engine source change,
overridable by WETDEM_ENGINE_IDENTITY; result reuse respects it."""

import os
import re
import shutil
import subprocess
import sys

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


def test_any_change_to_an_engine_source_file_changes_the_identity(tmp_path):
    copy = tmp_path / "engine"
    shutil.copytree(identity.ENGINE_DIR, copy,
                    ignore=shutil.ignore_patterns("__pycache__"))
    base = identity.source_digest(copy)
    assert base == identity.source_digest(identity.ENGINE_DIR)
    kernel = copy / "kernels" / "contact_law.py"
    kernel.write_text(kernel.read_text() + "\n# a comment is a change too\n")
    assert identity.source_digest(copy) != base
    kernel.unlink()
    assert identity.source_digest(copy) != base   # a removed file as well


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
