"""constraints.txt: the exact dependency versions every installation that runs jobs
uses, so that a service and its workers have the same engine identity."""

import importlib.metadata as md
import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent


def pins():
    out = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version and re.fullmatch(r"[\w.+!-]+", version), line
            out[canonicalize_name(name)] = version
    return out


def test_every_runtime_dependency_is_pinned_with_numpy_numba_and_llvmlite():
    pinned = pins()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    runtime = project["dependencies"] + [      # the extras that run or serve jobs
        r for extra in ("worker", "service", "vtk")
        for r in project["optional-dependencies"][extra]]
    wanted = {canonicalize_name(Requirement(r).name) for r in runtime} - {"wetdem"}
    assert {"numpy", "httpx", "fastapi", "psycopg", "vtk"} <= wanted
    assert wanted - set(pinned) == set(), "runtime dependencies constraints.txt leaves free"
    assert {"numpy", "numba", "llvmlite"} <= set(pinned)


def test_this_environment_has_the_pinned_numpy_and_numba():
    # the identity digests them: an environment with others is a different engine
    for name in ("numpy", "numba", "llvmlite"):
        assert md.version(name) == pins()[name], (
            f"{name} {md.version(name)} is installed, constraints.txt pins {pins()[name]}: "
            f"install with `pip install -c constraints.txt`, or write it again with "
            f"`python scripts/constraints.py > constraints.txt`")


def test_make_and_the_dockerfile_install_from_it():
    make = (ROOT / "Makefile").read_text()
    assert re.search(r"pip install .*-c constraints\.txt", make)
    assert re.search(r"^\$\(BIN\)/\.installed: .*constraints\.txt", make, re.M)
    docker = (ROOT / "docker" / "Dockerfile").read_text()
    assert re.search(r"^COPY .*constraints\.txt /tmp/src/", docker, re.M)
    assert re.search(r"pip install .*-c /tmp/src/constraints\.txt \"?/tmp/src", docker)
    assert "!constraints.txt" in (ROOT / "docker" / "Dockerfile.dockerignore").read_text()
