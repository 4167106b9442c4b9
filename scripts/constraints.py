"""Write constraints.txt: the exact versions of wetdem's runtime dependencies — the base
and the extras that run jobs or serve them (`worker`, `service`, `vtk`) — and of theirs,
as installed in this environment (the `docs` and `test` extras left out).

    python scripts/constraints.py > constraints.txt

numpy and numba (with llvmlite) are part of the engine identity (engine/identity.py): a
service and its workers agree on it only with the same versions, so every installation
that runs jobs — `make setup`, the Docker image, a Slurm cluster's environment — installs
with `pip install -c constraints.txt`.
"""

import importlib.metadata as md
import sys

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

HEADER = """\
# The exact versions of wetdem's runtime dependencies (and of theirs) that the service,
# `wetdem up`, the Docker image and Slurm workers install: `pip install -c constraints.txt …`.
# numpy and numba (with llvmlite) are part of the engine identity, so a service and its
# workers must have the same ones. Written by `python scripts/constraints.py`."""


RUNTIME_EXTRAS = ("worker", "service", "vtk")


def closure(dist="wetdem", extras=RUNTIME_EXTRAS):
    """{name: version} of the installed runtime requirements of `dist` and its `extras`,
    transitively (`dist` itself, which its extras name, left out)."""
    seen = {}
    stack = [(Requirement(r), extra) for extra in ("", *extras)
             for r in md.requires(dist) or []]
    while stack:
        req, extra = stack.pop()
        if req.marker and not req.marker.evaluate({"extra": extra}):
            continue
        name = canonicalize_name(req.name)
        if name == canonicalize_name(dist):
            continue
        d = md.distribution(req.name)
        if name not in seen:
            seen[name] = d.version
            stack += [(Requirement(r), "") for r in d.requires or []]
        for ex in req.extras:      # psycopg[binary]: its extra's requirements too
            stack += [(Requirement(r), ex) for r in d.requires or []
                      if Requirement(r).marker is not None]
    return seen


def main():
    pins = closure()
    sys.stdout.write(HEADER + "\n" + "".join(f"{n}=={v}\n" for n, v in sorted(pins.items())))


if __name__ == "__main__":
    main()
