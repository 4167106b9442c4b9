"""The `wetdem` command line, run as a real process."""

import json
import subprocess
import sys
from pathlib import Path

import engine

ROOT = Path(__file__).resolve().parent.parent


def wetdem(*args):
    return subprocess.run([sys.executable, "-m", "service.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def test_pack_writes_a_loadable_specimen_and_reports_json(tmp_path):
    out = tmp_path / "spec.csv"
    p = wetdem("pack", "--count", "60", "--width-mm", "40", "--radii-mm", "3,2",
               "--fractions", "1,1", "--sigma-v-mpa", "0.1", "--tolerance", "1e-2",
               "-o", str(out), "--json")
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout)
    assert result["n_particles"] == 60
    assert abs(result["sigma_v_mpa"] - 0.1) < 0.001
    assert "packing 60 disks" in p.stderr
    s = engine.load_csv(out)
    assert s.n == 60 and sorted(set((s.r * 1e3).round(6))) == [2.0, 3.0]


def test_pack_rejects_bad_input_with_a_readable_message(tmp_path):
    p = wetdem("pack", "--count", "10", "--radii-mm", "3,-2", "--fractions", "1,1",
               "-o", str(tmp_path / "x.csv"))
    assert p.returncode == 2
    assert "radii must be positive" in p.stderr
    assert not (tmp_path / "x.csv").exists()
    p = wetdem("pack", "--friction", "-1", "-o", str(tmp_path / "x.csv"))
    assert p.returncode == 2 and "friction" in p.stderr
