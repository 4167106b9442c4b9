"""docker/: the compose file, checked by a compose client's own `config` when one is
installed, and the Dockerfile, checked as text and by running the pieces of it that run
Python (the health check, the numba warm-up) and by building the copied source tree the
way `pip install .` does. No Docker engine runs here: the image itself is not built."""

import fnmatch
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
import tomllib
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCKERFILE = ROOT / "docker" / "Dockerfile"
COMPOSE = ROOT / "docker" / "compose.yaml"
TOKEN = "test-token-1234"
WORKER_TOKEN = "worker-token-5678"
DB_URL = "postgresql+psycopg://wetdem:{pw}@postgres:5432/wetdem"


# ------------------------------------------------------------------------- compose file

def _compose_client():
    """argv of the first compose client that answers `version`: the Docker CLI plugin
    (`docker compose`, v2) or the standalone `docker-compose` (v1 or v2)."""
    tried = []
    for argv in (["docker", "compose"], ["docker-compose"]):
        if shutil.which(argv[0]) is None:
            tried.append(f"{' '.join(argv)}: not installed")
            continue
        try:
            r = subprocess.run(argv + ["version"], capture_output=True, text=True,
                               timeout=60)
        except (OSError, subprocess.TimeoutExpired) as exc:
            tried.append(f"{' '.join(argv)}: {exc}")
            continue
        if r.returncode == 0:
            return argv, None
        tried.append(f"{' '.join(argv)} version: exit {r.returncode}")
    return None, "; ".join(tried)


def _config(argv, tmp_path, **env_vars):
    """`config` of docker/compose.yaml with exactly these variables set (nothing from the
    caller's WETDEM_*/POSTGRES_*/COMPOSE_* environment, no .env file): the parsed
    configuration as a dict when the client gives JSON, else its text."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("WETDEM_", "POSTGRES_", "COMPOSE_"))}
    env.update(env_vars)
    empty = tmp_path / "empty.env"
    empty.write_text("")
    base = argv + ["--env-file", str(empty), "-f", str(COMPOSE), "config"]
    r = subprocess.run(base + ["--format", "json"], capture_output=True, text=True,
                       env=env, timeout=120)
    if r.returncode == 0:
        try:
            return json.loads(r.stdout), r
        except json.JSONDecodeError:
            pass
    r = subprocess.run(base, capture_output=True, text=True, env=env, timeout=120)
    if r.returncode != 0:
        return None, r
    try:
        import yaml
    except ImportError:
        return r.stdout, r
    return yaml.safe_load(r.stdout), r


def _mounts(service):
    out = set()
    for v in service.get("volumes") or []:
        if isinstance(v, str):                       # short syntax: results:/data:rw
            source, target = v.split(":")[:2]
        else:                                        # long syntax (v2's normal form)
            source, target = v.get("source"), v.get("target")
        out.add((source, target))
    return out


def _ports(service):
    out = set()
    for p in service.get("ports") or []:
        if isinstance(p, str):                       # 127.0.0.1:8000:8000/tcp
            host_ip, published, target = p.split("/")[0].rsplit(":", 2)
        else:
            host_ip, published, target = p.get("host_ip"), p.get("published"), p.get("target")
        out.add((host_ip, str(published), str(target)))
    return out


def _check_dict(cfg, pw="wetdem", replicas=2, concurrency="2"):
    services = cfg["services"]
    assert {"postgres", "api", "worker"} <= set(services)
    pg, api, worker = services["postgres"], services["api"], services["worker"]
    assert pg["image"].startswith("postgres:16")
    assert "pg_isready" in " ".join(pg["healthcheck"]["test"])
    assert ("pgdata", "/var/lib/postgresql/data") in _mounts(pg)
    assert pg["environment"]["POSTGRES_PASSWORD"] == pw
    env = api["environment"]
    assert env["WETDEM_DATABASE_URL"] == DB_URL.format(pw=pw)
    assert env["WETDEM_API_TOKEN"] == TOKEN
    assert env["WETDEM_WORKER_TOKEN"] == WORKER_TOKEN
    assert env["WETDEM_DATA_DIR"] == "/data"
    assert ("results", "/data") in _mounts(api)             # the API's data directory
    # workers: the API's URL and the worker token only; no database, no shared volume
    wenv = worker["environment"]
    assert wenv["WETDEM_URL"] == "http://api:8000"
    assert wenv["WETDEM_WORKER_TOKEN"] == WORKER_TOKEN
    assert not {"WETDEM_DATABASE_URL", "WETDEM_API_TOKEN"} & set(wenv)
    assert not worker.get("volumes")
    for svc in (api, worker):
        assert svc["build"]["dockerfile"] == "docker/Dockerfile"
        assert Path(svc["build"]["context"]).resolve() == ROOT
    assert api["image"] == worker["image"]
    assert [str(a) for a in api["command"]] == ["serve", "--host", "0.0.0.0",
                                                "--port", "8000"]
    assert ("127.0.0.1", "8000", "8000") in _ports(api)
    assert "postgres" in (api.get("depends_on") or {})
    assert [str(a) for a in worker["command"]] == ["worker", "--concurrency", concurrency]
    assert str((worker.get("deploy") or {}).get("replicas")) == str(replicas)
    assert not worker.get("ports")
    assert {"pgdata", "results"} <= set(cfg["volumes"])


def _blocks(text, indent):
    """Keys at exactly `indent` spaces of block-style YAML (a compose client's `config`
    output) mapped to the text under them; list items may share the key's indent."""
    blocks, key = {}, None
    for line in text.splitlines():
        body = line.lstrip(" ")
        depth = len(line) - len(body)
        if body and depth == indent and not body.startswith("- ") \
                and re.match(r"[\w.-]+:", body):
            key = body.split(":", 1)[0]
            blocks[key] = []
        elif body and depth < indent:
            key = None
        elif key is not None:
            blocks[key].append(line)
    return {k: "\n".join(v) for k, v in blocks.items()}


def _check_text(text, pw="wetdem", replicas=2, concurrency="2"):
    """Without a YAML parser: the same facts, found in each service's block of text."""
    top = _blocks(text, 0)
    services = _blocks(top["services"], 2)
    assert {"postgres", "api", "worker"} <= set(services)
    pg = services["postgres"]
    assert re.search(r"image: ['\"]?postgres:16", pg)
    assert "pg_isready" in pg
    assert re.search(r"- ['\"]?pgdata:/var/lib/postgresql/data", pg)
    mount = re.compile(r"- ['\"]?results:/data(:rw)?['\"]?$|source: results\s+target: /data",
                       re.M)
    api, worker = services["api"], services["worker"]
    assert f"WETDEM_DATABASE_URL: {DB_URL.format(pw=pw)}" in api
    assert re.search(rf"WETDEM_API_TOKEN: ['\"]?{TOKEN}", api)
    assert re.search(rf"WETDEM_WORKER_TOKEN: ['\"]?{WORKER_TOKEN}", api)
    assert "WETDEM_DATA_DIR: /data" in api
    assert mount.search(api), "api: the results volume at /data"
    assert re.search(r"WETDEM_URL: ['\"]?http://api:8000", worker)
    assert re.search(rf"WETDEM_WORKER_TOKEN: ['\"]?{WORKER_TOKEN}", worker)
    assert "WETDEM_DATABASE_URL" not in worker and "WETDEM_API_TOKEN" not in worker
    assert "volumes:" not in worker
    for name in ("api", "worker"):
        assert "dockerfile: docker/Dockerfile" in services[name], name
    assert re.search(r"127\.0\.0\.1:8000:8000", services["api"])
    assert re.search(r"- serve\s+- --host\s+- 0\.0\.0\.0\s+- --port\s+- '?8000'?",
                     services["api"])
    assert re.search(rf"- worker\s+- --concurrency\s+- '?{concurrency}'?", services["worker"])
    assert re.search(rf"replicas: {replicas}\b", services["worker"])
    assert {"pgdata", "results"} <= set(_blocks(top["volumes"], 2))


def _check(cfg, **expected):
    (_check_dict if isinstance(cfg, dict) else _check_text)(cfg, **expected)


def test_compose_config(tmp_path):
    argv, why = _compose_client()
    if argv is None:
        if os.environ.get("WETDEM_REQUIRE_COMPOSE") == "1":
            pytest.fail(f"no compose client ({why}), and WETDEM_REQUIRE_COMPOSE=1")
        pytest.skip(f"no compose client ({why}); on Debian: apt-get install docker-compose")

    tokens = {"WETDEM_API_TOKEN": TOKEN, "WETDEM_WORKER_TOKEN": WORKER_TOKEN}
    cfg, r = _config(argv, tmp_path, **tokens)
    assert cfg is not None, f"{' '.join(argv)} config failed:\n{r.stderr}"
    _check(cfg)

    cfg, r = _config(argv, tmp_path, **tokens, POSTGRES_PASSWORD="s3cret",
                     WETDEM_WORKERS="5", WETDEM_WORKER_CONCURRENCY="3")
    assert cfg is not None, r.stderr
    _check(cfg, pw="s3cret", replicas=5, concurrency="3")

    # the `${WETDEM_API_TOKEN:?...}` guards: no token, no configuration
    for missing in tokens:
        cfg, r = _config(argv, tmp_path, **{k: v for k, v in tokens.items()
                                            if k != missing})
        assert cfg is None and r.returncode != 0
        assert f"set {missing}" in r.stdout + r.stderr


# ----------------------------------------------------------------------------- Dockerfile

def _instructions():
    """(INSTRUCTION, arguments) of docker/Dockerfile, continuation lines joined."""
    text = re.sub(r"\\\n", "", DOCKERFILE.read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def _copy_sources(instructions):
    """The build-context paths that COPY/ADD take (not `--from` stages, not heredocs)."""
    sources = []
    for word, rest in instructions:
        if word not in ("COPY", "ADD"):
            continue
        if rest.startswith("["):
            args = json.loads(rest)
        else:
            args = shlex.split(rest)
        if any(a.startswith("--from") for a in args) or any(a.startswith("<<") for a in args):
            continue
        args = [a for a in args if not a.startswith("--")]
        sources += args[:-1]
    return sources


def _packages():
    """The repository's top-level packages that pyproject's package find includes."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = project["tool"]["setuptools"]["packages"]["find"]["include"]
    return {p.name for p in ROOT.iterdir()
            if (p / "__init__.py").is_file()
            and any(fnmatch.fnmatch(p.name, pat) for pat in patterns)}


def test_dockerfile():
    ins = _instructions()
    first = {}
    for word, rest in ins:
        first.setdefault(word, rest)
    last = {word: rest for word, rest in ins}

    assert first["FROM"].split()[0] == "python:3.11-slim"
    assert json.loads(last["ENTRYPOINT"]) == ["wetdem"]
    assert json.loads(last["CMD"]) == ["serve", "--host", "0.0.0.0", "--port", "8000"]
    user = last["USER"].split(":")[0]
    assert user not in ("root", "0"), "the runtime user must not be root"
    assert "8000" in [p.split("/")[0] for word, rest in ins if word == "EXPOSE"
                      for p in rest.split()]
    assert "/healthz" in last["HEALTHCHECK"]
    assert "CMD" in last["HEALTHCHECK"].split()
    assert "curl" not in last["HEALTHCHECK"] and "wget" not in last["HEALTHCHECK"]
    env = " ".join(rest for word, rest in ins if word == "ENV")
    assert "WETDEM_DATA_DIR=/data" in env
    assert re.search(r"NUMBA_CACHE_DIR=/\S+", env)
    assert any(word == "VOLUME" and "/data" in rest for word, rest in ins)
    # the project with the extras of a service and its workers, naming no dependency a
    # second time (PostgreSQL's driver and VTK come with the extras)
    installs = [rest for word, rest in ins if word == "RUN" and "pip install" in rest]
    assert len(installs) == 1
    args = shlex.split(installs[0].split("pip install", 1)[1].split("&&")[0])
    targets = [a for a in args if not a.startswith("-") and "constraints.txt" not in a]
    assert targets == ["/tmp/src[service,vtk]"]
    # the examples ship in the image, where `wetdem submit examples/…` finds them
    workdir = last["WORKDIR"].strip()
    assert any(word == "COPY" and shlex.split(rest)[-2:] == ["examples", f"{workdir}/examples"]
               for word, rest in ins)

    # every COPY source exists in the repository ...
    sources = _copy_sources(ins)
    assert sources
    for src in sources:
        assert (ROOT / src).exists(), f"the Dockerfile copies {src}, which is not in the repo"
    # ... and they are what `pip install .` needs: pyproject, its readme, every package
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    copied = {Path(s).parts[0] for s in sources}
    assert "pyproject.toml" in copied
    readme = project["project"].get("readme")
    if isinstance(readme, str):
        assert readme in copied
    packages = _packages()
    assert packages and packages <= copied, f"packages not copied: {packages - copied}"
    # ... and the Dockerfile's own ignore file (BuildKit) lets them through
    ignore = DOCKERFILE.with_name(DOCKERFILE.name + ".dockerignore")
    if ignore.exists():
        lines = [l.strip() for l in ignore.read_text().splitlines()
                 if l.strip() and not l.startswith("#")]
        if "*" in lines:
            kept = {l[1:].strip("/") for l in lines if l.startswith("!")}
            assert copied <= kept, f"{ignore.name} excludes {copied - kept}"


def _installed_tree(tmp_path):
    """The copied sources built as pip's wheel build would lay them out (setuptools'
    build_py: modules and package data), from a copy holding only what COPY takes."""
    src = tmp_path / "src"
    src.mkdir()
    for s in _copy_sources(_instructions()):
        p = ROOT / s
        if p.is_dir():
            shutil.copytree(p, src / s, ignore=shutil.ignore_patterns(
                "__pycache__", "*.pyc", "*.nbi", "*.nbc"))
        else:
            shutil.copy2(p, src / s)
    out = tmp_path / "lib"
    r = subprocess.run([sys.executable, "-c", "import setuptools; setuptools.setup()",
                        "-q", "build_py", "-d", str(out)], cwd=src, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return src, out


def test_image_install_carries_package_files(tmp_path):
    """`pip install .` is not editable: a file of a package that setuptools does not pick
    up (templates, CSS, JS, ...) is missing in the image. Every file of the copied packages
    must be in the built tree."""
    pytest.importorskip("setuptools")
    src, out = _installed_tree(tmp_path)
    missing = []
    for pkg in sorted(_packages()):
        for f in (src / pkg).rglob("*"):
            if f.is_file() and not f.match("*.egg-info/*"):
                rel = f.relative_to(src)
                if not (out / rel).is_file():
                    missing.append(str(rel))
    assert not missing, ("not installed by `pip install .` (add them to "
                         "[tool.setuptools.package-data] in pyproject.toml): "
                         + ", ".join(sorted(missing)))


# ------------------------------------------------------- the Python the Dockerfile runs

def _python_code(shell_command, marker):
    """The program of the `python -c PROGRAM` in a shell command that contains marker."""
    words = shlex.split(shell_command)
    for i, w in enumerate(words[:-1]):
        if w == "-c" and marker in words[i + 1]:
            return words[i + 1]
    raise AssertionError(f"no python -c program with {marker!r} in {shell_command[:80]}")


class _Health(BaseHTTPRequestHandler):
    paths = []

    def do_GET(self):
        self.paths.append(self.path)
        self.send_response(200 if self.path == "/healthz" else 404)
        self.end_headers()
        self.wfile.write(b"{}")

    def log_message(self, *args):
        pass


def test_healthcheck(tmp_path):
    hc = {w: r for w, r in _instructions()}["HEALTHCHECK"]
    shell = hc.split(" CMD ", 1)[1]
    code = _python_code(shell, "/healthz")
    assert "/proc/1/cmdline" in code
    cmdline = tmp_path / "cmdline"
    code = code.replace("/proc/1/cmdline", str(cmdline))
    env = {k: v for k, v in os.environ.items() if k != "WETDEM_PORT"}

    server = HTTPServer(("127.0.0.1", 0), _Health)
    port = server.server_address[1]
    threading.Thread(target=server.serve_forever, daemon=True).start()
    with HTTPServer(("127.0.0.1", 0), _Health) as closed:
        closed_port = closed.server_address[1]       # bound, then closed: nobody listens

    def check(argv, **extra):
        cmdline.write_bytes(b"\0".join(a.encode() for a in argv) + b"\0")
        return subprocess.run([sys.executable, "-c", code], env={**env, **extra},
                              capture_output=True, timeout=30).returncode
    try:
        py, wd = "/usr/local/bin/python", "/usr/local/bin/wetdem"
        serve = [py, wd, "serve", "--host", "0.0.0.0"]
        assert check(serve + ["--port", str(port)]) == 0
        assert _Health.paths[-1] == "/healthz"
        assert check(serve + ["--port", str(closed_port)]) != 0
        # no --port: WETDEM_PORT; under `init: true` PID 1 is docker-init
        assert check(["/sbin/docker-init", "--", "wetdem", "serve", "--host", "0.0.0.0"],
                     WETDEM_PORT=str(port)) == 0
        # `wetdem worker` execs `python -m worker`: no HTTP server, healthy while it lives
        assert check([py, "-m", "worker", "--concurrency", "2"]) == 0
    finally:
        server.shutdown()
        server.server_close()


MISSES = """
import importlib, json, pathlib, pkgutil, sys, tempfile
import engine, engine.physics.kernels
spec = {"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 24,
                     "width_mm": 25.0, "seed": 9},
        "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1,
                     "wetting": {"kind": "lubrication", "friction": 0.286},
                     "equilibrium": {"tolerance": 0.02}}}
with tempfile.TemporaryDirectory() as d:
    engine.run(spec, pathlib.Path(d) / "a.h5", checkpoint=pathlib.Path(d) / "a.ckpt")
mods = [importlib.import_module("engine.physics.kernels." + m.name)
        for m in pkgutil.iter_modules(engine.physics.kernels.__path__)]
mods.append(importlib.import_module("engine.physics.specimen"))
missed = sorted(f"{m.__name__}.{n}" for m in mods for n, f in vars(m).items()
                if hasattr(getattr(f, "stats", None), "cache_misses")
                and sum(f.stats.cache_misses.values()))
print(json.dumps(missed))
"""


@pytest.mark.slow
def test_numba_warm_up(tmp_path):
    """The Dockerfile's warm-up RUN, run as the shell would run it, fills NUMBA_CACHE_DIR
    so that a later process compiles nothing for a job."""
    runs = [rest for word, rest in _instructions() if word == "RUN" and "engine." in rest]
    assert len(runs) == 1
    cache, tmp, mpl = tmp_path / "cache", tmp_path / "tmp", tmp_path / "mpl"
    for d in (cache, tmp, mpl):
        d.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), TMPDIR=str(tmp), MPLCONFIGDIR=str(mpl),
               PYTHONPATH=str(ROOT),
               PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ["PATH"])
    env.pop("NUMBA_CPU_NAME", None)
    r = subprocess.run(["sh", "-c", runs[0]], env=env, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "numba cache:" in r.stdout
    assert any(cache.rglob("*.nbi"))
    assert not any(tmp.iterdir()), "the warm-up leaves its temporary files behind"
    r = subprocess.run([sys.executable, "-c", MISSES], env=env, capture_output=True,
                       text=True, timeout=600, check=True)
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []
