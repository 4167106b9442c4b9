"""The service's side of the work budget (engine.protocol.budget): the limits from the
settings, errors in FastAPI's 422 `detail` shape."""

from fastapi import HTTPException

from engine.io.spec_hints import explain
from engine.protocol.budget import Budget, check


def budget_of(settings) -> Budget:
    """The engine's budget with the service's WETDEM_* limits."""
    return Budget(max_particles=settings.max_particles,
                  max_ramp_levels=settings.max_ramp_levels,
                  max_wetting_stresses=settings.max_wetting_stresses,
                  max_particle_steps=settings.max_particle_steps)


def spec_budget_errors(experiment, settings, prefix=("body", "spec")) -> list[dict]:
    """[{loc, msg, type}] for every limit the experiment exceeds, a likely unit mistake
    first (engine/io/spec_hints.py); [] if none."""
    problems = explain(experiment.model_dump(), check(experiment, budget_of(settings)))
    return [{"loc": [*prefix, *path.split(".")], "msg": msg, "type": "value_error"}
            for path, msg in problems]


def enforce_budget(experiment, settings, prefix=("body", "spec")):
    """Raise a 422 naming every exceeded limit (nothing is stored)."""
    errors = spec_budget_errors(experiment, settings, prefix)
    if errors:
        raise HTTPException(status_code=422, detail=errors)
