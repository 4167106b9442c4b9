"""The layout's standing rules, read from the code (every import, at module level or inside
a function): which package may import which, at most 8 loose modules beside the packages
at the root of engine/ and of service/, no module over 400 lines, no two modules that
import each other, and the old import paths kept as re-exports of the moved modules."""

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("engine", "service", "worker")
MAX_LINES = 400
MAX_LOOSE = 8


def module_name(path):
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_shim(path):
    """A file that only re-exports a moved module at its old path."""
    return "sys.modules[__name__] = _moved" in path.read_text()


def sources():
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            if "__pycache__" not in p.parts and "migrations" not in p.parts:
                out[module_name(p)] = p
    return out


SOURCES = sources()


def imports_of(name, path):
    """The project modules (and the top-level names of other packages) that `name`
    imports, anywhere in its code."""
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name if is_pkg else name.rpartition(".")[0]
                for _ in range(node.level - 1):
                    base = base.rpartition(".")[0]
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.add(sub if sub in SOURCES else base)
    return out


GRAPH = {m: imports_of(m, p) for m, p in SOURCES.items()}


def inside(mod, *prefixes):
    return any(mod == p or mod.startswith(p + ".") for p in prefixes)


def offenders(sources, forbidden, exempt=()):
    """(module, what it imports) for every import of a `forbidden` package by a module
    of `sources` (package prefixes)."""
    return sorted((m, t) for m, targets in GRAPH.items() for t in targets
                  if inside(m, *sources) and not inside(m, *exempt) and inside(t, *forbidden)
                  and not is_shim(SOURCES[m]))


# ---------------------------------------------------------------- directions


def test_physics_imports_nothing_of_the_engine_outside_itself():
    bad = [(m, t) for m, t in offenders(["engine.physics"], ["engine"])
           if not inside(t, "engine.physics")]
    assert bad == []


@pytest.mark.parametrize("layer, forbidden", [
    ("engine.analysis", ["engine.protocol", "engine.io", "engine.viz"]),
    ("engine.io", ["engine.protocol", "engine.viz"]),
    ("engine.protocol", ["engine.viz"]),
])
def test_each_engine_layer_imports_only_downward(layer, forbidden):
    assert offenders([layer], forbidden) == []


def test_viz_is_imported_by_no_other_engine_package():
    users = offenders(["engine"], ["engine.viz"], exempt=["engine.viz"])
    assert users == []


def test_the_engine_knows_nothing_of_the_service_or_the_workers():
    assert offenders(["engine"], ["service", "worker"]) == []
    assert offenders(["service"], ["worker"]) == []


def test_the_worker_reaches_the_service_only_through_its_client_and_settings():
    bad = [(m, t) for m, t in offenders(["worker"], ["service"])
           if not inside(t, "service.client", "service.settings")]
    assert bad == []
    assert offenders(["worker"], ["sqlalchemy", "alembic", "fastapi", "uvicorn"]) == []


CLIENT_COMMANDS = [m for m in SOURCES if inside(m, "service.cli")
                   and m not in ("service.cli", "service.cli.__main__", "service.cli.server")]


def reachable(start):
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        for t in GRAPH.get(m, ()):
            if t not in seen:
                seen.add(t)
                if t in GRAPH:
                    todo.append(t)
    return seen


@pytest.mark.parametrize("command", CLIENT_COMMANDS)
def test_the_client_commands_reach_neither_the_models_nor_the_database(command):
    # everything the command's module imports, and what those import, transitively
    got = reachable(command)
    bad = sorted(t for t in got if inside(t, "service.models", "service.db", "service.queue",
                                          "sqlalchemy", "alembic", "psycopg"))
    assert bad == [], f"{command} reaches {bad}"


def test_a_client_only_install_runs_the_client_commands_without_sqlalchemy():
    # the server's packages missing: the client commands still parse, validate and report
    code = ("import sys\n"
            "for m in ('sqlalchemy', 'alembic', 'psycopg', 'fastapi', 'uvicorn'):\n"
            "    sys.modules[m] = None\n"
            "from service.cli import main\n"
            "sys.argv = ['wetdem'] + sys.argv[1:]\n"
            "main()\n")
    run = lambda *args: subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT,  # noqa: E731
                                       capture_output=True, text=True, timeout=120)
    p = run("ls", "--state", "nope")
    assert p.returncode == 2 and "--state must be one of queued, running" in p.stderr
    for args in (["wait", "j1"], ["retry", "j1"], ["ls", "--state", "queued"]):
        p = run(*args, "--url", "http://127.0.0.1:9")
        assert p.returncode == 3, (args, p.stderr)   # unreachable, not an ImportError
        assert "Error" not in p.stderr.split("\n")[0] and "Traceback" not in p.stderr


@pytest.mark.parametrize("package, forbidden", [
    ("service.web", ["service.queue", "service.db"]),       # pages read through reads.py
    ("service.http", ["service.routes", "service.sweeps", "service.queue"]),
    ("service.sweeps", ["service.routes", "service.web", "service.http"]),
    ("service.queue", ["service.routes", "service.web", "service.http", "service.sweeps"]),
])
def test_each_service_package_imports_only_what_its_docstring_allows(package, forbidden):
    assert offenders([package], forbidden) == []


def test_no_two_modules_import_each_other():
    pairs = sorted({tuple(sorted((a, b))) for a, ts in GRAPH.items() for b in ts
                    if b in GRAPH and b != a and a in GRAPH[b]
                    and not is_shim(SOURCES[a]) and not is_shim(SOURCES[b])
                    # a package's __init__ re-exporting its own submodules
                    and not (inside(a, b) or inside(b, a))})
    assert pairs == []


# ---------------------------------------------------------------- sizes


@pytest.mark.parametrize("package", ["engine", "service"])
def test_at_most_8_loose_modules_beside_the_packages(package):
    loose = sorted(p.name for p in (ROOT / package).glob("*.py")
                   if p.name not in ("__init__.py", "__main__.py") and not is_shim(p))
    assert len(loose) <= MAX_LOOSE, f"{package}/: {loose}"


def test_no_module_is_over_400_lines():
    long = {str(p.relative_to(ROOT)): n for p in SOURCES.values()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_every_package_says_what_it_owns_and_may_import():
    for pkg in ("engine.physics", "engine.protocol", "engine.io", "engine.viz",
                "service.http", "service.sweeps"):
        doc = ast.get_docstring(ast.parse(SOURCES[pkg].read_text())) or ""
        assert "import" in doc and len(doc) > 200, pkg


# ---------------------------------------------------------------- the old paths


OLD_PATHS = {
    "engine.spec": "engine.io.spec", "engine.results": "engine.io.results",
    "engine.stage_keys": "engine.protocol.stage_keys",
    "engine.stage_cache": "engine.protocol.stage_cache", "engine.plots": "engine.viz.plots",
    "engine.snapshots": "engine.io.snapshots", "engine.output_spec": "engine.io.output_spec",
    "engine.budget": "engine.protocol.budget", "engine.replicates": "engine.analysis.replicates",
    "engine.sweep_plots": "engine.viz.sweep_plots", "engine.movie": "engine.viz.movie",
    "engine.export": "engine.viz.export",
}


@pytest.mark.parametrize("old, new", sorted(OLD_PATHS.items()))
def test_an_old_import_path_is_the_moved_module(old, new):
    assert importlib.import_module(old) is importlib.import_module(new)


def test_the_public_names_keep_working():
    import engine
    from engine.plots import render, write_all  # noqa: F401
    from engine.results import analyze_state, build_summary, load  # noqa: F401
    from engine.spec import Experiment, load_spec  # noqa: F401
    from service.client import Client  # noqa: F401

    assert callable(engine.run) and engine.run.__module__ == "engine.protocol.run"
    assert engine.results.load is importlib.import_module("engine.io.results").load
    assert engine.ENGINE_IDENTITY.startswith(engine.__version__ + "+")
    import engine.movie
    assert callable(engine.movie.still) and engine.budget.Budget().max_particles > 0


@pytest.mark.parametrize("module", ["engine.movie", "engine.export", "worker"])
def test_the_documented_python_m_commands_run(module):
    p = subprocess.run([sys.executable, "-m", module, "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and "usage:" in p.stdout, p.stderr
