"""The exit statuses are listed once (service/cli/exits.py): every EXIT_* status the CLI
uses is in the list, `wetdem --help` shows the list, and docs/service.md's table holds
the same statuses with the same meanings."""

import re
import subprocess
import sys
from pathlib import Path

from service.cli.exits import STATUSES

ROOT = Path(__file__).resolve().parent.parent


def constants():
    """{name: value} of the EXIT_* statuses the command modules share."""
    from service.cli import common

    return {k: v for k, v in vars(common).items() if k.startswith("EXIT_")}


def test_every_status_the_cli_defines_is_listed_once():
    codes = [code for code, _, _ in STATUSES]
    assert len(codes) == len(set(codes))
    assert set(constants().values()) == set(codes)
    assert {0, 1, 2, 3, 4, 5, 124, 130} <= set(codes)


def test_help_shows_the_list():
    out = subprocess.run([sys.executable, "-m", "service.cli", "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120).stdout
    epilog = " ".join(out[out.index("Exit status:"):].split())
    for code, short, _ in STATUSES:
        assert f"{code} {short}" in epilog


def test_the_docs_table_is_the_list():
    text = (ROOT / "docs" / "service.md").read_text()
    section = text.split("## Exit status\n", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| (\d+) \| (.+) \|$", section, re.M)
    assert [(int(c), m) for c, m in rows] == [(c, full) for c, _, full in STATUSES]
