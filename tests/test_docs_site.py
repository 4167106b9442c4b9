"""The documentation site builds with warnings as errors (`mkdocs build --strict`), and
a page with a broken link fails that build: the check can fail."""

import os
import re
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


def shipped_files():
    """The repository's files (git's list where there is one, else a walk)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                             check=True).stdout
        return [ROOT / p for p in out.decode().split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        skip = {".git", ".venv", "site", "wetdem-data", "__pycache__", "bench-out"}
        return [p for p in ROOT.rglob("*") if p.is_file()
                and not skip & set(p.relative_to(ROOT).parts)]


def test_no_shipped_file_cites_a_document_that_is_not_shipped():
    # the developers' notes are not in the repository: the files cite the paper's
    # equations, docs/model.md or the other pages of docs/
    unshipped = ("physics" + ".md", "design" + ".md", "/work/" + "shared")
    cites = []
    for path in shipped_files():
        if path.is_file() and path.suffix not in (".png", ".h5", ".gz", ".ico", ".woff2"):
            text = path.read_bytes().decode("utf-8", "replace")
            cites += [f"{path.relative_to(ROOT)}: {u}" for u in unshipped if u in text]
    assert cites == []
    # and every page of docs/ that a file names is there
    named = set()
    for path in shipped_files():
        if path.suffix in (".py", ".md", ".toml", ".yml", ".sh"):
            named |= set(re.findall(r"docs/([\w-]+\.md)", path.read_text(errors="replace")))
    assert named and {n for n in named if not (ROOT / "docs" / n).is_file()} == set()


def test_git_does_not_ignore_the_docs():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    pages = [str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md")]
    proc = subprocess.run(["git", "check-ignore", "--no-index", *pages, "mkdocs.yml"],
                          cwd=ROOT, capture_output=True, text=True)
    assert "docs/model.md" in pages
    assert proc.stdout.split() == []      # check-ignore prints what is ignored
