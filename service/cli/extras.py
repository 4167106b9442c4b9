"""What each command needs beyond the base install, and the error that says which extra
to install: the base (`pip install wetdem`) is the engine and the local commands; the
client commands and `worker` need `[worker]`, `serve` and `up` `[service]`, the VTK
export `[vtk]`."""

import importlib

NEEDS = {
    "worker": ("httpx", "pydantic_settings"),
    "service": ("httpx", "pydantic_settings", "fastapi", "fastapi_offline", "uvicorn",
                "sqlalchemy", "alembic", "croniter", "prometheus_client"),
    "vtk": ("vtkmodules",),
}
# the extra that brings a module, for an import that fails anywhere below a command
EXTRA_OF = {m: extra for extra in ("vtk", "service", "worker") for m in NEEDS[extra]}
EXTRA_OF.update({"vtk": "vtk", "psycopg": "service", "starlette": "service"})


def missing_message(module, extra):
    return f"this needs {module}, which is not installed: pip install 'wetdem[{extra}]'"


def require(extra):
    """Import what `extra` brings, or raise ModuleNotFoundError naming the pip command
    that installs it, before anything is done (`wetdem`'s main prints it, exit 2)."""
    for module in NEEDS[extra]:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            name = exc.name or module
            raise ModuleNotFoundError(missing_message(name, extra), name=name) from None


def explain(exc):
    """The message for a ModuleNotFoundError raised under a command, or None when the
    missing module is not one of an extra's."""
    root = (exc.name or "").split(".")[0]
    extra = EXTRA_OF.get(root)
    if extra is None:
        return None
    text = str(exc)
    return f"error: {text if 'pip install' in text else missing_message(root, extra)}"
