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


TINY = """
[specimen]
radii_mm = [3.0, 2.0]
fractions = [1, 1]
count = 40
width_mm = 35.0
seed = 1
[material]
friction = 0.5
[protocol]
wet_at_mpa = [0.2]
ramp_increment_mpa = 0.1
[protocol.wetting]
kind = "lubrication"
friction = 0.2
[protocol.equilibrium]
tolerance = 3e-3
"""


def test_run_writes_results_prints_summary_and_plots(tmp_path):
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    out = tmp_path / "out.h5"
    p = wetdem("run", str(spec), "-o", str(out), "--json")
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["wetting"][0]["sigma_v_mpa"] == 0.2
    assert "compress 0.1 MPa" in p.stderr and "%]" in p.stderr  # progress on stderr
    assert out.exists() and not (tmp_path / "out.h5.ckpt").exists()
    table = wetdem("run", str(spec), "-o", str(out))
    assert table.returncode == 0 and "delta_e" in table.stdout
    plots = wetdem("plot", str(out), "--out", str(tmp_path / "figs"))
    assert plots.returncode == 0, plots.stderr
    names = [Path(line).name for line in plots.stdout.split()]
    assert "compression.png" in names and "stress_path.png" in names
    assert all((tmp_path / "figs" / n).stat().st_size > 1000 for n in names)


def test_run_with_a_stage_cache_reuses_every_stage(tmp_path):
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    cache = tmp_path / "stages"
    runs = []
    for name in ("a.h5", "b.h5"):
        p = wetdem("run", str(spec), "-o", str(tmp_path / name), "--json", "--cache",
                   str(cache), "--branches", "2")
        assert p.returncode == 0, p.stderr
        runs.append(json.loads(p.stdout))
    first, second = (r.pop("timing") for r in runs)
    assert runs[0] == runs[1]
    assert first["steps_computed"] == first["steps"] and not first["reused_stages"]
    assert second["steps_computed"] == 0 and second["steps"] == first["steps"]
    assert sorted(second["reused_stages"]) == sorted(p.name for p in cache.iterdir())


def test_run_rejects_a_bad_spec_naming_the_field(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text(TINY.replace("friction = 0.5", "friction = -0.5\nfrction = 1"))
    p = wetdem("run", str(spec), "-o", str(tmp_path / "out.h5"))
    assert p.returncode == 2
    assert "material.friction: Input should be greater than or equal to 0" in p.stderr
    assert "material.frction: unknown field" in p.stderr
    assert not (tmp_path / "out.h5").exists()
    p = wetdem("run", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "out.h5"))
    assert p.returncode == 2 and "no such spec file" in p.stderr


def test_plot_refuses_a_missing_or_foreign_file(tmp_path):
    p = wetdem("plot", str(tmp_path / "none.h5"), "--out", str(tmp_path))
    assert p.returncode == 2 and "no such results file" in p.stderr
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    p = wetdem("plot", str(junk), "--out", str(tmp_path))
    assert p.returncode == 2 and "not a wetdem results file" in p.stderr
