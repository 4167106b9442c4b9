"""The documentation site builds with warnings as errors (`mkdocs build --strict`), and
a page with a broken link fails that build: the check can fail."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytest.importorskip("mkdocs")
pytest.importorskip("material")
pytest.importorskip("mkdocstrings_handlers.python")


def build(config, site):
    # never -q: it silences the warnings that --strict counts
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "-f", str(config), "-d", str(site)], cwd=config.parent, env=env,
                          capture_output=True, text=True, timeout=600)


def test_the_site_builds_strictly(tmp_path):
    proc = build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert proc.returncode == 0, proc.stderr[-4000:]
    site = tmp_path / "site"
    # every page of the nav, the API reference from the docstrings, the README's layout
    for page in ("getting-started", "spec", "results", "paper", "service", "security",
                 "deployment", "performance", "scripting", "model", "verification",
                 "model-choices", "api", "convergence", "install", "layout"):
        assert (site / page / "index.html").is_file(), page
    api = (site / "api" / "index.html").read_text()
    assert "sweep_results" in api and "engine.run" in api
    assert "One line per package" in (site / "layout" / "index.html").read_text()


def test_a_broken_link_fails_the_build(tmp_path):
    shutil.copytree(ROOT, tmp_path / "repo", ignore=shutil.ignore_patterns(
        ".venv", ".git", "wetdem-data", "site", "__pycache__", "*.h5"))
    index = tmp_path / "repo" / "docs" / "index.md"
    index.write_text(index.read_text() + "\nSee [nothing](no-such-page.md).\n")
    proc = build(tmp_path / "repo" / "mkdocs.yml", tmp_path / "site")
    assert proc.returncode != 0
    assert "no-such-page.md" in proc.stderr
