"""Install by role: the base install (the engine and the local CLI) runs, plots, packs and
exports without the worker, service and VTK extras, and a command that needs an extra
says which one to install. The extras are hidden from a real `wetdem` process by an
import blocker (a sitecustomize on its path), as if they were not installed."""

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parent.parent
EXTRA_MODULES = ("httpx", "pydantic_settings", "fastapi", "fastapi_offline", "uvicorn",
                 "sqlalchemy", "alembic", "croniter", "prometheus_client", "psycopg",
                 "starlette", "vtk", "vtkmodules")
BLOCKER = f'''
import importlib.abc, sys
BLOCKED = {set(EXTRA_MODULES)!r}
class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
sys.meta_path.insert(0, Blocker())
'''
SPEC = """
[specimen]
radii_mm = [3.0, 2.0]
fractions = [1, 1]
count = 30
width_mm = 30.0
seed = 1
[protocol]
wet_at_mpa = [0.1]
ramp_increment_mpa = 0.1
equilibrium = { tolerance = 0.01 }
"""


@pytest.fixture(scope="module")
def base_only(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("base_only")
    (tmp / "blocker").mkdir()
    (tmp / "blocker" / "sitecustomize.py").write_text(BLOCKER)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(tmp / "blocker"), str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("WETDEM_URL", None)
    (tmp / "spec.toml").write_text(SPEC)

    def wetdem(*args, timeout=600):
        return subprocess.run([sys.executable, "-m", "service.cli", *args], cwd=tmp,
                              env=env, capture_output=True, text=True, timeout=timeout)
    return tmp, wetdem


def test_the_blocker_hides_the_extras(base_only):
    tmp, _ = base_only
    code = "import httpx"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(tmp / "blocker")})
    assert proc.returncode != 0 and "No module named 'httpx'" in proc.stderr


def test_run_plot_pack_and_export_need_no_extra(base_only):
    tmp, wetdem = base_only
    run = wetdem("run", "spec.toml", "-o", "out.h5")
    assert run.returncode == 0, run.stderr[-2000:]
    assert "delta_e" in run.stdout and (tmp / "out.h5").is_file()
    plot = wetdem("plot", "out.h5", "--out", "figures")
    assert plot.returncode == 0, plot.stderr[-2000:]
    assert (tmp / "figures" / "compression.png").stat().st_size > 1000
    dump = wetdem("export", "out.h5", "--format", "lammps-dump", "--out", "dump")
    assert dump.returncode == 0, dump.stderr[-2000:]
    assert (tmp / "dump" / "states.dump").read_text().startswith("ITEM: TIMESTEP")
    pack = wetdem("pack", "-o", "specimen.csv", "--count", "20", "--width-mm", "30",
                  "--radii-mm", "3,2", "--fractions", "1,1", "--friction", "0.5",
                  "--sigma-v-mpa", "0.05")
    assert pack.returncode == 0, pack.stderr[-2000:]
    assert (tmp / "specimen.csv").read_text().startswith("x_mm,y_mm,r_mm")


@pytest.mark.parametrize("args, extra", [
    (("export", "out.h5", "--format", "vtk", "--out", "vtk_out"), "vtk"),
    (("submit", "spec.toml"), "worker"),
    (("ls",), "worker"),
    (("worker",), "worker"),
    (("serve", "--port", "1"), "service"),
    (("up", "--port", "1"), "service"),
])
def test_a_command_that_needs_an_extra_names_it(base_only, args, extra):
    tmp, wetdem = base_only
    if not (tmp / "out.h5").exists():
        assert wetdem("run", "spec.toml", "-o", "out.h5").returncode == 0
    proc = wetdem(*args, timeout=120)
    assert proc.returncode == 2
    assert f"pip install 'wetdem[{extra}]'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp / "vtk_out").exists()       # refused before anything is written


def test_the_base_install_is_the_engine_and_the_local_cli():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    base = {Requirement(r).name for r in project["dependencies"]}
    assert base == {"numpy", "numba", "h5py", "matplotlib", "pydantic", "scipy", "pandas",
                    "typer", "rich"}
    extras = project["optional-dependencies"]
    names = {k: {Requirement(r).name for r in v} for k, v in extras.items()}
    assert names["worker"] == {"httpx", "pydantic-settings"}
    assert {"fastapi", "uvicorn", "sqlalchemy", "alembic", "psycopg", "wetdem"} \
        <= names["service"]
    assert names["vtk"] == {"vtk"}
    assert {"mkdocs", "mkdocs-material", "mkdocstrings", "sybil"} <= names["docs"]
    # [test] brings every other extra, so `make setup` installs everything the tests need
    assert Requirement(next(r for r in extras["test"] if r.startswith("wetdem["))).extras \
        == {"service", "vtk", "docs"}
    # no dependency named twice across the extras (the service takes the worker's)
    listed = [Requirement(r).name for v in extras.values() for r in v
              if Requirement(r).name != "wetdem"] + sorted(base)
    assert len(listed) == len(set(listed))
